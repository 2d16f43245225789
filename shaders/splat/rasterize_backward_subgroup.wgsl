// The compositing backward pass, gradients summed over each subgroup before
// one f32 atomic add per value.
//#include "splat/common/grad_add_subgroup.wgsl"
//#include "splat/rasterize_backward.part.wgsl"
