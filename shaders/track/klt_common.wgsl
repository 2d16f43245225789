// What the pyramidal Lucas-Kanade shaders share (track/klt.wgsl and
// track/klt_lanes.wgsl): the parameter block, OpenCV's border and its
// fixed-point bilinear weights.
//#include "common/grid.wgsl"

override WG: u32 = 64u;

struct KltParams {
    // Size of the level (or image) the entry works on, and of its source.
    width: u32,
    height: u32,
    src_width: u32,
    src_height: u32,
    n: u32,
    level: u32,
    win: u32,
    iterations: u32,
    eps2: f32,
    min_eig: f32,
    last_level: u32,
    // Texels per row of a padded level (`pad_bytes`, `pad_grads`).
    stride: u32,
}

@group(0) @binding(0) var<uniform> p: KltParams;

// OpenCV's BORDER_REFLECT_101 index into 0..n.
fn reflect101(i: i32, n: i32) -> i32 {
    if n == 1 {
        return 0;
    }
    var j = i;
    if j < 0 {
        j = -j;
    }
    let period = 2 * (n - 1);
    j = j % period;
    if j >= n {
        j = period - j;
    }
    return j;
}

// OpenCV scales the Gram matrix and the mismatch vector by 2^-20.
const FLT_SCALE: f32 = 9.5367431640625e-7;

// OpenCV's bilinear weights in 14-bit fixed point, the last one taking the
// rounding remainder.
fn weights(f: vec2<f32>) -> vec4<i32> {
    let w00 = i32(round((1.0 - f.x) * (1.0 - f.y) * 16384.0));
    let w01 = i32(round(f.x * (1.0 - f.y) * 16384.0));
    let w10 = i32(round((1.0 - f.x) * f.y * 16384.0));
    return vec4<i32>(w00, w01, w10, 16384 - w00 - w01 - w10);
}
