// The compositing backward pass with one splat per lane, summed over the
// tile's pixels before one f32 atomic add per value.
//#include "splat/common/grad_add_f32.wgsl"
//#include "splat/rasterize_backward_tile.part.wgsl"
