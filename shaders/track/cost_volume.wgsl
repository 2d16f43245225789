// The cost-volume initial estimate of TAPIR (tapir_model.tracks_from_cost_volume):
// the soft-argmax of each (query, frame) heatmap, tapnet's
// soft_argmax_heatmap_batched + heatmaps_to_points. The convolutions around it
// are the generic ones in ops/conv.wgsl.

override WG: u32 = 64u;

struct ArgmaxParams {
    // Queries in the chunk and frames of this pass (heatmaps are [queries, frames, h*w]).
    queries: u32,
    frames: u32,
    // Frame index of the pass's first frame, and frames of the whole video
    // (points are written into [queries, total_frames, 2]).
    frame0: u32,
    total_frames: u32,
    h: u32,
    w: u32,
    temperature: f32,
    // Only cells within this distance (in cells) of the hard argmax count.
    threshold: f32,
    // Grid cells to output pixels (the initial resolution over the grid size).
    scale_x: f32,
    scale_y: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: ArgmaxParams;
@group(0) @binding(1) var<storage, read> logits: array<f32>;
// Per query (t, y, x) in initial-resolution pixels: the point on its own
// frame is the query itself (the offline model's constraint).
@group(0) @binding(2) var<storage, read> queries: array<f32>;
@group(0) @binding(3) var<storage, read_write> points: array<f32>;

var<workgroup> best_v: array<f32, WG>;
var<workgroup> best_i: array<u32, WG>;
var<workgroup> sums: array<vec3<f32>, WG>;

// One workgroup per heatmap. Softmax normalisation cancels in the windowed
// mean (sum p·c / sum p), so only exp(v - max) is needed; the reference's
// 1e-12 floor can never bind because the argmax cell is in the window.
@compute @workgroup_size(WG)
fn soft_argmax(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let image = wid.x + wid.y * nwg.x;
    if image >= p.queries * p.frames {
        return;
    }
    let cells = p.h * p.w;
    let base = image * cells;
    let l = lid.x;
    var v = -3.0e38;
    var vi = 0u;
    for (var i = l; i < cells; i += WG) {
        let x = logits[base + i] * p.temperature;
        if x > v {
            v = x;
            vi = i;
        }
    }
    best_v[l] = v;
    best_i[l] = vi;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if l < s {
            let ov = best_v[l + s];
            let oi = best_i[l + s];
            // torch.argmax returns the first maximum.
            if ov > best_v[l] || (ov == best_v[l] && oi < best_i[l]) {
                best_v[l] = ov;
                best_i[l] = oi;
            }
        }
        workgroupBarrier();
    }
    let m = best_v[0];
    let am = best_i[0];
    let ax = f32(am % p.w) + 0.5;
    let ay = f32(am / p.w) + 0.5;
    var acc = vec3<f32>(0.0);
    for (var i = l; i < cells; i += WG) {
        let cx = f32(i % p.w) + 0.5;
        let cy = f32(i / p.w) + 0.5;
        let d2 = (cx - ax) * (cx - ax) + (cy - ay) * (cy - ay);
        if d2 < p.threshold * p.threshold {
            let e = exp(logits[base + i] * p.temperature - m);
            acc += vec3<f32>(e * cx, e * cy, e);
        }
    }
    sums[l] = acc;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if l < s {
            sums[l] += sums[l + s];
        }
        workgroupBarrier();
    }
    if l == 0u {
        let q = image / p.frames;
        let t = p.frame0 + image % p.frames;
        var xy = sums[0].xy / max(sums[0].z, 1e-12) * vec2<f32>(p.scale_x, p.scale_y);
        // round() in WGSL is half-to-even, as torch.round.
        if round(queries[3u * q]) == f32(t) {
            xy = vec2<f32>(queries[3u * q + 2u], queries[3u * q + 1u]);
        }
        let o = 2u * (q * p.total_frames + t);
        points[o] = xy.x;
        points[o + 1u] = xy.y;
    }
}

// The convolutions of the head, fused per 16x16 tile of a heatmap so the
// 16-channel hidden activation never leaves workgroup memory:
// h = relu(hid1(cost)) (3x3, pad 1), heat = hid2(h) (3x3, pad 1), and the
// occlusion branch's relu(hid3(pad(h, (0, 2, 0, 2)))) (3x3, stride 2),
// summed over the tile's outputs per channel (the branch only needs the
// spatial mean). Weights packed: w1 [16,9], b1 [16], w2 [16,9], b2 [1],
// w3 [32,16,9], b3 [32].
const TILE: u32 = 16u;
const HALO: u32 = 18u;
const CV_SIDE: u32 = 20u;
const HID: u32 = 16u;
const OCC: u32 = 32u;
const W1: u32 = 0u;
const B1: u32 = 144u;
const W2: u32 = 160u;
const B2: u32 = 304u;
const W3: u32 = 305u;
const B3: u32 = 4913u;

struct HeadParams {
    images: u32,
    h: u32,
    w: u32,
    tiles_x: u32,
    tiles_y: u32,
    // hid3's output size.
    oh: u32,
    ow: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> hp: HeadParams;
@group(0) @binding(1) var<storage, read> cost: array<f32>;
@group(0) @binding(2) var<storage, read> head_w: array<f32>;
@group(0) @binding(3) var<storage, read_write> heat: array<f32>;
@group(0) @binding(4) var<storage, read_write> partial: array<f32>;

var<workgroup> cv_tile: array<f32, 400>;
var<workgroup> h_tile: array<f32, 5184>;
var<workgroup> occ_sum: array<f32, 256>;

@compute @workgroup_size(256)
fn head_tile(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let group = wid.x + wid.y * nwg.x;
    let tiles = hp.tiles_x * hp.tiles_y;
    if group >= hp.images * tiles {
        return;
    }
    let image = group / tiles;
    let ty = (group % tiles) / hp.tiles_x;
    let tx = group % hp.tiles_x;
    let y0 = i32(ty * TILE);
    let x0 = i32(tx * TILE);
    let hh = i32(hp.h);
    let ww = i32(hp.w);
    let base = image * hp.h * hp.w;
    for (var i = tid; i < CV_SIDE * CV_SIDE; i += 256u) {
        let y = y0 - 2 + i32(i / CV_SIDE);
        let x = x0 - 2 + i32(i % CV_SIDE);
        var v = 0.0;
        if y >= 0 && y < hh && x >= 0 && x < ww {
            v = cost[base + u32(y) * hp.w + u32(x)];
        }
        cv_tile[i] = v;
    }
    workgroupBarrier();
    // h over the tile and a 1-cell halo (zero outside the image: hid2's padding,
    // and hid3's bottom/right padding).
    for (var i = tid; i < HID * HALO * HALO; i += 256u) {
        let c = i / (HALO * HALO);
        let r = (i % (HALO * HALO)) / HALO;
        let q = i % HALO;
        let y = y0 - 1 + i32(r);
        let x = x0 - 1 + i32(q);
        var v = 0.0;
        if y >= 0 && y < hh && x >= 0 && x < ww {
            v = head_w[B1 + c];
            for (var k = 0u; k < 9u; k++) {
                v += head_w[W1 + c * 9u + k] * cv_tile[(r + k / 3u) * CV_SIDE + q + k % 3u];
            }
            v = max(v, 0.0);
        }
        h_tile[i] = v;
    }
    workgroupBarrier();
    let py = tid / TILE;
    let px = tid % TILE;
    if y0 + i32(py) < hh && x0 + i32(px) < ww {
        var v = head_w[B2];
        for (var c = 0u; c < HID; c++) {
            for (var k = 0u; k < 9u; k++) {
                v += head_w[W2 + c * 9u + k] * h_tile[c * HALO * HALO + (py + k / 3u) * HALO + px + k % 3u];
            }
        }
        heat[base + (u32(y0) + py) * hp.w + u32(x0) + px] = v;
    }
    // hid3: thread = (output channel, output row of the tile's 8x8), 8 columns each.
    let oc = tid % OCC;
    let oyl = tid / OCC;
    let oy = ty * 8u + oyl;
    var acc: array<f32, 8>;
    for (var j = 0u; j < 8u; j++) {
        acc[j] = head_w[B3 + oc];
    }
    for (var c = 0u; c < HID; c++) {
        for (var k = 0u; k < 9u; k++) {
            let wk = head_w[W3 + (oc * HID + c) * 9u + k];
            let row = c * HALO * HALO + (2u * oyl + k / 3u + 1u) * HALO + k % 3u + 1u;
            for (var j = 0u; j < 8u; j++) {
                acc[j] += wk * h_tile[row + 2u * j];
            }
        }
    }
    var s = 0.0;
    for (var j = 0u; j < 8u; j++) {
        if oy < hp.oh && tx * 8u + j < hp.ow {
            s += max(acc[j], 0.0);
        }
    }
    occ_sum[tid] = s;
    workgroupBarrier();
    if tid < OCC {
        var t = 0.0;
        for (var g = 0u; g < 8u; g++) {
            t += occ_sum[g * OCC + tid];
        }
        partial[group * OCC + tid] = t;
    }
}

// The occlusion branch's MLP on the spatial mean of relu(hid3):
// relu(hid4) (32 -> 16), occ_out (16 -> 2). Weights packed: w4 [16,32],
// b4 [16], w5 [2,16], b5 [2].
struct MlpParams {
    queries: u32,
    frames: u32,
    frame0: u32,
    total_frames: u32,
    tiles: u32,
    // 1 / (oh * ow).
    inv_cells: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> mp: MlpParams;
@group(0) @binding(1) var<storage, read> tile_sums: array<f32>;
@group(0) @binding(2) var<storage, read> mlp_w: array<f32>;
@group(0) @binding(3) var<storage, read_write> occ_logits: array<f32>;

@compute @workgroup_size(WG)
fn occlusion_head(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let image = gid.x + gid.y * nwg.x * WG;
    if image >= mp.queries * mp.frames {
        return;
    }
    var mean: array<f32, 32>;
    for (var c = 0u; c < OCC; c++) {
        var t = 0.0;
        for (var k = 0u; k < mp.tiles; k++) {
            t += tile_sums[(image * mp.tiles + k) * OCC + c];
        }
        mean[c] = t * mp.inv_cells;
    }
    var hidden: array<f32, 16>;
    for (var o = 0u; o < 16u; o++) {
        var v = mlp_w[512u + o];
        for (var c = 0u; c < OCC; c++) {
            v += mlp_w[o * OCC + c] * mean[c];
        }
        hidden[o] = max(v, 0.0);
    }
    let q = image / mp.frames;
    let t = mp.frame0 + image % mp.frames;
    for (var o = 0u; o < 2u; o++) {
        var v = mlp_w[560u + o];
        for (var c = 0u; c < 16u; c++) {
            v += mlp_w[528u + o * 16u + c] * hidden[c];
        }
        occ_logits[2u * (q * mp.total_frames + t) + o] = v;
    }
}
