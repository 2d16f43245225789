// Kernels over one axis of a tensor viewed as [outer, axis, inner]: each
// invocation owns one line (o, j) and walks its `axis` elements, which keeps
// reductions exact and barrier-free (barriers are costly on CPU adapters).
//#include "common/grid.wgsl"

override WG: u32 = 64u;

struct LineParams {
    outer: u32,
    axis: u32,
    inner: u32,
    // norm: 0 = gamma/beta per axis element (layer norm), 1 = per channel
    // `(line / channels_div) % channels` (instance norm), 2 = no affine.
    affine: u32,
    eps: f32,
    has_beta: u32,
    channels: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: LineParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read> gamma: array<f32>;
@group(0) @binding(4) var<storage, read> beta: array<f32>;

fn line_base(line: u32) -> u32 {
    let o = line / p.inner;
    let j = line % p.inner;
    return o * p.axis * p.inner + j;
}

@compute @workgroup_size(WG)
fn softmax(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let line = linear_id(gid, nwg, WG);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var m = -3.402823e38;
    for (var a = 0u; a < p.axis; a++) {
        m = max(m, x[base + a * p.inner]);
    }
    var s = 0.0;
    for (var a = 0u; a < p.axis; a++) {
        s += exp(x[base + a * p.inner] - m);
    }
    let inv = 1.0 / s;
    for (var a = 0u; a < p.axis; a++) {
        let k = base + a * p.inner;
        y[k] = exp(x[k] - m) * inv;
    }
}

// Mean over the axis; y is [outer, inner].
@compute @workgroup_size(WG)
fn mean(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let line = linear_id(gid, nwg, WG);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var s = 0.0;
    for (var a = 0u; a < p.axis; a++) {
        s += x[base + a * p.inner];
    }
    y[line] = s / f32(p.axis);
}

// x / max(||x||_2, eps) along the axis (torch.nn.functional.normalize).
@compute @workgroup_size(WG)
fn l2_normalize(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let line = linear_id(gid, nwg, WG);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var s = 0.0;
    for (var a = 0u; a < p.axis; a++) {
        let v = x[base + a * p.inner];
        s += v * v;
    }
    let inv = 1.0 / max(sqrt(s), p.eps);
    for (var a = 0u; a < p.axis; a++) {
        let k = base + a * p.inner;
        y[k] = x[k] * inv;
    }
}

// (x - mean) / sqrt(var + eps) * gamma + beta, biased variance, two passes
// (mean first) so large offsets do not cancel.
@compute @workgroup_size(WG)
fn normalize(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let line = linear_id(gid, nwg, WG);
    if line >= p.outer * p.inner {
        return;
    }
    let base = line_base(line);
    var s = 0.0;
    for (var a = 0u; a < p.axis; a++) {
        s += x[base + a * p.inner];
    }
    let mu = s / f32(p.axis);
    var v = 0.0;
    for (var a = 0u; a < p.axis; a++) {
        let d = x[base + a * p.inner] - mu;
        v += d * d;
    }
    let rstd = inverseSqrt(v / f32(p.axis) + p.eps);
    let c = (line / p.inner) % max(p.channels, 1u);
    for (var a = 0u; a < p.axis; a++) {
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
