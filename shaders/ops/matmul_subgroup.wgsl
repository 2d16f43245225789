// Matmul for CPU adapters with 8-wide subgroups (lavapipe on AVX2): each
// storage load is issued once per SIMD lane there (about 12 FMAs' worth of
// time per scalar), so loads, not FMAs, bound the speed. A subgroup computes
// 64 rows x 32 columns of C: lane l loads only its own 4 columns of B and
// eight rows of A, and the 64 rows of A reach every lane by
// subgroupBroadcast, a register shuffle. That is 12 vec4 loads per 1024 FMAs
// per lane (48 per 64 in the plain vec4 kernel); 64 rows measured 1.4-1.6x
// faster than 32 on lavapipe although the accumulators spill (BENCHMARKS.md).
// K (and N unless trans_b) must be multiples of 4; Rust picks this kernel
// only where the adapter's subgroup size is exactly 8.
//#include "common/matmul.wgsl"

override WG: u32 = 8u;

@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;

// One workgroup is one subgroup of 8 lanes; workgroup (x, y, z) covers
// columns 32x.., rows 64y.., batch z. Row r of the tile is lane r % 8's
// load number r / 8.
@compute @workgroup_size(WG, 1, 1)
fn matmul_sg(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let batch = wid.z;
    let m0 = wid.y * 64u;
    let n0 = wid.x * 32u + lane * 4u;
    let k4 = p.k / 4u;
    let n4 = p.n / 4u;
    let abase = batch * p.a_batch_stride / 4u;
    let bbase = batch * p.b_batch_stride / 4u;
    // Clamped so every lane stays in bounds (and active, for the broadcasts);
    // duplicated rows and columns are never stored.
//#unroll G 8
    let arow{G} = abase + min(m0 + {G*8} + lane, p.m - 1u) * k4;
//#end
    let c0 = bbase + min(n0, p.n - 1u) * k4;
    let c1 = bbase + min(n0 + 1u, p.n - 1u) * k4;
    let c2 = bbase + min(n0 + 2u, p.n - 1u) * k4;
    let c3 = bbase + min(n0 + 3u, p.n - 1u) * k4;
    let ncol4 = bbase + min(n0, p.n - 4u) / 4u;
//#unroll R 64
    var acc{R} = vec4<f32>();
//#end
    for (var kq = 0u; kq < k4; kq++) {
        // bm's columns are the 4 k-rows of B restricted to this lane's 4 columns.
        var bm: mat4x4<f32>;
        if p.trans_b != 0u {
            bm = transpose(mat4x4<f32>(b[c0 + kq], b[c1 + kq], b[c2 + kq], b[c3 + kq]));
        } else {
            let rb = ncol4 + kq * 4u * n4;
            bm = mat4x4<f32>(b[rb], b[rb + n4], b[rb + 2u * n4], b[rb + 3u * n4]);
        }
//#unroll G 8
        let av{G} = a[arow{G} + kq];
//#end
//#unroll R 64
        acc{R} += bm * subgroupBroadcast(av{R/8}, {R%8}u);
//#end
    }
//#unroll R 64
    store_row(batch, m0 + {R}u, n0, acc{R});
//#end
}
