//! Drawing splats interactively: a renderer that puts a view of the splats
//! on any colour target of the application's device (a window's surface
//! texture or its own texture, through [`GpuContext::from_device`]), and
//! the camera controls of a fly/orbit viewer. No windowing crate is needed
//! here; [`app`] (feature `viewer`) adds the window.
//!
//! Two renderers draw the same image: the trainer's tile rasterizer
//! ([`RenderPath::Tiles`]) and instanced quads blended by the render
//! pipeline ([`RenderPath::Quads`], what web-splat and most real-time
//! viewers do). Both composite front to back in the same depth order.

#[cfg(feature = "viewer")]
pub mod app;
pub mod controls;
#[cfg(feature = "viewer")]
pub mod error;
pub mod present;
pub mod quads;
#[cfg(feature = "viewer")]
pub mod script;

use std::num::NonZeroU64;

use crate::gpu::{GpuContext, GpuError, Result};
use crate::splat::{Rasterizer, RenderOptions, SplatCamera, Splats};

pub use controls::{CameraController, ControlMode, Motion};
use present::{Presenter, Source};
use quads::QuadRenderer;

/// Which renderer draws a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RenderPath {
    /// The trainer's compute rasterizer (16x16 tiles, per-pixel early stop).
    Tiles,
    /// Instanced quads through the render pipeline, blended front to back.
    Quads,
}

impl RenderPath {
    /// Its name in messages and on screen.
    pub fn name(self) -> &'static str {
        match self {
            RenderPath::Tiles => "tiles",
            RenderPath::Quads => "quads",
        }
    }
}

/// Draws views of splats onto colour targets.
pub struct ViewRenderer {
    /// Background and compositing constants (shared by both paths).
    pub options: RenderOptions,
    rasterizer: Rasterizer,
    presenter: Presenter,
    quads: QuadRenderer,
}

/// The offscreen format of [`ViewRenderer::render_rgb`]: what a window
/// shows on an 8-bit non-sRGB surface.
pub const IMAGE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

impl ViewRenderer {
    /// Pipelines on `ctx`'s device.
    pub fn new(ctx: &GpuContext, options: RenderOptions) -> Result<Self> {
        Ok(Self {
            options,
            rasterizer: Rasterizer::new(ctx, options),
            presenter: Presenter::new(ctx)?,
            quads: QuadRenderer::new(ctx)?,
        })
    }

    /// Draws `splats` through `camera` with `path` onto `target` (a view of
    /// a texture of `format` at least the camera's size, with
    /// RENDER_ATTACHMENT usage), `text` in its top-left corner, and submits
    /// the work to `ctx`'s queue. Returns without waiting for the GPU.
    #[allow(clippy::too_many_arguments)]
    pub fn draw(
        &mut self,
        ctx: &GpuContext,
        splats: &Splats,
        camera: &SplatCamera,
        path: RenderPath,
        target: &wgpu::TextureView,
        format: wgpu::TextureFormat,
        text: &str,
    ) -> Result<()> {
        self.rasterizer.options = self.options;
        let size = (camera.size.width as u32, camera.size.height as u32);
        let mut encoder = ctx
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("view"),
            });
        let background = self.options.background;
        // The render's buffers are kept until the commands reading them are submitted.
        let _kept = match path {
            RenderPath::Tiles => {
                let render = self.rasterizer.render(ctx, splats, camera)?;
                self.presenter.record(
                    ctx,
                    &mut encoder,
                    Source::Buffer(&render.rgb),
                    size,
                    background,
                    target,
                    format,
                    text,
                )?;
                (Some(render), None)
            }
            RenderPath::Quads => {
                let (frame, accum) =
                    self.quads
                        .record(ctx, &mut encoder, splats, camera, &self.options)?;
                self.presenter.record(
                    ctx,
                    &mut encoder,
                    Source::Texture(accum),
                    size,
                    background,
                    target,
                    format,
                    text,
                )?;
                (None, Some(frame))
            }
        };
        // The projection and sort were recorded on the engine's batch: they
        // go to the queue first.
        ctx.flush();
        ctx.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// Draws the view offscreen as a window would show it (the present pass
    /// onto an 8-bit target, no overlay) and reads it back: the viewer's
    /// screenshots, and what tests compare with the offline render.
    pub fn render_rgb(
        &mut self,
        ctx: &GpuContext,
        splats: &Splats,
        camera: &SplatCamera,
        path: RenderPath,
    ) -> Result<image::RgbImage> {
        self.render_rgb_in(ctx, splats, camera, path, IMAGE_FORMAT)
    }

    /// [`ViewRenderer::render_rgb`] through a target of `format`
    /// (`Rgba8Unorm` or `Rgba8UnormSrgb`, as a window's surface may be),
    /// read back as the bytes a display would show.
    pub fn render_rgb_in(
        &mut self,
        ctx: &GpuContext,
        splats: &Splats,
        camera: &SplatCamera,
        path: RenderPath,
        format: wgpu::TextureFormat,
    ) -> Result<image::RgbImage> {
        let (w, h) = (camera.size.width as u32, camera.size.height as u32);
        if w == 0 || h == 0 {
            return Err(GpuError::shape(
                "view",
                format!("image size {}", camera.size),
            ));
        }
        if !matches!(
            format,
            wgpu::TextureFormat::Rgba8Unorm | wgpu::TextureFormat::Rgba8UnormSrgb
        ) {
            return Err(GpuError::shape(
                "view",
                format!("read back from {format:?} (Rgba8Unorm or Rgba8UnormSrgb)"),
            ));
        }
        let texture = ctx.device().create_texture(&wgpu::TextureDescriptor {
            label: Some("view image"),
            size: wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        self.draw(ctx, splats, camera, path, &view, format, "")?;
        read_texture_rgb(ctx, &texture)
    }

    /// Expected depth at pixel `(x, y)` of `camera`'s view (the tile
    /// rasterizer's), `None` where nothing was drawn: what a double click
    /// focuses on.
    pub fn depth_at(
        &self,
        ctx: &GpuContext,
        splats: &Splats,
        camera: &SplatCamera,
        (x, y): (usize, usize),
    ) -> Result<Option<f64>> {
        if x >= camera.size.width || y >= camera.size.height {
            return Ok(None);
        }
        let mut rasterizer = self.rasterizer;
        rasterizer.options = self.options;
        let r = rasterizer.render(ctx, splats, camera)?;
        let i = y * camera.size.width + x;
        let alpha = r.alpha.read_range(ctx, i, 1)?[0];
        let depth = r.depth.read_range(ctx, i, 1)?[0] as f64;
        // A pixel mostly background has no surface to focus on.
        Ok((alpha > 0.5 && depth.is_finite() && depth > 0.0).then_some(depth))
    }
}

/// A buffer entry of a bind group layout, seen by `visibility`.
fn buffer_entry(
    binding: u32,
    visibility: wgpu::ShaderStages,
    ty: wgpu::BufferBindingType,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A tensor's elements as a binding (its buffer may be a larger pooled one).
fn whole(t: &crate::gpu::Tensor) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: t.buffer(),
        offset: 0,
        size: NonZeroU64::new(t.bytes()),
    })
}

/// Reads an 8-bit RGBA texture back as RGB pixels.
fn read_texture_rgb(ctx: &GpuContext, texture: &wgpu::Texture) -> Result<image::RgbImage> {
    let (w, h) = (texture.width(), texture.height());
    let row =
        (4 * w).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let staging = ctx.device().create_buffer(&wgpu::BufferDescriptor {
        label: Some("view readback"),
        // w and h are at least 1 (checked by the caller).
        size: row as u64 * h as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx
        .device()
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("view readback"),
        });
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &staging,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row),
                rows_per_image: Some(h),
            },
        },
        texture.size(),
    );
    ctx.queue().submit([encoder.finish()]);
    let (tx, rx) = std::sync::mpsc::channel();
    staging.map_async(wgpu::MapMode::Read, .., move |r| {
        let _ = tx.send(r);
    });
    ctx.sync()?;
    rx.recv()
        .map_err(|e| GpuError::Readback(e.to_string()))?
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    let data = staging
        .get_mapped_range(..)
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    let mut rgb = Vec::with_capacity((3 * w * h) as usize);
    for r in 0..h as usize {
        let line = &data[r * row as usize..][..4 * w as usize];
        for px in line.chunks_exact(4) {
            rgb.extend_from_slice(&px[..3]);
        }
    }
    drop(data);
    staging.unmap();
    Ok(image::RgbImage::from_raw(w, h, rgb).expect("w x h x 3 bytes"))
}
