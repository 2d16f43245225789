// The compositing backward pass in the strips layout, each invocation's
// sum over its 32 pixels added by compare-and-swap.
//#include "splat/common/grad_add_cas.wgsl"
//#include "splat/rasterize_backward_strips.part.wgsl"
