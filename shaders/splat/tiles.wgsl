// Binning projected splats into 16x16 tiles: the depth order's tile counts,
// one (tile, splat) intersection per tile of a splat's box its ellipse
// reaches (splat/common/tile_cover.wgsl), written in
// depth order so that a stable sort on the tile bits alone leaves every
// tile's splats front to back (brush's scheme), and each tile's range of the
// sorted list. The writing kernel recomputes the tiles the projection
// counted with the same functions; should a compiler round them differently
// (a fused multiply-add in one shader and not the other), it writes no more
// than counted and fills what it did not write with the key `tiles`, one past
// the last tile, which sorts after every real tile and no range names.
//#include "common/grid.wgsl"
//#include "splat/common/projected.wgsl"
//#include "splat/common/tile_cover.wgsl"

override WG: u32 = 256u;

struct TileParams {
    n: u32,
    tiles_x: u32,
    tiles_y: u32,
    isects: u32,
    alpha_threshold: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: TileParams;
@group(0) @binding(1) var<storage, read_write> words: array<u32>;
@group(0) @binding(2) var<storage, read> order: array<u32>;
@group(0) @binding(3) var<storage, read> tile_counts: array<u32>;
@group(0) @binding(4) var<storage, read_write> counts_in_order: array<u32>;
@group(0) @binding(5) var<storage, read> projected: array<f32>;
@group(0) @binding(6) var<storage, read> offsets: array<u32>;
@group(0) @binding(7) var<storage, read_write> tile_keys: array<u32>;
@group(0) @binding(8) var<storage, read_write> isect_splats: array<u32>;
@group(0) @binding(9) var<storage, read> sorted_tiles: array<u32>;
@group(0) @binding(10) var<storage, read_write> tile_ranges: array<u32>;

// words[i] = i.
@compute @workgroup_size(WG)
fn iota(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i < p.n {
        words[i] = i;
    }
}

// counts_in_order[j] = tile_counts[order[j]].
@compute @workgroup_size(WG)
fn gather_counts(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = linear_id(gid, nwg, WG);
    if j < p.n {
        counts_in_order[j] = tile_counts[order[j]];
    }
}

// For the j-th splat in depth order, its intersections at offsets[j]...
@compute @workgroup_size(WG)
fn write_isects(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = linear_id(gid, nwg, WG);
    if j >= p.n {
        return;
    }
    let s = order[j];
    let count = tile_counts[s];
    if count == 0u {
        return;
    }
    let at = s * PROJECTED_STRIDE;
    let mean2d = vec2<f32>(projected[at], projected[at + 1u]);
    let conic = vec3<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u]);
    let limit = cover_limit(projected[at + 6u], p.alpha_threshold);
    let radius = vec2<f32>(projected[at + 10u], projected[at + 11u]);
    let grid = vec2<f32>(f32(p.tiles_x), f32(p.tiles_y));
    let tmin = vec2<u32>(clamp(floor((mean2d - radius) / 16.0), vec2<f32>(0.0), grid));
    let tmax = vec2<u32>(clamp(ceil((mean2d + radius) / 16.0), vec2<f32>(0.0), grid));
    var k = offsets[j];
    // Never past what was counted, even if the range came out differently.
    let end = min(k + count, p.isects);
    for (var ty = tmin.y; ty < tmax.y; ty++) {
        for (var tx = tmin.x; tx < tmax.x; tx++) {
            if k < end && tile_reached(mean2d, conic, limit, vec2<u32>(tx, ty)) {
                tile_keys[k] = ty * p.tiles_x + tx;
                isect_splats[k] = s;
                k++;
            }
        }
    }
    for (; k < end; k++) {
        tile_keys[k] = p.tiles_x * p.tiles_y;
        isect_splats[k] = s;
    }
}

// tile_ranges[2t], [2t + 1] = first and one-past-last intersection of tile t
// in the tile-sorted list (both 0 for a tile nothing touches).
@compute @workgroup_size(WG)
fn tile_bounds(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.isects {
        return;
    }
    let t = sorted_tiles[i];
    if t >= p.tiles_x * p.tiles_y {
        return;
    }
    if i == 0u || sorted_tiles[i - 1u] != t {
        tile_ranges[2u * t] = i;
    }
    if i + 1u == p.isects || sorted_tiles[i + 1u] != t {
        tile_ranges[2u * t + 1u] = i + 1u;
    }
}
