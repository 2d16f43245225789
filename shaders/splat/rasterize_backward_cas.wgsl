// The compositing backward pass with compare-and-swap float adds.
//#include "splat/common/grad_add_cas.wgsl"
//#include "splat/rasterize_backward.part.wgsl"
