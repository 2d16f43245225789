// The uniform block of the compositing kernels, forward and backward
// (src/splat/rasterize.rs writes it): the window of each tile's list one
// dispatch handles, whether it is the first and the last (the backward pass
// takes the windows from the end), and the compositing constants.

struct RasterParams {
    background: vec4<f32>,
    width: u32,
    height: u32,
    tiles_x: u32,
    window_start: u32,
    window_len: u32,
    first_window: u32,
    last_window: u32,
    _pad0: u32,
    max_alpha: f32,
    alpha_threshold: f32,
    transmittance_min: f32,
    _pad1: u32,
}
