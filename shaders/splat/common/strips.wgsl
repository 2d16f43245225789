// The strips layout of rasterize_strips.wgsl and
// rasterize_backward_strips.part.wgsl (Layout::Strips): 8 invocations per
// 16x16 tile, invocation `lane` holding rows 2 lane and 2 lane + 1 as eight
// vec4 of four neighbours, quad k = row * 4 + column / 4.

const ROWS: u32 = 2u;

// The top-left pixel of invocation `lane`'s rows in tile `wid`.
fn strip_origin(wid: vec3<u32>, lane: u32) -> vec2<u32> {
    return vec2<u32>(wid.x * 16u, wid.y * 16u + lane * ROWS);
}

// The x of the four pixels of quad k.
fn pixel_x(origin: vec2<u32>, k: u32) -> vec4<u32> {
    return vec4<u32>(origin.x + (k % 4u) * 4u) + vec4<u32>(0u, 1u, 2u, 3u);
}

// The y of quad k.
fn pixel_y(origin: vec2<u32>, k: u32) -> u32 {
    return origin.y + k / 4u;
}
