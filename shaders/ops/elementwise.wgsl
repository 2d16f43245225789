// Elementwise kernels: unary (scale/shift + activation), broadcasting binary ops.
//#include "common/activation.wgsl"
//#include "common/grid.wgsl"

override WG: u32 = 256u;

struct UnaryParams {
    n: u32,
    act: u32,
    scale: f32,
    shift: f32,
}

// Shapes and strides of up to 8 dims, packed in vec4s for uniform layout rules.
struct BinaryParams {
    n: u32,
    op: u32,
    rank: u32,
    act: u32,
    shape: array<vec4<u32>, 2>,
    stride_a: array<vec4<u32>, 2>,
    stride_b: array<vec4<u32>, 2>,
}

const OP_ADD: u32 = 0u;
const OP_SUB: u32 = 1u;
const OP_MUL: u32 = 2u;
const OP_DIV: u32 = 3u;

@group(0) @binding(0) var<uniform> unary_p: UnaryParams;
@group(0) @binding(0) var<uniform> binary_p: BinaryParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> unary_out: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> binary_out: array<f32>;

@compute @workgroup_size(WG)
fn unary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i < unary_p.n {
        unary_out[i] = activate(x[i] * unary_p.scale + unary_p.shift, unary_p.act);
    }
}

@compute @workgroup_size(WG)
fn binary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= binary_p.n {
        return;
    }
    var rem = i;
    var ia = 0u;
    var ib = 0u;
    for (var d = i32(binary_p.rank) - 1; d >= 0; d -= 1) {
        let size = binary_p.shape[d / 4][d % 4];
        let coord = rem % size;
        rem = rem / size;
        ia += coord * binary_p.stride_a[d / 4][d % 4];
        ib += coord * binary_p.stride_b[d / 4][d % 4];
    }
    let va = a[ia];
    let vb = b[ib];
    var r: f32;
    switch binary_p.op {
        case 0u: { r = va + vb; }
        case 1u: { r = va - vb; }
        case 2u: { r = va * vb; }
        default: { r = va / vb; }
    }
    binary_out[i] = activate(r, binary_p.act);
}

// vec4 forms for contiguous data whose length is a multiple of 4 (n counts
// vec4s): a quarter of the invocations, whose fixed cost dominates on CPU
// adapters, and 16-byte accesses.
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> unary_out4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> a4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> binary_out4: array<vec4<f32>>;

fn activate4(v: vec4<f32>, act: u32) -> vec4<f32> {
    return vec4<f32>(activate(v.x, act), activate(v.y, act), activate(v.z, act), activate(v.w, act));
}

@compute @workgroup_size(WG)
fn unary4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i < unary_p.n {
        unary_out4[i] = activate4(x4[i] * unary_p.scale + unary_p.shift, unary_p.act);
    }
}

// Same-shape operands only (no broadcasting).
@compute @workgroup_size(WG)
fn binary4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= binary_p.n {
        return;
    }
    let va = a4[i];
    let vb = b4[i];
    var r: vec4<f32>;
    switch binary_p.op {
        case 0u: { r = va + vb; }
        case 1u: { r = va - vb; }
        case 2u: { r = va * vb; }
        default: { r = va / vb; }
    }
    binary_out4[i] = activate4(r, binary_p.act);
}
