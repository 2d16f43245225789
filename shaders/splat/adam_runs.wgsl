// Adam four values to an invocation: the update of adam.wgsl on vec4 loads
// and stores, a quarter of the storage accesses (on llvmpipe each access at
// a per-lane address is a scalar loop over the lanes; on a GPU a 16-byte
// access is as cheap as a 4-byte one). adam.wgsl takes the last len % 4
// values of a chunk, whose binding this one cannot hold.
//#include "common/grid.wgsl"

override WG: u32 = 256u;

// adam.wgsl's, `start` unused.
struct AdamParams {
    n: u32,
    row: u32,
    head: u32,
    head_lr: f32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    correction1: f32,
    correction2_sqrt: f32,
    start: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: AdamParams;
@group(0) @binding(1) var<storage, read_write> param: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> grad: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> m: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> v: array<vec4<f32>>;

// Values 4k .. 4k + 3 of the first n (a multiple of 4).
@compute @workgroup_size(WG)
fn adam_step4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_id(gid, nwg, WG);
    if 4u * k >= p.n {
        return;
    }
    let g = grad[k];
    let m1 = p.beta1 * m[k] + (1.0 - p.beta1) * g;
    let v1 = p.beta2 * v[k] + (1.0 - p.beta2) * g * g;
    m[k] = m1;
    v[k] = v1;
    let i = vec4<u32>(4u * k) + vec4<u32>(0u, 1u, 2u, 3u);
    let lr = select(vec4<f32>(p.lr), vec4<f32>(p.head_lr), i % p.row < vec4<u32>(p.head));
    param[k] -= lr / p.correction1 * m1 / (sqrt(v1) / p.correction2_sqrt + p.eps);
}
