// Kernels over one axis of a tensor viewed as [outer, axis, inner]: one
// workgroup per line (o, j); its WG invocations stride along the axis and
// combine partial results in workgroup memory. Lines of any length stay
// within llvmpipe's loop budget per invocation, and reads of neighbouring
// invocations are adjacent when inner = 1 (layer norm), as GPUs want.

override WG: u32 = 64u;

struct LineParams {
    outer: u32,
    axis: u32,
    inner: u32,
    // normalize: 0 = gamma/beta per axis element (layer norm), 1 = per
    // channel `(line / inner) % channels` (instance norm), 2 = no affine.
    affine: u32,
    eps: f32,
    has_beta: u32,
    channels: u32,
    // Softmax only: the output's axis length (>= axis); the extra entries
    // are zero, so the probabilities can feed a matmul padded to vec4.
    y_axis: u32,
}

@group(0) @binding(0) var<uniform> p: LineParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read> gamma: array<f32>;
@group(0) @binding(4) var<storage, read> beta: array<f32>;

var<workgroup> scratch: array<f32, WG>;

// Tree reduction over the workgroup (WG is a power of two); every
// invocation gets the result. `is_max` picks max instead of sum.
fn combine(lid: u32, value: f32, is_max: bool) -> f32 {
    scratch[lid] = value;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s /= 2u) {
        if lid < s {
            let other = scratch[lid + s];
            scratch[lid] = select(scratch[lid] + other, max(scratch[lid], other), is_max);
        }
        workgroupBarrier();
    }
    let r = scratch[0];
    workgroupBarrier();
    return r;
}

fn line_of(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

fn line_base(line: u32) -> u32 {
    return (line / p.inner) * p.axis * p.inner + line % p.inner;
}

@compute @workgroup_size(WG)
fn softmax(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let line = line_of(wid, nwg);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var m = -3.402823e38;
    for (var a = lid; a < p.axis; a += WG) {
        m = max(m, x[base + a * p.inner]);
    }
    m = combine(lid, m, true);
    var s = 0.0;
    for (var a = lid; a < p.axis; a += WG) {
        s += exp(x[base + a * p.inner] - m);
    }
    let inv = 1.0 / combine(lid, s, false);
    let ybase = (line / p.inner) * p.y_axis * p.inner + line % p.inner;
    for (var a = lid; a < p.y_axis; a += WG) {
        var e = 0.0;
        if a < p.axis {
            e = exp(x[base + a * p.inner] - m) * inv;
        }
        y[ybase + a * p.inner] = e;
    }
}

// Mean over the axis; y is [outer, inner].
@compute @workgroup_size(WG)
fn mean(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let line = line_of(wid, nwg);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var s = 0.0;
    for (var a = lid; a < p.axis; a += WG) {
        s += x[base + a * p.inner];
    }
    s = combine(lid, s, false);
    if lid == 0u {
        y[line] = s / f32(p.axis);
    }
}

// x / max(||x||_2, eps) along the axis (torch.nn.functional.normalize).
@compute @workgroup_size(WG)
fn l2_normalize(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let line = line_of(wid, nwg);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var s = 0.0;
    for (var a = lid; a < p.axis; a += WG) {
        let v = x[base + a * p.inner];
        s += v * v;
    }
    let inv = 1.0 / max(sqrt(combine(lid, s, false)), p.eps);
    for (var a = lid; a < p.axis; a += WG) {
        let k = base + a * p.inner;
        y[k] = x[k] * inv;
    }
}

// (x - mean) / sqrt(var + eps) * gamma + beta, biased variance, two passes
// (mean first) so large offsets do not cancel.
@compute @workgroup_size(WG)
fn normalize(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let line = line_of(wid, nwg);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var s = 0.0;
    for (var a = lid; a < p.axis; a += WG) {
        s += x[base + a * p.inner];
    }
    let mu = combine(lid, s, false) / f32(p.axis);
    var v = 0.0;
    for (var a = lid; a < p.axis; a += WG) {
        let d = x[base + a * p.inner] - mu;
        v += d * d;
    }
    let rstd = inverseSqrt(combine(lid, v, false) / f32(p.axis) + p.eps);
    let c = (line / p.inner) % max(p.channels, 1u);
    for (var a = lid; a < p.axis; a += WG) {
        let k = base + a * p.inner;
        var g = 1.0;
        var bb = 0.0;
        if p.affine == 0u {
            g = gamma[a];
            if p.has_beta != 0u {
                bb = beta[a];
            }
        } else if p.affine == 1u {
            g = gamma[c];
            if p.has_beta != 0u {
                bb = beta[c];
            }
        }
        y[k] = (x[k] - mu) * rstd * g + bb;
    }
}
