// The compositing backward pass with one splat per lane, summed over the
// tile's pixels before one compare-and-swap add per value.
//#include "splat/common/grad_add_cas.wgsl"
//#include "splat/rasterize_backward_tile.part.wgsl"
