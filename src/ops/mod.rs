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
pub mod scan;
pub mod sort;

use bytemuck::Pod;

use crate::gpu::kernel::Kernel;
use crate::gpu::{GpuContext, Result, Tensor};

pub use attention::Attention;
pub use conv::{Conv1dDepthwise, Conv2d, ConvTranspose2d, Padding1d};
pub use elementwise::{Binary, BinaryOp, Unary};
pub use layout::{narrow, Concat, Permute};
pub use matmul::Matmul;
pub use reduce::{InstanceNorm, L2Normalize, LayerNorm, Mean, Softmax};
pub use resample::{AvgPool2, GridPadding, GridSample, Resize, ResizeMode, SamplePoints};
pub use scan::ExclusiveScan;
pub use sort::RadixSort;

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

pub(crate) use crate::gpu::kernel::grid_1d;

/// Records one kernel launch on tensors, checking each against the binding limit.
pub(crate) fn launch<P: Pod>(
    ctx: &GpuContext,
    kernel: &Kernel<P>,
    params: &P,
    tensors: &[&Tensor],
    workgroups: [u32; 3],
) -> Result<()> {
    let spec = kernel.spec();
    for t in tensors {
        ctx.check_binding(
            &format!("{} operand {:?}", spec.entry(), t.shape()),
            t.bytes(),
        )?;
    }
    let bufs: Vec<_> = tensors.iter().map(|t| t.binding()).collect();
    kernel.launch(ctx, params, &bufs, workgroups)
}

/// [`launch`] for kernels that also read textures (bound in binding order).
pub(crate) fn launch_with_textures<P: Pod>(
    ctx: &GpuContext,
    kernel: &Kernel<P>,
    params: &P,
    tensors: &[&Tensor],
    textures: &[&wgpu::TextureView],
    workgroups: [u32; 3],
) -> Result<()> {
    let spec = kernel.spec();
    for t in tensors {
        ctx.check_binding(
            &format!("{} operand {:?}", spec.entry(), t.shape()),
            t.bytes(),
        )?;
    }
    let bufs: Vec<_> = tensors.iter().map(|t| t.binding()).collect();
    kernel.launch_with_textures(ctx, params, &bufs, textures, workgroups)
}
