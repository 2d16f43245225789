// Softmax for CPU adapters: one subgroup per line, no workgroup memory and
// no barriers (each barrier switches coroutines on llvmpipe). The lanes
// stride along the axis and combine by subgroupMax / subgroupAdd; exp is
// computed once per entry (stored, then scaled in place). WG must not exceed
// the adapter's smallest subgroup, so the workgroup is one subgroup.

override WG: u32 = 8u;

struct LineParams {
    outer: u32,
    axis: u32,
    inner: u32,
    affine: u32,
    eps: f32,
    has_beta: u32,
    channels: u32,
    // The output's axis length (>= axis); the extra entries are zero.
    y_axis: u32,
}

@group(0) @binding(0) var<uniform> p: LineParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG)
fn softmax_sg(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let line = wid.x + wid.y * nwg.x;
    // Uniform per workgroup, so the subgroup operations below see every lane.
    if line >= p.outer * p.inner {
        return;
    }
    let base = (line / p.inner) * p.axis * p.inner + line % p.inner;
    let ybase = (line / p.inner) * p.y_axis * p.inner + line % p.inner;
    var m = -3.402823e38;
    for (var a = lid; a < p.axis; a += WG) {
        m = max(m, x[base + a * p.inner]);
    }
    m = subgroupMax(m);
    var s = 0.0;
    for (var a = lid; a < p.axis; a += WG) {
        let e = exp(x[base + a * p.inner] - m);
        y[ybase + a * p.inner] = e;
        s += e;
    }
    let inv = 1.0 / subgroupAdd(s);
    for (var a = lid; a < p.y_axis; a += WG) {
        let k = ybase + a * p.inner;
        if a < p.axis {
            y[k] *= inv;
        } else {
            y[k] = 0.0;
        }
    }
}
