// The register-blocked matmul of matmul.wgsl with every operand read as
// vec4 (K, and N unless trans_b, multiples of 4). On CPU adapters each
// storage load is issued per SIMD lane, so a vec4 load costs little more
// than a scalar one: this kernel does 4x the work per load instruction.
// Each invocation owns 8 rows x 4 columns of C.
//#include "common/matmul.wgsl"

override WG_X: u32 = 8u;
override WG_Y: u32 = 8u;

@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;

@compute @workgroup_size(WG_X, WG_Y, 1)
fn matmul_vec4(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n0 = gid.x * 4u;
    let m0 = gid.y * 8u;
    let batch = gid.z;
    if n0 >= p.n || m0 >= p.m {
        return;
    }
    let k4 = p.k / 4u;
    let n4 = p.n / 4u;
    let abase = batch * p.a_batch_stride / 4u;
    let bbase = batch * p.b_batch_stride / 4u;
    // Clamped rows/columns keep loads in bounds; duplicates are never stored.
    let r0 = abase + min(m0, p.m - 1u) * k4;
    let r1 = abase + min(m0 + 1u, p.m - 1u) * k4;
    let r2 = abase + min(m0 + 2u, p.m - 1u) * k4;
    let r3 = abase + min(m0 + 3u, p.m - 1u) * k4;
    let r4 = abase + min(m0 + 4u, p.m - 1u) * k4;
    let r5 = abase + min(m0 + 5u, p.m - 1u) * k4;
    let r6 = abase + min(m0 + 6u, p.m - 1u) * k4;
    let r7 = abase + min(m0 + 7u, p.m - 1u) * k4;
    var acc0 = vec4<f32>();
    var acc1 = vec4<f32>();
    var acc2 = vec4<f32>();
    var acc3 = vec4<f32>();
    var acc4 = vec4<f32>();
    var acc5 = vec4<f32>();
    var acc6 = vec4<f32>();
    var acc7 = vec4<f32>();
    for (var kq = 0u; kq < k4; kq++) {
        // B as a 4x4 block: rows are k, columns are n0..n0+3.
        var bm: mat4x4<f32>;
        if p.trans_b != 0u {
            let c0 = bbase + min(n0, p.n - 1u) * k4 + kq;
            let c1 = bbase + min(n0 + 1u, p.n - 1u) * k4 + kq;
            let c2 = bbase + min(n0 + 2u, p.n - 1u) * k4 + kq;
            let c3 = bbase + min(n0 + 3u, p.n - 1u) * k4 + kq;
            // Columns of bm are n, rows are k: bm * a_vec sums over k.
            bm = transpose(mat4x4<f32>(b[c0], b[c1], b[c2], b[c3]));
        } else {
            let rb = bbase + kq * 4u * n4 + gid.x;
            bm = mat4x4<f32>(b[rb], b[rb + n4], b[rb + 2u * n4], b[rb + 3u * n4]);
        }
        // acc_i[j] += sum_k a_i[k] * B[k][j]  ==  acc_i += bm * a_i with bm's columns = rows of B.
        acc0 += bm * a[r0 + kq];
        acc1 += bm * a[r1 + kq];
        acc2 += bm * a[r2 + kq];
        acc3 += bm * a[r3 + kq];
        acc4 += bm * a[r4 + kq];
        acc5 += bm * a[r5 + kq];
        acc6 += bm * a[r6 + kq];
        acc7 += bm * a[r7 + kq];
    }
    store_row(batch, m0, n0, acc0);
    store_row(batch, m0 + 1u, n0, acc1);
    store_row(batch, m0 + 2u, n0, acc2);
    store_row(batch, m0 + 3u, n0, acc3);
    store_row(batch, m0 + 4u, n0, acc4);
    store_row(batch, m0 + 5u, n0, acc5);
    store_row(batch, m0 + 6u, n0, acc6);
    store_row(batch, m0 + 7u, n0, acc7);
}
