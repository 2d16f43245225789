//! GPU kernels for the networks and the rasterizer. Each op is a type with a
//! `forward` that records GPU work and a `reference` that computes the same
//! thing on the CPU, which the tests compare against.

pub mod attention;
pub mod conv;
pub mod elementwise;
pub mod layout;
pub mod matmul;
pub mod reduce;
pub mod resample;

use bytemuck::Pod;

use crate::gpu::{GpuContext, KernelSpec, Result, Tensor};

pub use attention::Attention;
pub use conv::{Conv1dDepthwise, Conv2d, ConvTranspose2d, Padding1d};
pub use elementwise::{Binary, BinaryOp, Unary};
pub use layout::{narrow, Concat, Permute};
pub use matmul::Matmul;
pub use reduce::{InstanceNorm, L2Normalize, LayerNorm, Mean, Softmax};
pub use resample::{AvgPool2, GridPadding, GridSample, Resize, ResizeMode, SamplePoints};

/// A CPU tensor: the reference side of every op.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    /// Row-major shape.
    pub shape: Vec<usize>,
    /// Values.
    pub data: Vec<f32>,
}

impl HostTensor {
    /// Wraps data; panics if the length does not match the shape.
    pub fn new(shape: &[usize], data: Vec<f32>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "data length for shape {shape:?}"
        );
        Self {
            shape: shape.to_vec(),
            data,
        }
    }

    /// Uploads to the GPU.
    pub fn to_gpu(&self, ctx: &GpuContext) -> Result<Tensor> {
        Tensor::from_slice(ctx, &self.data, &self.shape)
    }

    /// Downloads a GPU tensor.
    pub fn from_gpu(ctx: &GpuContext, t: &Tensor) -> Result<Self> {
        Ok(Self::new(t.shape(), t.to_vec(ctx)?))
    }
}

/// Activation fused into matmul and elementwise kernels. The discriminants
/// are the `ACT_*` codes of `shaders/common/activation.wgsl` (checked by a test).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Activation {
    /// Identity.
    #[default]
    None = 0,
    /// max(x, 0).
    Relu = 1,
    /// x/2 (1 + erf(x/sqrt 2)), PyTorch's default GELU.
    GeluErf = 2,
    /// The tanh approximation (`approximate="tanh"`).
    GeluTanh = 3,
    /// 1 / (1 + e^-x).
    Sigmoid = 4,
}

impl Activation {
    /// Every activation, for tests.
    pub const ALL: [Activation; 5] = [
        Activation::None,
        Activation::Relu,
        Activation::GeluErf,
        Activation::GeluTanh,
        Activation::Sigmoid,
    ];

    /// The WGSL constant this activation corresponds to.
    pub fn wgsl_name(self) -> &'static str {
        match self {
            Activation::None => "ACT_NONE",
            Activation::Relu => "ACT_RELU",
            Activation::GeluErf => "ACT_GELU_ERF",
            Activation::GeluTanh => "ACT_GELU_TANH",
            Activation::Sigmoid => "ACT_SIGMOID",
        }
    }

    /// CPU reference, in f64.
    pub fn apply(self, x: f32) -> f32 {
        let x = x as f64;
        let y = match self {
            Activation::None => x,
            Activation::Relu => x.max(0.0),
            Activation::GeluErf => 0.5 * x * (1.0 + libm::erf(x / std::f64::consts::SQRT_2)),
            Activation::GeluTanh => {
                0.5 * x
                    * (1.0
                        + ((2.0 / std::f64::consts::PI).sqrt() * (x + 0.044715 * x * x * x)).tanh())
            }
            Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        };
        y as f32
    }
}

/// Workgroup counts covering `invocations` threads of `wg` per group; more
/// than 65,535 groups fold into y (kernels use `linear_id` from `common/grid.wgsl`).
pub(crate) fn grid_1d(ctx: &GpuContext, invocations: usize, wg: u32) -> [u32; 3] {
    let groups = invocations.div_ceil(wg as usize) as u64;
    let max = ctx.limits().max_compute_workgroups_per_dimension as u64;
    if groups <= max {
        [groups as u32, 1, 1]
    } else {
        let y = groups.div_ceil(max);
        [groups.div_ceil(y) as u32, y as u32, 1]
    }
}

/// Records one kernel launch on tensors, checking each against the binding limit.
pub(crate) fn launch<P: Pod>(
    ctx: &GpuContext,
    spec: &KernelSpec,
    params: &P,
    tensors: &[&Tensor],
    workgroups: [u32; 3],
) -> Result<()> {
    for t in tensors {
        ctx.check_binding(
            &format!("{} operand {:?}", spec.entry, t.shape()),
            t.bytes(),
        )?;
    }
    let bufs: Vec<(&wgpu::Buffer, u64)> = tensors.iter().map(|t| t.binding()).collect();
    ctx.dispatch(spec, bytemuck::bytes_of(params), &bufs, workgroups)
}

/// [`launch`] for kernels that also read textures (bound in binding order).
pub(crate) fn launch_with_textures<P: Pod>(
    ctx: &GpuContext,
    spec: &KernelSpec,
    params: &P,
    tensors: &[&Tensor],
    textures: &[&wgpu::TextureView],
    workgroups: [u32; 3],
) -> Result<()> {
    for t in tensors {
        ctx.check_binding(
            &format!("{} operand {:?}", spec.entry, t.shape()),
            t.bytes(),
        )?;
    }
    let bufs: Vec<(&wgpu::Buffer, u64)> = tensors.iter().map(|t| t.binding()).collect();
    ctx.dispatch_with_textures(
        spec,
        bytemuck::bytes_of(params),
        &bufs,
        textures,
        workgroups,
    )
}

/// Uniform block sizes the Rust side writes, per shader entry (ops and the
/// tracker's kernels), so a test can
/// check them against the sizes naga reflects from the WGSL.
pub fn uniform_layouts() -> Vec<(&'static crate::gpu::Shader, &'static str, usize)> {
    let mut v = Vec::new();
    v.extend(elementwise::uniform_layouts());
    v.extend(layout::uniform_layouts());
    v.extend(matmul::uniform_layouts());
    v.extend(reduce::uniform_layouts());
    v.extend(resample::uniform_layouts());
    v.extend(conv::uniform_layouts());
    v.extend(attention::uniform_layouts());
    v.extend(crate::track::uniform_layouts());
    v
}
