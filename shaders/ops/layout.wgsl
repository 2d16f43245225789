// Strided copies: permute, narrow and expand are strided reads (gather);
// writing into part of a larger tensor (concat) is a strided write (scatter).
//#include "common/grid.wgsl"

override WG: u32 = 256u;

// `shape` is the iteration shape; `stride` and `offset` address the strided side.
struct StridedParams {
    n: u32,
    rank: u32,
    offset: u32,
    _pad: u32,
    shape: array<vec4<u32>, 2>,
    stride: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: StridedParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn strided_index(i: u32) -> u32 {
    var rem = i;
    var idx = p.offset;
    for (var d = i32(p.rank) - 1; d >= 0; d -= 1) {
        let size = p.shape[d / 4][d % 4];
        idx += (rem % size) * p.stride[d / 4][d % 4];
        rem = rem / size;
    }
    return idx;
}

@compute @workgroup_size(WG)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i < p.n {
        dst[i] = src[strided_index(i)];
    }
}

@compute @workgroup_size(WG)
fn scatter(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i < p.n {
        dst[strided_index(i)] = src[i];
    }
}
