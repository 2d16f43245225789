// The viewer's render-pipeline path: one instanced quad per projected splat,
// drawn front to back in depth order and blended with the "under" operator
// (premultiplied colour; src x (1 - dst alpha) + dst), so the blend unit
// computes the tile rasterizer's sum c += colour alpha T, T *= 1 - alpha.
// A quad covers the splat's opacity-aware radius, outside of which every
// alpha is below the threshold. Rust side: src/view/quads.rs; the compute
// twin is shaders/splat/rasterize.wgsl.
//#include "splat/common/projected.wgsl"

struct QuadParams {
    width: f32,
    height: f32,
    max_alpha: f32,
    alpha_threshold: f32,
}

@group(0) @binding(0) var<uniform> p: QuadParams;
@group(0) @binding(1) var<storage, read> projected: array<f32>;
@group(0) @binding(2) var<storage, read> order: array<u32>;

struct QuadOut {
    @builtin(position) position: vec4<f32>,
    @location(0) @interpolate(flat) mean2d: vec2<f32>,
    @location(1) @interpolate(flat) conic: vec3<f32>,
    @location(2) @interpolate(flat) color_opacity: vec4<f32>,
}

@vertex
fn vs_quad(@builtin(vertex_index) v: u32, @builtin(instance_index) i: u32) -> QuadOut {
    var out: QuadOut;
    let at = order[i] * PROJECTED_STRIDE;
    let radius = vec2<f32>(projected[at + 10u], projected[at + 11u]);
    if !(radius.x > 0.0 && radius.y > 0.0) {
        // Culled: a degenerate quad outside the clip volume.
        out.position = vec4<f32>(2.0, 2.0, 2.0, 1.0);
        return out;
    }
    let mean2d = vec2<f32>(projected[at], projected[at + 1u]);
    // Triangle-strip corners (-1,-1), (1,-1), (-1,1), (1,1).
    let corner = vec2<f32>(f32(v & 1u), f32(v >> 1u)) * 2.0 - 1.0;
    let pixel = mean2d + corner * radius;
    out.position = vec4<f32>(2.0 * pixel.x / p.width - 1.0, 1.0 - 2.0 * pixel.y / p.height, 0.0, 1.0);
    out.mean2d = mean2d;
    out.conic = vec3<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u]);
    out.color_opacity = vec4<f32>(projected[at + 7u], projected[at + 8u], projected[at + 9u], projected[at + 6u]);
    return out;
}

@fragment
fn fs_quad(in: QuadOut) -> @location(0) vec4<f32> {
    // `position.xy` is the pixel centre (j + 0.5, i + 0.5), as the rasterizer samples.
    let d = in.mean2d - in.position.xy;
    let c = in.conic;
    let sigma = 0.5 * (c.x * d.x * d.x + c.z * d.y * d.y) + c.y * d.x * d.y;
    let alpha = min(p.max_alpha, in.color_opacity.w * exp(-sigma));
    if sigma < 0.0 || alpha < p.alpha_threshold {
        discard;
    }
    return vec4<f32>(in.color_opacity.xyz * alpha, alpha);
}
