// Puts a finished render on a colour target (a window's surface or an
// application's texture): one full-screen triangle whose fragments read the
// compute rasterizer's [H, W, 3] colour buffer (`fs_buffer`) or the quad
// renderer's premultiplied accumulation texture (`fs_texture`, the
// background composited here as the tile rasterizer does: c + T bg), then
// draw the text overlay (font8x8 glyphs, one bit per pixel). The Rust side is
// src/view/present.rs.

struct PresentParams {
    background: vec4<f32>,
    width: u32,
    height: u32,
    // 1 where the target stores sRGB: the render's values are already
    // display-referred (trained against the frames' 8-bit values), so they
    // are decoded here and the target's encoding gives them back.
    srgb_target: u32,
    text_len: u32,
    text_scale: u32,
    text_x: u32,
    text_y: u32,
    _pad: u32,
    // Up to 64 ASCII characters, four per word, first in the low byte.
    text: array<vec4<u32>, 4>,
}

@group(0) @binding(0) var<uniform> p: PresentParams;
@group(0) @binding(1) var<storage, read> rgb: array<f32>;
@group(0) @binding(2) var accum: texture_2d<f32>;
// 128 glyphs of 8 rows, one byte per row (bit j = column j), 8 bytes per glyph.
@group(0) @binding(3) var<storage, read> glyphs: array<u32>;

@vertex
fn vs_fullscreen(@builtin(vertex_index) v: u32) -> @builtin(position) vec4<f32> {
    // A triangle over the whole clip square: (-1,-1), (3,-1), (-1,3).
    let xy = vec2<f32>(f32((v << 1u) & 2u), f32(v & 2u)) * 2.0 - 1.0;
    return vec4<f32>(xy, 0.0, 1.0);
}

fn char_at(i: u32) -> u32 {
    let word = p.text[i / 16u][(i / 4u) % 4u];
    return (word >> (8u * (i % 4u))) & 0xffu;
}

fn overlay(c: vec3<f32>, x: u32, y: u32) -> vec3<f32> {
    let cell = 8u * p.text_scale;
    if p.text_len == 0u || x < p.text_x || y < p.text_y || y >= p.text_y + cell {
        return c;
    }
    let i = (x - p.text_x) / cell;
    if i >= p.text_len {
        return c;
    }
    let gx = ((x - p.text_x) % cell) / p.text_scale;
    let gy = (y - p.text_y) / p.text_scale;
    let ch = min(char_at(i), 127u);
    let row = (glyphs[2u * ch + gy / 4u] >> (8u * (gy % 4u))) & 0xffu;
    if ((row >> gx) & 1u) != 0u {
        return vec3<f32>(1.0);
    }
    // A dark box behind the text keeps it readable over any scene.
    return c * 0.35;
}

fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let lo = c / 12.92;
    let hi = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(hi, lo, c <= vec3<f32>(0.04045));
}

fn finish(c: vec3<f32>, x: u32, y: u32) -> vec4<f32> {
    var out = overlay(clamp(c, vec3<f32>(0.0), vec3<f32>(1.0)), x, y);
    if p.srgb_target == 1u {
        out = srgb_to_linear(out);
    }
    return vec4<f32>(out, 1.0);
}

@fragment
fn fs_buffer(@builtin(position) pos: vec4<f32>) -> @location(0) vec4<f32> {
    let x = u32(pos.x);
    let y = u32(pos.y);
    var c = p.background.xyz;
    if x < p.width && y < p.height {
        let i = 3u * (y * p.width + x);
        c = vec3<f32>(rgb[i], rgb[i + 1u], rgb[i + 2u]);
    }
    return finish(c, x, y);
}

@fragment
fn fs_texture(@builtin(position) pos: vec4<f32>) -> @location(0) vec4<f32> {
    let x = u32(pos.x);
    let y = u32(pos.y);
    var c = p.background.xyz;
    if x < p.width && y < p.height {
        let a = textureLoad(accum, vec2<i32>(i32(x), i32(y)), 0);
        c = a.xyz + (1.0 - a.w) * p.background.xyz;
    }
    return finish(c, x, y);
}
