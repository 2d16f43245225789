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
// columns 32x.., rows 64y.., batch z. Row r of the tile is lane r % 8's
// load number r / 8.
@compute @workgroup_size(WG, 1, 1)
fn matmul_sg_texture(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let batch = wid.z;
    let m0 = wid.y * 64u;
    let n0 = wid.x * 32u + lane * 4u;
    // Layer of each operand: a_batch_stride / b_batch_stride are 0 for an
    // operand broadcast over the batch, else 1.
    let la = i32(batch * min(p.a_batch_stride, 1u));
    let lb = i32(batch * min(p.b_batch_stride, 1u));
    let k4 = p.k / 4u;
    // Clamped so every lane stays in bounds (and active, for the broadcasts);
    // duplicated rows and columns are never stored.
//#unroll G 8
    let ar{G} = i32(min(m0 + {G*8} + lane, p.m - 1u));
//#end
    let c0 = i32(min(n0, p.n - 1u));
    let c1 = i32(min(n0 + 1u, p.n - 1u));
    let c2 = i32(min(n0 + 2u, p.n - 1u));
    let c3 = i32(min(n0 + 3u, p.n - 1u));
    let ncol4 = i32(min(n0, p.n - 4u) / 4u);
//#unroll R 64
    var acc{R} = vec4<f32>();
//#end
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
//#unroll G 8
        let av{G} = textureLoad(a_tex, vec2<i32>(kx, ar{G}), la, 0);
//#end
//#unroll R 64
        acc{R} += bm * subgroupBroadcast(av{R/8}, {R%8}u);
//#end
    }
//#unroll R 64
    store_row(batch, m0 + {R}u, n0, acc{R});
//#end
}
