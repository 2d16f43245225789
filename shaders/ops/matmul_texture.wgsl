// The subgroup matmul of matmul_subgroup.wgsl with both operands read from
// rgba32float array textures (one layer per batch item) instead of storage
// buffers. On llvmpipe a storage load is a loop over the SIMD lanes with a
// bounds check each, while a texel fetch is a vector gather: this kernel
// runs about 1.5x faster there (BENCHMARKS.md). A texel holds 4 consecutive
// values along K of A ([M, K] -> texel (k/4, m)), and of B along N
// ([K, N] -> texel (n/4, k)) or along K when trans_b ([N, K] -> (k/4, n)).
//#include "common/matmul.wgsl"

override WG: u32 = 8u;

@group(0) @binding(1) var a_tex: texture_2d_array<f32>;
@group(0) @binding(2) var b_tex: texture_2d_array<f32>;

// One workgroup is one subgroup of 8 lanes; workgroup (x, y, z) covers
// columns 32x.., rows 32y.., batch z.
@compute @workgroup_size(WG, 1, 1)
fn matmul_sg_texture(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let batch = wid.z;
    let m0 = wid.y * 32u;
    let n0 = wid.x * 32u + lane * 4u;
    // Layer of each operand: a_batch_stride / b_batch_stride are 0 for an
    // operand broadcast over the batch, else 1.
    let la = i32(batch * min(p.a_batch_stride, 1u));
    let lb = i32(batch * min(p.b_batch_stride, 1u));
    let k4 = p.k / 4u;
    // Clamped so every lane stays in bounds (and active, for the broadcasts);
    // duplicated rows and columns are never stored.
    let ar0 = i32(min(m0 + lane, p.m - 1u));
    let ar1 = i32(min(m0 + 8u + lane, p.m - 1u));
    let ar2 = i32(min(m0 + 16u + lane, p.m - 1u));
    let ar3 = i32(min(m0 + 24u + lane, p.m - 1u));
    let c0 = i32(min(n0, p.n - 1u));
    let c1 = i32(min(n0 + 1u, p.n - 1u));
    let c2 = i32(min(n0 + 2u, p.n - 1u));
    let c3 = i32(min(n0 + 3u, p.n - 1u));
    let ncol4 = i32(min(n0, p.n - 4u) / 4u);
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
        let kx = i32(kq);
        if p.trans_b != 0u {
            bm = transpose(mat4x4<f32>(
                textureLoad(b_tex, vec2<i32>(kx, c0), lb, 0),
                textureLoad(b_tex, vec2<i32>(kx, c1), lb, 0),
                textureLoad(b_tex, vec2<i32>(kx, c2), lb, 0),
                textureLoad(b_tex, vec2<i32>(kx, c3), lb, 0),
            ));
        } else {
            let ky = kx * 4;
            bm = mat4x4<f32>(
                textureLoad(b_tex, vec2<i32>(ncol4, ky), lb, 0),
                textureLoad(b_tex, vec2<i32>(ncol4, ky + 1), lb, 0),
                textureLoad(b_tex, vec2<i32>(ncol4, ky + 2), lb, 0),
                textureLoad(b_tex, vec2<i32>(ncol4, ky + 3), lb, 0),
            );
        }
        let av0 = textureLoad(a_tex, vec2<i32>(kx, ar0), la, 0);
        let av1 = textureLoad(a_tex, vec2<i32>(kx, ar1), la, 0);
        let av2 = textureLoad(a_tex, vec2<i32>(kx, ar2), la, 0);
        let av3 = textureLoad(a_tex, vec2<i32>(kx, ar3), la, 0);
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
