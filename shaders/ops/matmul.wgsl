// Batched C = act(alpha * A op(B) + bias): A is [batch, M, K]; B is [batch, K, N],
// or [batch, N, K] when trans_b (PyTorch's Linear weight layout). A batch
// stride of 0 broadcasts one matrix over the batch. bias is [N].
//
// Each invocation accumulates a 4x4 block of C in registers. `matmul_reg`
// streams A and B straight from storage (best on CPU adapters, where caches
// do the tiling and barriers are expensive); `matmul_tiled` stages BK-deep
// slices of both operands in workgroup memory (best on GPUs).
//#include "common/matmul.wgsl"

override WG_X: u32 = 8u;
override WG_Y: u32 = 8u;
override BK: u32 = 16u;

@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;

fn b_index(base: u32, kk: u32, col: u32) -> u32 {
    if p.trans_b != 0u {
        return base + col * p.k + kk;
    }
    return base + kk * p.n + col;
}

fn store_block(batch: u32, m0: u32, n0: u32, acc: array<vec4<f32>, 4>) {
    for (var i = 0u; i < 4u; i++) {
        store_row(batch, m0 + i, n0, acc[i]);
    }
}

@compute @workgroup_size(WG_X, WG_Y, 1)
fn matmul_reg(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n0 = gid.x * 4u;
    let m0 = gid.y * 4u;
    let batch = gid.z;
    if n0 >= p.n || m0 >= p.m {
        return;
    }
    let abase = batch * p.a_batch_stride;
    let bbase = batch * p.b_batch_stride;
    // Clamped indices keep every load in bounds without branches; the
    // duplicated rows and columns are never stored.
    let r0 = abase + min(m0, p.m - 1u) * p.k;
    let r1 = abase + min(m0 + 1u, p.m - 1u) * p.k;
    let r2 = abase + min(m0 + 2u, p.m - 1u) * p.k;
    let r3 = abase + min(m0 + 3u, p.m - 1u) * p.k;
    let c0 = min(n0, p.n - 1u);
    let c1 = min(n0 + 1u, p.n - 1u);
    let c2 = min(n0 + 2u, p.n - 1u);
    let c3 = min(n0 + 3u, p.n - 1u);
    var acc: array<vec4<f32>, 4>;
    for (var kk = 0u; kk < p.k; kk++) {
        let bv = vec4<f32>(
            b[b_index(bbase, kk, c0)],
            b[b_index(bbase, kk, c1)],
            b[b_index(bbase, kk, c2)],
            b[b_index(bbase, kk, c3)],
        );
        acc[0] += a[r0 + kk] * bv;
        acc[1] += a[r1 + kk] * bv;
        acc[2] += a[r2 + kk] * bv;
        acc[3] += a[r3 + kk] * bv;
    }
    store_block(batch, m0, n0, acc);
}

override TILE_M: u32 = WG_Y * 4u;
override TILE_N: u32 = WG_X * 4u;
var<workgroup> a_tile: array<f32, TILE_M * BK>;
var<workgroup> b_tile: array<f32, TILE_N * BK>;

@compute @workgroup_size(WG_X, WG_Y, 1)
fn matmul_tiled(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let tile_m = TILE_M;
    let tile_n = TILE_N;
    let batch = wid.z;
    let m_base = wid.y * tile_m;
    let n_base = wid.x * tile_n;
    let abase = batch * p.a_batch_stride;
    let bbase = batch * p.b_batch_stride;
    let threads = WG_X * WG_Y;
    let t = lid.y * WG_X + lid.x;
    var acc: array<vec4<f32>, 4>;
    for (var k0 = 0u; k0 < p.k; k0 += BK) {
        // Cooperative loads, zero-padded past the matrix edges.
        for (var e = t; e < tile_m * BK; e += threads) {
            let row = m_base + e / BK;
            let kk = k0 + e % BK;
            var v = 0.0;
            if row < p.m && kk < p.k {
                v = a[abase + row * p.k + kk];
            }
            a_tile[e] = v;
        }
        for (var e = t; e < tile_n * BK; e += threads) {
            let kk = k0 + e / tile_n;
            let col = n_base + e % tile_n;
            var v = 0.0;
            if col < p.n && kk < p.k {
                v = b[b_index(bbase, kk, col)];
            }
            b_tile[e] = v;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            let bo = kk * tile_n + lid.x * 4u;
            let bv = vec4<f32>(b_tile[bo], b_tile[bo + 1u], b_tile[bo + 2u], b_tile[bo + 3u]);
            let ao = lid.y * 4u * BK + kk;
            acc[0] += a_tile[ao] * bv;
            acc[1] += a_tile[ao + BK] * bv;
            acc[2] += a_tile[ao + 2u * BK] * bv;
            acc[3] += a_tile[ao + 3u * BK] * bv;
        }
        workgroupBarrier();
    }
    store_block(batch, m_base + lid.y * 4u, n_base + lid.x * 4u, acc);
}
