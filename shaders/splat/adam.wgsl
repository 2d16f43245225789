// Adam on one parameter buffer (a chunk of it at a time): the moments and the
// parameters updated in place, with bias correction as PyTorch's Adam. The
// first `head` values of every row of `row` values take their own rate (the
// SH DC beside the higher degrees, in one buffer). adam_runs.wgsl updates
// four values to an invocation; this kernel takes a chunk's values from
// `start` on, the ones after its last whole four.
//#include "common/grid.wgsl"

override WG: u32 = 256u;

struct AdamParams {
    n: u32,
    row: u32,
    head: u32,
    head_lr: f32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    // 1 - beta1^t and sqrt(1 - beta2^t).
    correction1: f32,
    correction2_sqrt: f32,
    start: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: AdamParams;
@group(0) @binding(1) var<storage, read_write> param: array<f32>;
@group(0) @binding(2) var<storage, read> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;

@compute @workgroup_size(WG)
fn adam_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = p.start + linear_id(gid, nwg, WG);
    if i >= p.n {
        return;
    }
    let g = grad[i];
    let m1 = p.beta1 * m[i] + (1.0 - p.beta1) * g;
    let v1 = p.beta2 * v[i] + (1.0 - p.beta2) * g * g;
    m[i] = m1;
    v[i] = v1;
    // PyTorch: p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
    let lr = select(p.lr, p.head_lr, i % p.row < p.head);
    param[i] -= lr / p.correction1 * m1 / (sqrt(v1) / p.correction2_sqrt + p.eps);
}
