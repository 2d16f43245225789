// The engine's own fill: zeros for fresh tensors, NaN for the poisoned pool.
//#include "common/grid.wgsl"

override WG: u32 = 256u;

struct FillParams {
    n: u32,
    value: f32,
}

@group(0) @binding(0) var<uniform> p: FillParams;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(WG)
fn fill(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i < p.n {
        out[i] = p.value;
    }
}
