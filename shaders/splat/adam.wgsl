// Adam on one parameter buffer (a chunk of it at a time): the moments and the
// parameters updated in place, with bias correction as PyTorch's Adam. The
// first `head` values of every row of `row` values take their own rate (the
// SH DC beside the higher degrees, in one buffer). adam_runs.wgsl updates
// four values to an invocation; this kernel takes a chunk's values from
// `start` on, the ones after its last whole four.
//#include "common/grid.wgsl"
//#include "splat/common/adam.wgsl"

override WG: u32 = 256u;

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
    let u = adam_update(vec4<u32>(i), vec4<f32>(grad[i]), vec4<f32>(m[i]), vec4<f32>(v[i]));
    m[i] = u.m.x;
    v[i] = u.v.x;
    param[i] -= u.step.x;
}
