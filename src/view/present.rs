//! Puts a finished render on a colour target (`shaders/view/present.wgsl`):
//! the compute rasterizer's colour buffer or the quad renderer's
//! accumulation texture, the background composited, a text overlay drawn,
//! and the sRGB encoding of the target undone where it has one.

use std::collections::HashMap;

use bytemuck::{Pod, Zeroable};

use super::{buffer_entry, whole};
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/view/present.wgsl`.
pub static SHADER: Shader = crate::shader!("view/present.wgsl");

const STORAGE: wgpu::BufferBindingType = wgpu::BufferBindingType::Storage { read_only: true };

/// Characters the overlay holds (`PresentParams::text` in the shader).
pub const MAX_TEXT: usize = 64;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PresentParams {
    background: [f32; 4],
    width: u32,
    height: u32,
    srgb_target: u32,
    text_len: u32,
    text_scale: u32,
    text_x: u32,
    text_y: u32,
    _pad: u32,
    text: [u32; MAX_TEXT / 4],
}

/// Bytes of the present pass's uniform block (`PresentParams` in the shader).
pub const PARAMS_SIZE: usize = std::mem::size_of::<PresentParams>();

/// Where the presented colour comes from.
pub enum Source<'a> {
    /// `[H, W, 3]` colour, background included (the tile rasterizer's output).
    Buffer(&'a Tensor),
    /// Premultiplied colour and alpha (the quad renderer's accumulation).
    Texture(&'a wgpu::TextureView),
}

/// The present pipelines (one per target format) and their constant inputs.
pub struct Presenter {
    layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    module: wgpu::ShaderModule,
    pipelines: HashMap<(wgpu::TextureFormat, bool), wgpu::RenderPipeline>,
    glyphs: wgpu::Buffer,
    dummy_buffer: wgpu::Buffer,
    dummy_texture: wgpu::TextureView,
    params: wgpu::Buffer,
}

/// The font8x8 glyphs of ASCII 0..128, 8 bytes each, packed as the shader reads them.
fn glyph_words() -> Vec<u32> {
    font8x8::legacy::BASIC_LEGACY
        .iter()
        .flat_map(|g| {
            [
                u32::from_le_bytes([g[0], g[1], g[2], g[3]]),
                u32::from_le_bytes([g[4], g[5], g[6], g[7]]),
            ]
        })
        .collect()
}

impl Presenter {
    /// Creates the shader and constant buffers on `ctx`'s device.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let device = ctx.device();
        let source = SHADER.resolved_source()?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(SHADER.name),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("present"),
            entries: &[
                buffer_entry(
                    0,
                    wgpu::ShaderStages::FRAGMENT,
                    wgpu::BufferBindingType::Uniform,
                ),
                buffer_entry(1, wgpu::ShaderStages::FRAGMENT, STORAGE),
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                buffer_entry(3, wgpu::ShaderStages::FRAGMENT, STORAGE),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("present"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let words = glyph_words();
        let glyphs = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("glyphs"),
            size: (words.len() * 4) as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ctx.queue()
            .write_buffer(&glyphs, 0, bytemuck::cast_slice(&words));
        let dummy_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("present placeholder"),
            size: 16,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
        let dummy_texture = device
            .create_texture(&wgpu::TextureDescriptor {
                label: Some("present placeholder"),
                size: wgpu::Extent3d {
                    width: 1,
                    height: 1,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba16Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            })
            .create_view(&wgpu::TextureViewDescriptor::default());
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("present params"),
            size: std::mem::size_of::<PresentParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Self {
            layout,
            pipeline_layout,
            module,
            pipelines: HashMap::new(),
            glyphs,
            dummy_buffer,
            dummy_texture,
            params,
        })
    }

    fn pipeline(
        &mut self,
        ctx: &GpuContext,
        format: wgpu::TextureFormat,
        texture: bool,
    ) -> &wgpu::RenderPipeline {
        let (module, layout) = (&self.module, &self.pipeline_layout);
        self.pipelines.entry((format, texture)).or_insert_with(|| {
            ctx.device()
                .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                    label: Some("present"),
                    layout: Some(layout),
                    vertex: wgpu::VertexState {
                        module,
                        entry_point: Some("vs_fullscreen"),
                        compilation_options: Default::default(),
                        buffers: &[],
                    },
                    primitive: wgpu::PrimitiveState::default(),
                    depth_stencil: None,
                    multisample: wgpu::MultisampleState::default(),
                    fragment: Some(wgpu::FragmentState {
                        module,
                        entry_point: Some(if texture { "fs_texture" } else { "fs_buffer" }),
                        compilation_options: Default::default(),
                        targets: &[Some(wgpu::ColorTargetState {
                            format,
                            blend: None,
                            write_mask: wgpu::ColorWrites::ALL,
                        })],
                    }),
                    multiview_mask: None,
                    cache: None,
                })
        })
    }

    /// Records the present pass of a `width` x `height` render from `source`
    /// onto `target` (of `format`, at least that size; the rest gets the
    /// background), with `text` in the top-left corner.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        source: Source<'_>,
        (width, height): (u32, u32),
        background: [f32; 3],
        target: &wgpu::TextureView,
        format: wgpu::TextureFormat,
        text: &str,
    ) -> Result<()> {
        let target_width = target.texture().width();
        let bytes: Vec<u8> = text
            .bytes()
            .map(|b| if b.is_ascii() { b } else { b'?' })
            .take(MAX_TEXT)
            .collect();
        let mut words = [0u32; MAX_TEXT / 4];
        for (i, b) in bytes.iter().enumerate() {
            words[i / 4] |= (*b as u32) << (8 * (i % 4));
        }
        let params = PresentParams {
            background: [background[0], background[1], background[2], 1.0],
            width,
            height,
            srgb_target: format.is_srgb() as u32,
            text_len: bytes.len() as u32,
            // Twice the font's size where the line fits the target.
            text_scale: if 16 * bytes.len() as u32 + 16 <= target_width {
                2
            } else {
                1
            },
            text_x: 8,
            text_y: 8,
            _pad: 0,
            text: words,
        };
        ctx.queue()
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        let (rgb, texture, is_texture) = match source {
            Source::Buffer(t) => {
                if t.numel() != (width * height * 3) as usize {
                    return Err(GpuError::shape(
                        "present",
                        format!("colour {:?} for a {width}x{height} image", t.shape()),
                    ));
                }
                (whole(t), &self.dummy_texture, false)
            }
            Source::Texture(view) => (self.dummy_buffer.as_entire_binding(), view, true),
        };
        let bind_group = ctx.device().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("present"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: self.params.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: rgb,
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::TextureView(texture),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: self.glyphs.as_entire_binding(),
                },
            ],
        });
        let pipeline = self.pipeline(ctx, format, is_texture);
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("present"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: target,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.draw(0..3, 0..1);
        Ok(())
    }
}
