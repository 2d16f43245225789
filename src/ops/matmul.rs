//! Batched matrix multiplication with optional transposed B, bias and fused activation.

use bytemuck::{Pod, Zeroable};

use super::{launch, Activation, HostTensor};
use crate::gpu::{AdapterClass, GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/matmul.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/matmul.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct MatmulParams {
    m: u32,
    n: u32,
    k: u32,
    batch: u32,
    a_batch_stride: u32,
    b_batch_stride: u32,
    trans_b: u32,
    act: u32,
    has_bias: u32,
    alpha: f32,
    _pad: [u32; 2],
}

/// `shaders/ops/matmul_vec4.wgsl`.
pub static SHADER_VEC4: Shader = crate::shader!("ops/matmul_vec4.wgsl");

/// `shaders/ops/matmul_texture.wgsl`.
pub static SHADER_TEXTURE: Shader = crate::shader!("ops/matmul_texture.wgsl");

/// Rows of C per subgroup in the `Subgroup8` kernels (the `//#unroll` counts
/// in their shaders).
const SUBGROUP_TILE_ROWS: u32 = 64;

/// `shaders/ops/matmul_subgroup.wgsl`.
pub static SHADER_SUBGROUP: Shader = crate::shader!("ops/matmul_subgroup.wgsl");

crate::kernel_entry!(static MATMUL_SG: MatmulParams = SHADER_SUBGROUP, "matmul_sg";);
crate::kernel_entry!(static MATMUL_SG_TEXTURE: MatmulParams = SHADER_TEXTURE, "matmul_sg_texture";);
crate::kernel_entry!(static MATMUL_VEC4: MatmulParams = SHADER_VEC4, "matmul_vec4";);
crate::kernel_entry!(static MATMUL_REG: MatmulParams = SHADER, "matmul_reg";);
crate::kernel_entry!(static MATMUL_TILED: MatmulParams = SHADER, "matmul_tiled";);

/// Which matmul kernel runs, and its tile shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatmulKernel {
    /// Register-blocked 4x4 per invocation, operands from storage.
    Register {
        /// Workgroup width (invocations along N).
        wg_x: u32,
        /// Workgroup height (invocations along M).
        wg_y: u32,
    },
    /// Register-blocked 8x4 per invocation with vec4 loads; needs K (and N
    /// unless `trans_b`) to be multiples of 4, else falls back to `Register`.
    Vec4 {
        /// Workgroup width (invocations along N).
        wg_x: u32,
        /// Workgroup height (invocations along M).
        wg_y: u32,
    },
    /// 64 rows x 32 columns per 8-lane subgroup, A shared by subgroup
    /// broadcasts; needs subgroups of exactly 8 and the `Vec4` shape rules,
    /// else falls back to `Vec4`.
    Subgroup8,
    /// `Subgroup8` reading both operands from array textures (texel fetches
    /// are vector gathers on llvmpipe, storage loads are not); needs K (and N
    /// unless `trans_b`) to be multiples of 64 and sizes within the texture
    /// limits, else falls back to `Subgroup8`.
    Subgroup8Texture,
    /// Workgroup-memory tiled; tile is (4 wg_y) x (4 wg_x), `bk` deep.
    Tiled {
        /// Workgroup width.
        wg_x: u32,
        /// Workgroup height.
        wg_y: u32,
        /// Depth of the staged K slice.
        bk: u32,
    },
}

impl MatmulKernel {
    /// The kernel measured fastest for an adapter class (see BENCHMARKS.md).
    pub fn for_class(class: AdapterClass) -> Self {
        match class {
            AdapterClass::Cpu => MatmulKernel::Subgroup8Texture,
            AdapterClass::Gpu => MatmulKernel::Tiled {
                wg_x: 16,
                wg_y: 16,
                bk: 16,
            },
        }
    }
}

/// C = act(alpha * A op(B) + bias).
///
/// A is `[.., M, K]`, or `[.., K, M]` with `trans_a`; B is `[.., K, N]`, or
/// `[.., N, K]` with `trans_b`.
/// Leading dimensions are the batch; an operand of rank 2 broadcasts over it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Matmul {
    /// A is stored `[K, M]`; it is transposed into a temporary first (the
    /// kernels read A along K).
    pub trans_a: bool,
    /// B is stored `[N, K]` (PyTorch `Linear` weight layout).
    pub trans_b: bool,
    /// Scale on the product (before bias).
    pub alpha: f32,
    /// Fused activation.
    pub act: Activation,
    /// Kernel override; `None` picks by adapter class.
    pub kernel: Option<MatmulKernel>,
    /// The bias is `[M]`, one value per row of C (a conv's per-channel bias
    /// when C is `[Cout, pixels]`), instead of `[N]`.
    pub bias_per_row: bool,
}

impl Default for Matmul {
    fn default() -> Self {
        Self {
            trans_a: false,
            trans_b: false,
            alpha: 1.0,
            act: Activation::None,
            kernel: None,
            bias_per_row: false,
        }
    }
}

fn array_view() -> wgpu::TextureViewDescriptor<'static> {
    wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    }
}

/// `t` viewed as `layers` matrices of `rows x cols` in an rgba32float array
/// texture, 4 consecutive columns per texel (copied in the pending batch).
fn operand_texture(
    ctx: &GpuContext,
    t: &Tensor,
    rows: usize,
    cols: usize,
    layers: usize,
) -> wgpu::Texture {
    let texture = ctx.device().create_texture(&wgpu::TextureDescriptor {
        label: Some("matmul operand"),
        size: wgpu::Extent3d {
            width: (cols / 4) as u32,
            height: rows as u32,
            depth_or_array_layers: layers as u32,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    ctx.copy_buffer_to_texture(t.buffer(), &texture, (cols * 4) as u32, rows as u32);
    texture
}

fn last_two_swapped(rank: usize) -> super::Permute {
    let mut perm: Vec<usize> = (0..rank).collect();
    if rank >= 2 {
        perm.swap(rank - 2, rank - 1);
    }
    super::Permute { perm }
}

struct Dims {
    batch: usize,
    m: usize,
    n: usize,
    k: usize,
    a_batched: bool,
    b_batched: bool,
    out_shape: Vec<usize>,
}

impl Dims {
    /// (rows, columns) of A and of B as stored.
    fn operand_shapes(&self, trans_b: bool) -> (usize, usize, usize, usize) {
        if trans_b {
            (self.m, self.k, self.n, self.k)
        } else {
            (self.m, self.k, self.k, self.n)
        }
    }
}

impl Matmul {
    /// The kernel that runs for operands of these shapes on `ctx`: the one
    /// asked for (or the adapter class's), after the fallbacks its shape
    /// rules and the adapter impose (`Subgroup8*` need 8-lane subgroups,
    /// `Vec4` needs K, and N unless `trans_b`, to be multiples of 4).
    pub fn kernel_for(&self, ctx: &GpuContext, a: &[usize], b: &[usize]) -> Result<MatmulKernel> {
        let d = self.dims(a, b, None)?;
        Ok(self.resolve(ctx, &d))
    }

    fn resolve(&self, ctx: &GpuContext, d: &Dims) -> MatmulKernel {
        let requested = self
            .kernel
            .unwrap_or_else(|| MatmulKernel::for_class(ctx.kernel_class()));
        let vec4_ok = d.k > 0 && d.k % 4 == 0 && (self.trans_b || d.n % 4 == 0);
        let sg8 = ctx.features().subgroups
            && ctx.adapter_info().subgroup_min_size == 8
            && ctx.adapter_info().subgroup_max_size == 8;
        let (a_rows, a_cols, b_rows, b_cols) = d.operand_shapes(self.trans_b);
        let lim = ctx.limits();
        // Texture rows must be whole 256-byte copy rows: 64 floats.
        let texture_ok = a_cols % 64 == 0
            && b_cols % 64 == 0
            && a_rows.max(b_rows) <= lim.max_texture_dimension_2d as usize
            && a_cols.max(b_cols) / 4 <= lim.max_texture_dimension_2d as usize
            && d.batch <= lim.max_texture_array_layers as usize;
        let kernel = match requested {
            MatmulKernel::Subgroup8Texture if !texture_ok => MatmulKernel::Subgroup8,
            k => k,
        };
        let kernel = match kernel {
            MatmulKernel::Subgroup8 | MatmulKernel::Subgroup8Texture if !(sg8 && vec4_ok) => {
                MatmulKernel::Vec4 { wg_x: 8, wg_y: 8 }
            }
            k => k,
        };
        let kernel = match kernel {
            MatmulKernel::Vec4 { wg_x, wg_y } if !vec4_ok => MatmulKernel::Register { wg_x, wg_y },
            k => k,
        };
        if kernel != requested {
            log::debug!(
                "matmul {}x{}x{}: {requested:?} falls back to {kernel:?}",
                d.m,
                d.k,
                d.n
            );
        }
        kernel
    }

    /// x W^T + b, as `torch.nn.Linear` computes it.
    pub fn linear() -> Self {
        Self {
            trans_b: true,
            ..Self::default()
        }
    }

    fn dims(&self, a: &[usize], b: &[usize], bias: Option<&[usize]>) -> Result<Dims> {
        let err = |msg: String| GpuError::shape("matmul", msg);
        if a.len() < 2 || b.len() < 2 {
            return Err(err(format!("operands need rank >= 2, got {a:?} and {b:?}")));
        }
        let (m, k) = (a[a.len() - 2], a[a.len() - 1]);
        let (kb, n) = if self.trans_b {
            (b[b.len() - 1], b[b.len() - 2])
        } else {
            (b[b.len() - 2], b[b.len() - 1])
        };
        if k != kb {
            return Err(err(format!(
                "inner dimensions differ: A {a:?}, B {b:?} (trans_b = {})",
                self.trans_b
            )));
        }
        let a_batch = &a[..a.len() - 2];
        let b_batch = &b[..b.len() - 2];
        let batch_shape = match (a_batch.is_empty(), b_batch.is_empty()) {
            (_, true) => a_batch,
            (true, false) => b_batch,
            (false, false) if a_batch == b_batch => a_batch,
            _ => return Err(err(format!("batch dimensions differ: A {a:?}, B {b:?}"))),
        };
        if let Some(bs) = bias {
            let want = if self.bias_per_row { m } else { n };
            if bs != [want] {
                return Err(err(format!("bias shape {bs:?}, expected [{want}]")));
            }
        }
        let mut out_shape = batch_shape.to_vec();
        out_shape.extend([m, n]);
        Ok(Dims {
            batch: batch_shape.iter().product(),
            m,
            n,
            k,
            a_batched: !a_batch.is_empty(),
            b_batched: !b_batch.is_empty(),
            out_shape,
        })
    }

    /// Runs on the GPU.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        a: &Tensor,
        b: &Tensor,
        bias: Option<&Tensor>,
    ) -> Result<Tensor> {
        if self.trans_a {
            let at = last_two_swapped(a.rank()).forward(ctx, a)?;
            let mm = Matmul {
                trans_a: false,
                ..*self
            };
            return mm.forward(ctx, &at, b, bias);
        }
        let d = self.dims(a.shape(), b.shape(), bias.map(|t| t.shape()))?;
        let c = Tensor::uninit(ctx, &d.out_shape)?;
        let params = MatmulParams {
            m: d.m as u32,
            n: d.n as u32,
            k: d.k as u32,
            batch: d.batch as u32,
            a_batch_stride: if d.a_batched { (d.m * d.k) as u32 } else { 0 },
            b_batch_stride: if d.b_batched { (d.k * d.n) as u32 } else { 0 },
            trans_b: self.trans_b as u32,
            act: self.act as u32,
            // 0: none, 1: per column, 2: per row (shaders/common/matmul.wgsl).
            has_bias: match (bias.is_some(), self.bias_per_row) {
                (false, _) => 0,
                (true, false) => 1,
                (true, true) => 2,
            },
            alpha: self.alpha,
            _pad: [0; 2],
        };
        let bias_t = bias.unwrap_or(ctx.placeholder());
        let kernel = self.resolve(ctx, &d);
        let (a_rows, a_cols, b_rows, b_cols) = d.operand_shapes(self.trans_b);
        // Loop iterations one invocation runs (llvmpipe ends it, silently,
        // past 65,535): per K step of the tiled kernel its two cooperative
        // loads and the BK-deep product all count.
        let k_loop = match kernel {
            MatmulKernel::Register { .. } => d.k,
            MatmulKernel::Tiled { wg_x, wg_y, bk } => {
                let threads = (wg_x * wg_y) as usize;
                let loads = |tile: u32| (tile * bk) as usize;
                let per_step = 1
                    + loads(4 * wg_y).div_ceil(threads)
                    + loads(4 * wg_x).div_ceil(threads)
                    + bk as usize;
                d.k.div_ceil(bk as usize) * per_step
            }
            _ => d.k / 4,
        };
        ctx.check_loop_budget(&format!("matmul ({kernel:?})"), k_loop as u64)?;
        let (spec, tile_x, tile_y) = match kernel {
            MatmulKernel::Subgroup8Texture => {
                let layers = |batched: bool| if batched { d.batch } else { 1 };
                let ta = operand_texture(ctx, a, a_rows, a_cols, layers(d.a_batched));
                let tb = operand_texture(ctx, b, b_rows, b_cols, layers(d.b_batched));
                let spec = MATMUL_SG_TEXTURE.kernel().with("WG", 8);
                let groups = [
                    (d.n as u32).div_ceil(32),
                    (d.m as u32).div_ceil(SUBGROUP_TILE_ROWS),
                    d.batch as u32,
                ];
                let views = [
                    &ta.create_view(&array_view()),
                    &tb.create_view(&array_view()),
                ];
                super::launch_with_textures(ctx, &spec, &params, &[bias_t, &c], &views, groups)?;
                return Ok(c);
            }
            MatmulKernel::Subgroup8 => (MATMUL_SG.kernel().with("WG", 8), 32, SUBGROUP_TILE_ROWS),
            MatmulKernel::Vec4 { wg_x, wg_y } => (
                MATMUL_VEC4.kernel().with("WG_X", wg_x).with("WG_Y", wg_y),
                wg_x * 4,
                wg_y * 8,
            ),
            MatmulKernel::Register { wg_x, wg_y } => (
                MATMUL_REG.kernel().with("WG_X", wg_x).with("WG_Y", wg_y),
                wg_x * 4,
                wg_y * 4,
            ),
            MatmulKernel::Tiled { wg_x, wg_y, bk } => (
                MATMUL_TILED
                    .kernel()
                    .with("WG_X", wg_x)
                    .with("WG_Y", wg_y)
                    .with("BK", bk),
                wg_x * 4,
                wg_y * 4,
            ),
        };
        let groups = [
            (d.n as u32).div_ceil(tile_x),
            (d.m as u32).div_ceil(tile_y),
            d.batch as u32,
        ];
        launch(ctx, &spec, &params, &[a, b, bias_t, &c], groups)?;
        Ok(c)
    }

    /// CPU reference (f64 accumulation).
    pub fn reference(
        &self,
        a: &HostTensor,
        b: &HostTensor,
        bias: Option<&HostTensor>,
    ) -> HostTensor {
        if self.trans_a {
            let at = last_two_swapped(a.shape.len()).reference(a);
            let mm = Matmul {
                trans_a: false,
                ..*self
            };
            return mm.reference(&at, b, bias);
        }
        let d = self
            .dims(&a.shape, &b.shape, bias.map(|t| t.shape.as_slice()))
            .expect("valid matmul shapes");
        let mut out = vec![0f32; d.batch * d.m * d.n];
        for bt in 0..d.batch {
            let ao = if d.a_batched { bt * d.m * d.k } else { 0 };
            let bo = if d.b_batched { bt * d.k * d.n } else { 0 };
            for i in 0..d.m {
                for j in 0..d.n {
                    let mut s = 0f64;
                    for kk in 0..d.k {
                        let bv = if self.trans_b {
                            b.data[bo + j * d.k + kk]
                        } else {
                            b.data[bo + kk * d.n + j]
                        };
                        s += a.data[ao + i * d.k + kk] as f64 * bv as f64;
                    }
                    let mut v = self.alpha * s as f32;
                    if let Some(bias) = bias {
                        v += bias.data[if self.bias_per_row { i } else { j }];
                    }
                    out[bt * d.m * d.n + i * d.n + j] = self.act.apply(v);
                }
            }
        }
        HostTensor::new(&d.out_shape, out)
    }
}
