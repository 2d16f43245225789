// The compositing backward pass in the strips layout, each invocation's
// sum over its 32 pixels summed over the subgroup before one f32 atomic
// add per value.
//#include "splat/common/grad_add_subgroup.wgsl"
//#include "splat/rasterize_backward_strips.part.wgsl"
