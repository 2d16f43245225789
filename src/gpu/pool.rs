//! A pool of storage buffers reused between calls.
//!
//! Sizes are rounded up to one of four classes per power of two (at most 19 %
//! slack), so a network run twice on the same input allocates nothing the
//! second time. Buffers come back when the last tensor using them is dropped.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};

/// Usage of every pooled buffer.
pub(crate) const POOL_USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

/// Allocation counters, for tests and benchmarks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PoolStats {
    /// Buffers created on the device.
    pub created: u64,
    /// Requests served from the pool.
    pub reused: u64,
    /// Bytes currently held idle in the pool.
    pub idle_bytes: u64,
}

/// Free buffers by size class.
#[derive(Default)]
pub struct BufferPool {
    free: Mutex<HashMap<u64, Vec<wgpu::Buffer>>>,
    stats: Mutex<PoolStats>,
}

/// The size class a request of `bytes` is served from.
pub fn size_class(bytes: u64) -> u64 {
    let bytes = bytes.max(256);
    let pow = 63 - (bytes - 1).leading_zeros() as u64; // 2^pow < bytes <= 2^(pow+1)
    let base = 1u64 << pow;
    let quarter = base / 4;
    bytes.div_ceil(quarter) * quarter
}

impl BufferPool {
    /// Current counters.
    pub fn stats(&self) -> PoolStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Drops every idle buffer.
    pub fn trim(&self) {
        self.free.lock().unwrap_or_else(|p| p.into_inner()).clear();
        self.stats
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .idle_bytes = 0;
    }

    /// A buffer of at least `bytes`, and whether it is fresh (zeroed) or reused.
    pub(crate) fn acquire(
        self: &Arc<Self>,
        device: &wgpu::Device,
        bytes: u64,
        max_buffer_size: u64,
    ) -> (PooledBuffer, bool) {
        let class = size_class(bytes).min(max_buffer_size.max(bytes));
        let reused = self
            .free
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_mut(&class)
            .and_then(Vec::pop);
        let mut stats = self.stats.lock().unwrap_or_else(|p| p.into_inner());
        let (buffer, fresh) = match reused {
            Some(b) => {
                stats.reused += 1;
                stats.idle_bytes -= class;
                (b, false)
            }
            None => {
                stats.created += 1;
                let b = device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("tensor"),
                    size: class,
                    usage: POOL_USAGE,
                    mapped_at_creation: false,
                });
                (b, true)
            }
        };
        (
            PooledBuffer {
                buffer: Some(buffer),
                class,
                pool: Arc::downgrade(self),
            },
            fresh,
        )
    }

    fn release(&self, class: u64, buffer: wgpu::Buffer) {
        self.free
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .entry(class)
            .or_default()
            .push(buffer);
        self.stats
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .idle_bytes += class;
    }
}

/// A storage buffer that returns to its pool when dropped.
pub struct PooledBuffer {
    buffer: Option<wgpu::Buffer>,
    class: u64,
    pool: Weak<BufferPool>,
}

impl PooledBuffer {
    /// An unpooled buffer (weights, or buffers owned by the caller).
    pub(crate) fn unpooled(buffer: wgpu::Buffer) -> Self {
        let class = buffer.size();
        Self {
            buffer: Some(buffer),
            class,
            pool: Weak::new(),
        }
    }

    /// The wgpu buffer.
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buffer.as_ref().expect("buffer present until drop")
    }
}

impl Drop for PooledBuffer {
    fn drop(&mut self) {
        if let (Some(pool), Some(buffer)) = (self.pool.upgrade(), self.buffer.take()) {
            pool.release(self.class, buffer);
        }
    }
}
