// What adam.wgsl and adam_runs.wgsl share: the step's constants and the
// update, written for four values (adam.wgsl uses one lane of it; WGSL has
// no generics). src/splat/adam.rs mirrors AdamParams.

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
    // adam.wgsl's first value in the chunk (adam_runs.wgsl takes those before it).
    start: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: AdamParams;

struct AdamUpdate {
    m: vec4<f32>,
    v: vec4<f32>,
    // Subtracted from the parameters.
    step: vec4<f32>,
}

// The moments and the step of values `i` (their index in the chunk, for the
// row's rate) from their gradient and moments.
fn adam_update(i: vec4<u32>, g: vec4<f32>, m: vec4<f32>, v: vec4<f32>) -> AdamUpdate {
    let m1 = p.beta1 * m + (1.0 - p.beta1) * g;
    let v1 = p.beta2 * v + (1.0 - p.beta2) * g * g;
    // PyTorch: p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
    let lr = select(vec4<f32>(p.lr), vec4<f32>(p.head_lr), i % p.row < vec4<u32>(p.head));
    return AdamUpdate(m1, v1, lr / p.correction1 * m1 / (sqrt(v1) / p.correction2_sqrt + p.eps));
}
