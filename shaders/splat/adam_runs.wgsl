// Adam four values to an invocation: the update of adam.wgsl on vec4 loads
// and stores, a quarter of the storage accesses (on llvmpipe each access at
// a per-lane address is a scalar loop over the lanes; on a GPU a 16-byte
// access is as cheap as a 4-byte one). adam.wgsl takes the last len % 4
// values of a chunk, whose binding this one cannot hold.
//#include "common/grid.wgsl"
//#include "splat/common/adam.wgsl"

override WG: u32 = 256u;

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
    let u = adam_update(vec4<u32>(4u * k) + vec4<u32>(0u, 1u, 2u, 3u), grad[k], m[k], v[k]);
    m[k] = u.m;
    v[k] = u.v;
    param[k] -= u.step;
}
