// Matmul for CPU adapters with 8-wide subgroups (lavapipe on AVX2): each
// storage load is issued once per SIMD lane there, so loads, not FMAs, bound
// the speed. A subgroup computes 32 rows x 32 columns of C: lane l loads only
// its own 4 columns of B and four rows of A, and the 32 rows of A reach every
// lane by subgroupBroadcast, a register shuffle. That is 8 vec4 loads per
// 512 FMAs per lane, against 48 for the plain vec4 kernel. K (and N unless
// trans_b) must be multiples of 4; Rust picks this kernel only where the
// adapter's subgroup size is exactly 8.
//#include "common/matmul.wgsl"

override WG: u32 = 8u;

@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;

// One workgroup is one subgroup of 8 lanes; workgroup (x, y, z) covers
// columns 32x.., rows 32y.., batch z.
@compute @workgroup_size(WG, 1, 1)
fn matmul_sg(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let batch = wid.z;
    let m0 = wid.y * 32u;
    let n0 = wid.x * 32u + lane * 4u;
    let k4 = p.k / 4u;
    let n4 = p.n / 4u;
    let abase = batch * p.a_batch_stride / 4u;
    let bbase = batch * p.b_batch_stride / 4u;
    // Clamped so every lane stays in bounds (and active, for the broadcasts);
    // duplicated rows and columns are never stored.
    let arow0 = abase + min(m0 + 0u + lane, p.m - 1u) * k4;
    let arow1 = abase + min(m0 + 8u + lane, p.m - 1u) * k4;
    let arow2 = abase + min(m0 + 16u + lane, p.m - 1u) * k4;
    let arow3 = abase + min(m0 + 24u + lane, p.m - 1u) * k4;
    let cn = min(n0, p.n - 1u);
    let c0 = bbase + cn * k4;
    let c1 = bbase + min(n0 + 1u, p.n - 1u) * k4;
    let c2 = bbase + min(n0 + 2u, p.n - 1u) * k4;
    let c3 = bbase + min(n0 + 3u, p.n - 1u) * k4;
    let ncol4 = bbase + min(n0, p.n - 4u) / 4u;
    var acc0 = vec4<f32>();
    var acc1 = vec4<f32>();
    var acc2 = vec4<f32>();
    var acc3 = vec4<f32>();
    var acc4 = vec4<f32>();
    var acc5 = vec4<f32>();
    var acc6 = vec4<f32>();
    var acc7 = vec4<f32>();
    var acc8 = vec4<f32>();
    var acc9 = vec4<f32>();
    var acc10 = vec4<f32>();
    var acc11 = vec4<f32>();
    var acc12 = vec4<f32>();
    var acc13 = vec4<f32>();
    var acc14 = vec4<f32>();
    var acc15 = vec4<f32>();
    var acc16 = vec4<f32>();
    var acc17 = vec4<f32>();
    var acc18 = vec4<f32>();
    var acc19 = vec4<f32>();
    var acc20 = vec4<f32>();
    var acc21 = vec4<f32>();
    var acc22 = vec4<f32>();
    var acc23 = vec4<f32>();
    var acc24 = vec4<f32>();
    var acc25 = vec4<f32>();
    var acc26 = vec4<f32>();
    var acc27 = vec4<f32>();
    var acc28 = vec4<f32>();
    var acc29 = vec4<f32>();
    var acc30 = vec4<f32>();
    var acc31 = vec4<f32>();
    for (var kq = 0u; kq < k4; kq++) {
        // bm's columns are the 4 k-rows of B restricted to this lane's 4 columns.
        var bm: mat4x4<f32>;
        if p.trans_b != 0u {
            bm = transpose(mat4x4<f32>(b[c0 + kq], b[c1 + kq], b[c2 + kq], b[c3 + kq]));
        } else {
            let rb = ncol4 + kq * 4u * n4;
            bm = mat4x4<f32>(b[rb], b[rb + n4], b[rb + 2u * n4], b[rb + 3u * n4]);
        }
        let av0 = a[arow0 + kq];
        let av1 = a[arow1 + kq];
        let av2 = a[arow2 + kq];
        let av3 = a[arow3 + kq];
        acc0 += bm * subgroupBroadcast(av0, 0u);
        acc1 += bm * subgroupBroadcast(av0, 1u);
        acc2 += bm * subgroupBroadcast(av0, 2u);
        acc3 += bm * subgroupBroadcast(av0, 3u);
        acc4 += bm * subgroupBroadcast(av0, 4u);
        acc5 += bm * subgroupBroadcast(av0, 5u);
        acc6 += bm * subgroupBroadcast(av0, 6u);
        acc7 += bm * subgroupBroadcast(av0, 7u);
        acc8 += bm * subgroupBroadcast(av1, 0u);
        acc9 += bm * subgroupBroadcast(av1, 1u);
        acc10 += bm * subgroupBroadcast(av1, 2u);
        acc11 += bm * subgroupBroadcast(av1, 3u);
        acc12 += bm * subgroupBroadcast(av1, 4u);
        acc13 += bm * subgroupBroadcast(av1, 5u);
        acc14 += bm * subgroupBroadcast(av1, 6u);
        acc15 += bm * subgroupBroadcast(av1, 7u);
        acc16 += bm * subgroupBroadcast(av2, 0u);
        acc17 += bm * subgroupBroadcast(av2, 1u);
        acc18 += bm * subgroupBroadcast(av2, 2u);
        acc19 += bm * subgroupBroadcast(av2, 3u);
        acc20 += bm * subgroupBroadcast(av2, 4u);
        acc21 += bm * subgroupBroadcast(av2, 5u);
        acc22 += bm * subgroupBroadcast(av2, 6u);
        acc23 += bm * subgroupBroadcast(av2, 7u);
        acc24 += bm * subgroupBroadcast(av3, 0u);
        acc25 += bm * subgroupBroadcast(av3, 1u);
        acc26 += bm * subgroupBroadcast(av3, 2u);
        acc27 += bm * subgroupBroadcast(av3, 3u);
        acc28 += bm * subgroupBroadcast(av3, 4u);
        acc29 += bm * subgroupBroadcast(av3, 5u);
        acc30 += bm * subgroupBroadcast(av3, 6u);
        acc31 += bm * subgroupBroadcast(av3, 7u);
    }
    store_row(batch, m0 + 0u, n0, acc0);
    store_row(batch, m0 + 1u, n0, acc1);
    store_row(batch, m0 + 2u, n0, acc2);
    store_row(batch, m0 + 3u, n0, acc3);
    store_row(batch, m0 + 4u, n0, acc4);
    store_row(batch, m0 + 5u, n0, acc5);
    store_row(batch, m0 + 6u, n0, acc6);
    store_row(batch, m0 + 7u, n0, acc7);
    store_row(batch, m0 + 8u, n0, acc8);
    store_row(batch, m0 + 9u, n0, acc9);
    store_row(batch, m0 + 10u, n0, acc10);
    store_row(batch, m0 + 11u, n0, acc11);
    store_row(batch, m0 + 12u, n0, acc12);
    store_row(batch, m0 + 13u, n0, acc13);
    store_row(batch, m0 + 14u, n0, acc14);
    store_row(batch, m0 + 15u, n0, acc15);
    store_row(batch, m0 + 16u, n0, acc16);
    store_row(batch, m0 + 17u, n0, acc17);
    store_row(batch, m0 + 18u, n0, acc18);
    store_row(batch, m0 + 19u, n0, acc19);
    store_row(batch, m0 + 20u, n0, acc20);
    store_row(batch, m0 + 21u, n0, acc21);
    store_row(batch, m0 + 22u, n0, acc22);
    store_row(batch, m0 + 23u, n0, acc23);
    store_row(batch, m0 + 24u, n0, acc24);
    store_row(batch, m0 + 25u, n0, acc25);
    store_row(batch, m0 + 26u, n0, acc26);
    store_row(batch, m0 + 27u, n0, acc27);
    store_row(batch, m0 + 28u, n0, acc28);
    store_row(batch, m0 + 29u, n0, acc29);
    store_row(batch, m0 + 30u, n0, acc30);
    store_row(batch, m0 + 31u, n0, acc31);
}
