// A splat after projection, and its gradient, as the projection writes them
// and the rasterizer reads them: `projected` holds PROJECTED_STRIDE floats per
// splat (mean2d.xy, depth, conic.abc, opacity, rgb, radius.xy), `v_projected`
// V_PROJECTED_STRIDE (mean2d.xy, conic.abc, opacity, rgb, depth).
// src/splat/project.rs mirrors these constants.

const PROJECTED_STRIDE: u32 = 12u;
const V_PROJECTED_STRIDE: u32 = 10u;

struct Projected {
    mean2d: vec2<f32>,
    depth: f32,
    conic: vec3<f32>,
    opacity: f32,
    color: vec3<f32>,
    radius: vec2<f32>,
}

struct VProjected {
    mean2d: vec2<f32>,
    conic: vec3<f32>,
    opacity: f32,
    color: vec3<f32>,
    depth: f32,
}
