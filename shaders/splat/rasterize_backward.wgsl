// The compositing backward pass with native f32 atomics.
//#include "splat/common/grad_add_f32.wgsl"
//#include "splat/rasterize_backward.part.wgsl"
