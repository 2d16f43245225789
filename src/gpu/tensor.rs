//! Contiguous f32 tensors on the GPU.

use std::sync::Arc;

use super::context::GpuContext;
use super::error::{GpuError, Result};
use super::pool::PooledBuffer;

/// A contiguous row-major f32 tensor in a GPU storage buffer.
///
/// Cloning and [`Tensor::reshape`] share the buffer; the buffer returns to
/// the context's pool when the last tensor using it is dropped.
#[derive(Clone)]
pub struct Tensor {
    buffer: Arc<PooledBuffer>,
    shape: Vec<usize>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor{:?}", self.shape)
    }
}

/// A range of a buffer bound to one storage binding.
#[derive(Clone, Copy, Debug)]
pub struct Binding<'a> {
    /// The buffer.
    pub buffer: &'a wgpu::Buffer,
    /// Start, bytes.
    pub offset: u64,
    /// Length, bytes.
    pub size: u64,
}

/// Number of elements of a shape.
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

impl Tensor {
    /// A tensor whose contents are unspecified (reused memory). Ops that
    /// write every element allocate their outputs with this.
    ///
    /// When the context poisons its pool, reused memory is filled with NaN.
    pub fn uninit(ctx: &GpuContext, shape: &[usize]) -> Result<Self> {
        let (t, fresh) = Self::alloc(ctx, shape)?;
        if ctx.poisons_pool() && !fresh {
            super::fill::fill(ctx, &t, f32::NAN)?;
        }
        Ok(t)
    }

    /// A pooled tensor, and whether its buffer is fresh (zeroed) rather than reused.
    fn alloc(ctx: &GpuContext, shape: &[usize]) -> Result<(Self, bool)> {
        let bytes = (numel(shape) as u64 * 4).max(4);
        let max = ctx.limits().max_buffer_size;
        if bytes > max {
            return Err(GpuError::BufferTooLarge {
                what: format!("tensor {shape:?}"),
                bytes,
                limit: max,
            });
        }
        let (buffer, fresh) = ctx.pool().acquire(ctx.device(), bytes, max);
        let t = Self {
            buffer: Arc::new(buffer),
            shape: shape.to_vec(),
        };
        Ok((t, fresh))
    }

    /// A tensor of zeros.
    pub fn zeros(ctx: &GpuContext, shape: &[usize]) -> Result<Self> {
        Self::full(ctx, shape, 0.0)
    }

    /// A tensor filled with `value`.
    pub fn full(ctx: &GpuContext, shape: &[usize], value: f32) -> Result<Self> {
        let t = Self::uninit(ctx, shape)?;
        super::fill::fill(ctx, &t, value)?;
        Ok(t)
    }

    /// Uploads `data` as a tensor of `shape`.
    pub fn from_slice(ctx: &GpuContext, data: &[f32], shape: &[usize]) -> Result<Self> {
        if data.len() != numel(shape) {
            return Err(GpuError::shape(
                "Tensor::from_slice",
                format!("{} values for shape {shape:?}", data.len()),
            ));
        }
        // A queue write lands before commands still pending in the batch; the
        // pooled buffer may be one those commands read (its last tensor was
        // dropped after recording them), so submit them first. The buffer is
        // taken before the check: taken after it, another thread could record
        // a read of it and release it in between, and this write would land
        // before that read.
        let (t, _) = Self::alloc(ctx, shape)?;
        if ctx.has_pending() {
            ctx.flush();
        }
        if !data.is_empty() {
            ctx.queue()
                .write_buffer(t.buffer(), 0, bytemuck::cast_slice(data));
        }
        Ok(t)
    }

    /// Overwrites the elements `first..first + data.len()` (row-major) with
    /// `data`, after the commands already recorded (which see the old values).
    pub fn write_at(&self, ctx: &GpuContext, first: usize, data: &[f32]) -> Result<()> {
        if first + data.len() > self.numel() {
            return Err(GpuError::shape(
                "Tensor::write_at",
                format!(
                    "elements {first}..{} of a {:?} tensor",
                    first + data.len(),
                    self.shape
                ),
            ));
        }
        if ctx.has_pending() {
            ctx.flush();
        }
        if !data.is_empty() {
            ctx.queue()
                .write_buffer(self.buffer(), first as u64 * 4, bytemuck::cast_slice(data));
        }
        Ok(())
    }

    /// Uploads data into a buffer of its own (not pooled): for weights that
    /// live as long as a model.
    pub fn from_slice_unpooled(
        ctx: &GpuContext,
        data: &[f32],
        shape: &[usize],
        label: &str,
    ) -> Result<Self> {
        if data.len() != numel(shape) {
            return Err(GpuError::shape(
                "Tensor::from_slice_unpooled",
                format!("{} values for shape {shape:?}", data.len()),
            ));
        }
        let bytes = (data.len() as u64 * 4).max(4);
        if bytes > ctx.limits().max_buffer_size {
            return Err(GpuError::BufferTooLarge {
                what: format!("{label} {shape:?}"),
                bytes,
                limit: ctx.limits().max_buffer_size,
            });
        }
        let buffer = ctx.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.next_multiple_of(4),
            usage: super::pool::POOL_USAGE,
            mapped_at_creation: false,
        });
        if !data.is_empty() {
            ctx.queue()
                .write_buffer(&buffer, 0, bytemuck::cast_slice(data));
        }
        Ok(Self {
            buffer: Arc::new(PooledBuffer::unpooled(buffer)),
            shape: shape.to_vec(),
        })
    }

    /// Wraps a buffer owned by the embedding application. It must have
    /// `STORAGE | COPY_SRC | COPY_DST` usage and hold at least `shape`'s f32s.
    pub fn from_buffer(buffer: wgpu::Buffer, shape: &[usize]) -> Result<Self> {
        let need = numel(shape) as u64 * 4;
        if buffer.size() < need {
            return Err(GpuError::shape(
                "Tensor::from_buffer",
                format!(
                    "buffer of {} bytes for shape {shape:?} ({need} bytes)",
                    buffer.size()
                ),
            ));
        }
        Ok(Self {
            buffer: Arc::new(PooledBuffer::unpooled(buffer)),
            shape: shape.to_vec(),
        })
    }

    /// Downloads the tensor (submits pending work and waits for it).
    pub fn to_vec(&self, ctx: &GpuContext) -> Result<Vec<f32>> {
        self.read_range(ctx, 0, self.numel())
    }

    /// Downloads elements `first .. first + len` (a few counters of a large
    /// buffer without copying all of it).
    pub fn read_range(&self, ctx: &GpuContext, first: usize, len: usize) -> Result<Vec<f32>> {
        if first + len > self.numel() {
            return Err(GpuError::shape(
                "Tensor::read_range",
                format!("{first}..{} of {} elements", first + len, self.numel()),
            ));
        }
        let bytes = len as u64 * 4;
        if bytes == 0 {
            return Ok(Vec::new());
        }
        let staging = ctx.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ctx.copy_buffer_range(self.buffer(), first as u64 * 4, &staging, bytes);
        ctx.flush();
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        ctx.wait()?;
        ctx.take_error("readback")?;
        rx.recv()
            .map_err(|e| GpuError::Readback(e.to_string()))?
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        let view = staging
            .get_mapped_range(..)
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        let out = bytemuck::cast_slice::<u8, f32>(&view).to_vec();
        drop(view);
        staging.unmap();
        Ok(out)
    }

    /// Uploads 32-bit integers (keys, indices, counts): the engine's buffers
    /// are untyped words, the kernel that reads them says what they hold.
    pub fn from_u32(ctx: &GpuContext, data: &[u32], shape: &[usize]) -> Result<Self> {
        Self::from_slice(ctx, bytemuck::cast_slice(data), shape)
    }

    /// Downloads the words as 32-bit integers.
    pub fn to_u32_vec(&self, ctx: &GpuContext) -> Result<Vec<u32>> {
        Ok(bytemuck::cast_slice::<f32, u32>(&self.to_vec(ctx)?).to_vec())
    }

    /// The same data seen with another shape of the same size.
    pub fn reshape(&self, shape: &[usize]) -> Result<Self> {
        if numel(shape) != self.numel() {
            return Err(GpuError::shape(
                "reshape",
                format!("{:?} ({} elements) to {shape:?}", self.shape, self.numel()),
            ));
        }
        Ok(Self {
            buffer: self.buffer.clone(),
            shape: shape.to_vec(),
        })
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Size of dimension `i`; negative counts from the end.
    pub fn dim(&self, i: isize) -> usize {
        let r = self.shape.len() as isize;
        self.shape[if i < 0 { r + i } else { i } as usize]
    }

    /// Rank.
    pub fn rank(&self) -> usize {
        self.shape.len()
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }

    /// Size of the data in bytes.
    pub fn bytes(&self) -> u64 {
        self.numel() as u64 * 4
    }

    /// The underlying wgpu buffer (may be larger than the tensor).
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buffer.buffer()
    }

    /// Buffer and byte length, as a kernel binds it.
    /// The whole tensor as a binding.
    pub fn binding(&self) -> Binding<'_> {
        Binding {
            buffer: self.buffer(),
            offset: 0,
            size: self.bytes(),
        }
    }

    /// Elements `first .. first + len` as a binding: how kernels walk a
    /// tensor larger than one binding may be, chunk by chunk (`first` times
    /// 4 bytes must meet the device's offset alignment, 256 bytes on most).
    pub fn range(&self, first: usize, len: usize) -> Result<Binding<'_>> {
        if first + len > self.numel() {
            return Err(GpuError::shape(
                "Tensor::range",
                format!("{first}..{} of {} elements", first + len, self.numel()),
            ));
        }
        Ok(Binding {
            buffer: self.buffer(),
            offset: first as u64 * 4,
            size: len as u64 * 4,
        })
    }

    /// Whether two tensors share storage.
    pub fn shares_storage(&self, other: &Tensor) -> bool {
        Arc::ptr_eq(&self.buffer, &other.buffer)
    }
}
