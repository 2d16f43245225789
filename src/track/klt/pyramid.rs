//! Lucas-Kanade's image pyramids: the grey conversion with OpenCV's
//! fixed-point weights, the levels OpenCV's `buildOpticalFlowPyramid`
//! builds, each held as a padded texture the flow kernels sample.

use image::RgbImage;

use super::{
    dispatch, runs_lanes, Klt, KltParams, GREY, PAD, PAD_BYTES, PAD_GRADS, PYR_DOWN, SCHARR, WG,
};
use crate::geometry::ImageSize;
use crate::gpu::kernel::grid_1d;
use crate::gpu::{GpuContext, Result as GpuResult, Tensor};

/// One pyramid level on the GPU: intensities and Scharr derivatives.
pub struct Level {
    /// Size.
    pub size: ImageSize,
    /// `[H, W]` grey values 0..255 (integers, as OpenCV's uint8).
    pub image: Tensor,
    /// `[H, W]` Scharr x derivative.
    pub dx: Tensor,
    /// `[H, W]` Scharr y derivative.
    pub dy: Tensor,
    /// The level as the CPU solve reads it, where that solve runs.
    pub(super) padded: Option<PaddedLevel>,
}

/// A level padded by [`PAD`] pixels in two `Rgba32Uint` textures
/// (`shaders/track/klt_lanes.wgsl`, `pad_bytes` and `pad_grads`): texel (X, Y)
/// of `bytes` holds the 16 intensities from padded pixel X on (reflect-101
/// beyond the image), of `grads` the 4 derivative pairs from X on (zero
/// beyond it), so a window anywhere a point may be reads whole texels and
/// no border case.
pub(super) struct PaddedLevel {
    pub(super) bytes: wgpu::TextureView,
    pub(super) grads: wgpu::TextureView,
}

/// Texels per row and rows of a level's padded textures.
pub(super) fn padded_size(size: ImageSize) -> (usize, usize) {
    (
        (size.width + 2 * PAD).next_multiple_of(16),
        size.height + 2 * PAD,
    )
}

/// One of a level's padded textures, built by `entry` from `inputs`, each
/// invocation writing `per_invocation` texels of a row.
fn padded_texture(
    ctx: &GpuContext,
    entry: &'static crate::gpu::Entry<KltParams>,
    size: ImageSize,
    inputs: &[&Tensor],
    per_invocation: usize,
) -> GpuResult<wgpu::TextureView> {
    let (texels, rows) = padded_size(size);
    let words = Tensor::uninit(ctx, &[rows, texels, 4])?;
    let p = KltParams {
        width: size.width as u32,
        height: size.height as u32,
        stride: texels as u32,
        ..Default::default()
    };
    let mut bufs = inputs.to_vec();
    bufs.push(&words);
    let kernel = entry.kernel().with("WG", WG).with("PAD", PAD as u32);
    let bindings: Vec<_> = bufs.iter().map(|t| t.binding()).collect();
    kernel.launch(
        ctx,
        &p,
        &bindings,
        grid_1d(ctx, texels * rows / per_invocation, WG),
    )?;
    let texture = ctx.device().create_texture(&wgpu::TextureDescriptor {
        label: Some(entry.info().entry),
        size: wgpu::Extent3d {
            width: texels as u32,
            height: rows as u32,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Uint,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    ctx.copy_buffer_to_texture(words.buffer(), &texture, (texels * 16) as u32, rows as u32);
    Ok(texture.create_view(&wgpu::TextureViewDescriptor::default()))
}

/// A frame's pyramid.
pub struct Pyramid {
    /// Level 0 first.
    pub levels: Vec<Level>,
}

/// Invocations of `pyr_down` and `scharr` for a level of `size`: four
/// outputs of a row each.
fn quads(size: ImageSize) -> usize {
    size.width.div_ceil(4) * size.height
}

/// Packs RGB pixels into RGBA8 words.
fn rgba_words(image: &RgbImage) -> Vec<u32> {
    image
        .pixels()
        .map(|p| u32::from_le_bytes([p[0], p[1], p[2], 255]))
        .collect()
}

/// OpenCV's grey conversion on the GPU: `[H, W]` values 0..255.
pub fn grey(ctx: &GpuContext, image: &RgbImage) -> GpuResult<Tensor> {
    let size = ImageSize::of(image);
    let words = Tensor::from_u32(ctx, &rgba_words(image), &[size.pixels().max(1)])?;
    let out = Tensor::uninit(ctx, &[size.height, size.width])?;
    let p = KltParams {
        width: size.width as u32,
        height: size.height as u32,
        ..Default::default()
    };
    dispatch(ctx, &GREY, &p, &[&words, &out], size.pixels())?;
    Ok(out)
}

impl Klt {
    /// The pyramid of an RGB frame.
    pub fn pyramid(&self, ctx: &GpuContext, image: &RgbImage) -> GpuResult<Pyramid> {
        self.pyramid_of_grey(ctx, grey(ctx, image)?, ImageSize::of(image))
    }

    /// The pyramid of grey values (`[H, W]`, 0..255).
    pub fn pyramid_of_grey(
        &self,
        ctx: &GpuContext,
        grey: Tensor,
        size: ImageSize,
    ) -> GpuResult<Pyramid> {
        let count = self.level_count(size);
        let mut levels: Vec<Level> = Vec::with_capacity(count);
        let mut first = Some(grey);
        for l in 0..count {
            let (image, size) = match (first.take(), levels.last()) {
                (Some(g), _) => (g, size),
                (None, Some(prev)) => {
                    let next =
                        ImageSize::new(prev.size.width.div_ceil(2), prev.size.height.div_ceil(2));
                    let out = Tensor::uninit(ctx, &[next.height, next.width])?;
                    let p = KltParams {
                        width: next.width as u32,
                        height: next.height as u32,
                        src_width: prev.size.width as u32,
                        src_height: prev.size.height as u32,
                        ..Default::default()
                    };
                    dispatch(ctx, &PYR_DOWN, &p, &[&prev.image, &out], quads(next))?;
                    (out, next)
                }
                (None, None) => unreachable!("level {l} without level 0"),
            };
            let dx = Tensor::uninit(ctx, &[size.height, size.width])?;
            let dy = Tensor::uninit(ctx, &[size.height, size.width])?;
            let p = KltParams {
                width: size.width as u32,
                height: size.height as u32,
                ..Default::default()
            };
            dispatch(ctx, &SCHARR, &p, &[&image, &dx, &dy], quads(size))?;
            let padded = if runs_lanes(ctx, self.options.kernel, size) {
                Some(PaddedLevel {
                    bytes: padded_texture(ctx, &PAD_BYTES, size, &[&image], 16)?,
                    grads: padded_texture(ctx, &PAD_GRADS, size, &[&dx, &dy], 4)?,
                })
            } else {
                None
            };
            levels.push(Level {
                size,
                image,
                dx,
                dy,
                padded,
            });
        }
        Ok(Pyramid { levels })
    }
}
