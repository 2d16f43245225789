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
