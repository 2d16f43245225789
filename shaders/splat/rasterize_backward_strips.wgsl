// The compositing backward pass in the strips layout, each invocation's
// sum over its 32 pixels added with f32 atomics.
//#include "splat/common/grad_add_f32.wgsl"
//#include "splat/rasterize_backward_strips.part.wgsl"
