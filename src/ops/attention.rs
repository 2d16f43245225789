//! Multi-head attention with an online softmax (flash-style): the score
//! matrix is never stored, so any sequence length fits the binding limit.

use bytemuck::{Pod, Zeroable};

use super::elementwise::check_u32;
use super::{grid_1d, launch, layout, HostTensor, Matmul, Softmax};
use crate::gpu::{AdapterClass, GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/attention.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/attention.wgsl");

const WG: u32 = 64;
/// Keys one invocation walks: with the head dim at its maximum this stays far
/// below llvmpipe's 65,535-iteration limit per invocation.
const KEYS_PER_CHUNK: usize = 256;
/// Largest head dimension the kernel holds in registers (as vec4s).
pub const MAX_HEAD_DIM: usize = 128;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct AttentionParams {
    batch: u32,
    heads: u32,
    nq: u32,
    nk: u32,
    d: u32,
    scale: f32,
    q_row: u32,
    q_off: u32,
    q_batch: u32,
    k_row: u32,
    k_off: u32,
    k_batch: u32,
    v_row: u32,
    v_off: u32,
    v_batch: u32,
    o_batch: u32,
    chunks: u32,
    keys_per_chunk: u32,
    o_off: u32,
    _pad: u32,
}

crate::kernel_entry!(static ATTENTION_PARTIAL: AttentionParams = SHADER, "attention_partial";);
crate::kernel_entry!(static ATTENTION_COMBINE: AttentionParams = SHADER, "attention_combine";);

/// softmax(scale Q Kᵀ) V per head. Q is `[B, Nq, H·D]`, K and V are
/// `[B, Nk, H·D]`, the output is `[B, Nq, H·D]` (heads side by side, as
/// `nn.MultiheadAttention` and ViT blocks lay them out).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attention {
    /// Kernel override; `None` picks by adapter class.
    pub kernel: Option<AttentionKernel>,
    /// Number of heads.
    pub heads: usize,
    /// Score scale; `None` is 1/√D.
    pub scale: Option<f32>,
}

/// How attention is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttentionKernel {
    /// One kernel with an online softmax over key chunks; no score matrix.
    Flash,
    /// Per block of queries: scores by matmul, softmax, then P V by matmul,
    /// with the block sized so its scores fit the binding limit and 64 MiB.
    /// On CPU adapters the subgroup matmul makes this several times faster.
    MatmulTiles,
}

impl AttentionKernel {
    /// The variant measured fastest for an adapter class (see BENCHMARKS.md).
    pub fn for_class(class: AdapterClass) -> Self {
        match class {
            AdapterClass::Cpu => AttentionKernel::MatmulTiles,
            AdapterClass::Gpu => AttentionKernel::Flash,
        }
    }
}

struct Operand {
    row: usize,
    off: usize,
    batch_stride: usize,
}

impl Attention {
    /// `heads` heads, scale 1/√D, kernel chosen by adapter.
    pub fn new(heads: usize) -> Self {
        Self {
            kernel: None,
            heads,
            scale: None,
        }
    }

    fn head_dim(&self, width: usize) -> Result<usize> {
        if self.heads == 0 || width % self.heads != 0 {
            return Err(GpuError::shape(
                "attention",
                format!("width {width} not divisible by {} heads", self.heads),
            ));
        }
        let d = width / self.heads;
        if d > MAX_HEAD_DIM || d % 4 != 0 {
            return Err(GpuError::shape(
                "attention",
                format!("head dim {d} must be a multiple of 4 and at most {MAX_HEAD_DIM}"),
            ));
        }
        Ok(d)
    }

    fn scale(&self, d: usize) -> f32 {
        self.scale.unwrap_or(1.0 / (d as f32).sqrt())
    }

    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        ctx: &GpuContext,
        (b, nq, nk, d): (usize, usize, usize, usize),
        (q, qo): (&Tensor, Operand),
        (k, ko): (&Tensor, Operand),
        (v, vo): (&Tensor, Operand),
    ) -> Result<Tensor> {
        let width = self.heads * d;
        check_u32("attention", b * nq.max(nk) * width * 3)?;
        let kernel = self
            .kernel
            .unwrap_or_else(|| AttentionKernel::for_class(ctx.kernel_class()));
        if kernel == AttentionKernel::MatmulTiles {
            return self.run_tiles(ctx, (b, nq, nk, d), (q, qo), (k, ko), (v, vo));
        }
        let out = Tensor::uninit(ctx, &[b, nq, width])?;
        let chunks = nk.div_ceil(KEYS_PER_CHUNK).max(1);
        // Partial results per (query, chunk): d/4 + 1 vec4s. Query blocks keep
        // them under the binding limit and 64 MiB.
        let per_query = b * self.heads * chunks * (d / 4 + 1) * 16;
        let budget = ctx.max_binding_bytes().min(64 << 20) as usize;
        let block = (budget / per_query).clamp(1, nq.max(1));
        let partial_spec = ATTENTION_PARTIAL
            .kernel()
            .with("WG", WG)
            .with("D4", (d / 4) as u32);
        let combine_spec = ATTENTION_COMBINE.kernel().with("WG", WG);
        for q0 in (0..nq).step_by(block) {
            let nqb = block.min(nq - q0);
            let p = AttentionParams {
                batch: b as u32,
                heads: self.heads as u32,
                nq: nqb as u32,
                nk: nk as u32,
                d: d as u32,
                scale: self.scale(d),
                q_row: qo.row as u32,
                q_off: (qo.off + q0 * qo.row) as u32,
                q_batch: qo.batch_stride as u32,
                k_row: ko.row as u32,
                k_off: ko.off as u32,
                k_batch: ko.batch_stride as u32,
                v_row: vo.row as u32,
                v_off: vo.off as u32,
                v_batch: vo.batch_stride as u32,
                o_batch: (nq * width) as u32,
                chunks: chunks as u32,
                keys_per_chunk: KEYS_PER_CHUNK as u32,
                o_off: (q0 * width) as u32,
                _pad: 0,
            };
            let rows = b * self.heads * nqb;
            let partial = Tensor::uninit(ctx, &[rows, chunks, d / 4 + 1, 4])?;
            let groups = grid_1d(ctx, rows * chunks, WG);
            launch(ctx, &partial_spec, &p, &[q, k, v, &partial], groups)?;
            launch(
                ctx,
                &combine_spec,
                &p,
                &[&partial, &out],
                grid_1d(ctx, rows, WG),
            )?;
        }
        Ok(out)
    }

    /// The matmul-tile path: heads made contiguous (`[B·H, N, D]`), then per
    /// block of queries S = scale Q Kᵀ, softmax over keys, O = P V, written
    /// back into `[B, Nq, H·D]`.
    fn run_tiles(
        &self,
        ctx: &GpuContext,
        (b, nq, nk, d): (usize, usize, usize, usize),
        (q, qo): (&Tensor, Operand),
        (k, ko): (&Tensor, Operand),
        (v, vo): (&Tensor, Operand),
    ) -> Result<Tensor> {
        let h = self.heads;
        let heads_major = |t: &Tensor, o: &Operand, n: usize| {
            layout::strided_copy(ctx, t, &[b, h, n, d], &[o.batch_stride, d, o.row, 1], o.off)
        };
        let (qh, kh) = (heads_major(q, &qo, nq)?, heads_major(k, &ko, nk)?);
        let kh = kh.reshape(&[b * h, nk, d])?;
        // P V runs on the vec4 kernels only when its inner size is a multiple
        // of 4: pad the keys of V (and later of P) with zeros.
        let nk4 = nk.next_multiple_of(4);
        let vh = Tensor::zeros(ctx, &[b * h, nk4, d])?;
        let v_stride = [vo.batch_stride, d, vo.row, 1];
        let vsrc = layout::strided_copy(ctx, v, &[b, h, nk, d], &v_stride, vo.off)?;
        layout::scatter(ctx, &vsrc, &vh, &[b * h, nk, d], &[nk4 * d, d, 1], 0)?;
        let out = Tensor::uninit(ctx, &[b, nq, h * d])?;
        let budget = ctx.max_binding_bytes().min(64 << 20) as usize;
        let block = (budget / (b * h * nk4 * 4).max(1)).clamp(1, nq.max(1));
        let scores = Matmul {
            trans_b: true,
            alpha: self.scale(d),
            ..Matmul::default()
        };
        for q0 in (0..nq).step_by(block) {
            let nqb = block.min(nq - q0);
            let qt = layout::strided_copy(ctx, &qh, &[b * h, nqb, d], &[nq * d, d, 1], q0 * d)?;
            let s = scores.forward(ctx, &qt, &kh, None)?;
            let p = Softmax { axis: 2 }.forward_padded(ctx, &s, nk4)?;
            let o = Matmul::default().forward(ctx, &p, &vh, None)?;
            // o[b, h, i, c] -> out[b, q0 + i, h, c]
            let stride = [nq * h * d, d, h * d, 1];
            layout::scatter(ctx, &o, &out, &[b, h, nqb, d], &stride, q0 * h * d)?;
        }
        Ok(out)
    }

    /// Attention over separate Q, K, V tensors.
    pub fn forward(&self, ctx: &GpuContext, q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
        let (&[b, nq, w], &[bk, nk, wk], &[bv, nv, wv]) = (q.shape(), k.shape(), v.shape()) else {
            return Err(GpuError::shape("attention", "expects [B, N, H*D] operands"));
        };
        if (bk, wk) != (b, w) || (bv, nv, wv) != (b, nk, w) {
            return Err(GpuError::shape(
                "attention",
                format!(
                    "Q {:?}, K {:?}, V {:?} do not agree",
                    q.shape(),
                    k.shape(),
                    v.shape()
                ),
            ));
        }
        let d = self.head_dim(w)?;
        let op = |n: usize| Operand {
            row: w,
            off: 0,
            batch_stride: n * w,
        };
        self.run(ctx, (b, nq, nk, d), (q, op(nq)), (k, op(nk)), (v, op(nk)))
    }

    /// Self-attention straight from a fused projection `[B, N, 3·H·D]` laid
    /// out (Q | K | V), as ViT `qkv` linears produce it.
    pub fn forward_fused(&self, ctx: &GpuContext, qkv: &Tensor) -> Result<Tensor> {
        let &[b, n, w3] = qkv.shape() else {
            return Err(GpuError::shape(
                "attention",
                format!("fused qkv must be [B, N, 3W], got {:?}", qkv.shape()),
            ));
        };
        if w3 % 3 != 0 {
            return Err(GpuError::shape(
                "attention",
                format!("fused width {w3} not divisible by 3"),
            ));
        }
        let w = w3 / 3;
        let d = self.head_dim(w)?;
        let op = |i: usize| Operand {
            row: w3,
            off: i * w,
            batch_stride: n * w3,
        };
        self.run(ctx, (b, n, n, d), (qkv, op(0)), (qkv, op(1)), (qkv, op(2)))
    }

    /// CPU reference: the full score matrix and a plain softmax, in f64.
    pub fn reference(&self, q: &HostTensor, k: &HostTensor, v: &HostTensor) -> HostTensor {
        let (b, nq, w) = (q.shape[0], q.shape[1], q.shape[2]);
        let nk = k.shape[1];
        let d = self.head_dim(w).expect("valid width");
        let scale = self.scale(d) as f64;
        let mut out = vec![0f32; b * nq * w];
        for bi in 0..b {
            for h in 0..self.heads {
                for i in 0..nq {
                    let qrow = &q.data[(bi * nq + i) * w + h * d..][..d];
                    let scores: Vec<f64> = (0..nk)
                        .map(|j| {
                            let krow = &k.data[(bi * nk + j) * w + h * d..][..d];
                            scale
                                * qrow
                                    .iter()
                                    .zip(krow)
                                    .map(|(a, b)| *a as f64 * *b as f64)
                                    .sum::<f64>()
                        })
                        .collect();
                    let m = scores.iter().cloned().fold(f64::MIN, f64::max);
                    let e: Vec<f64> = scores.iter().map(|s| (s - m).exp()).collect();
                    let z: f64 = e.iter().sum();
                    for c in 0..d {
                        let s: f64 = (0..nk)
                            .map(|j| e[j] * v.data[(bi * nk + j) * w + h * d + c] as f64)
                            .sum();
                        out[(bi * nq + i) * w + h * d + c] = (s / z) as f32;
                    }
                }
            }
        }
        HostTensor::new(&[b, nq, w], out)
    }
}
