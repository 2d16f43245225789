//! The viewer's render-pipeline path (`shaders/view/quads.wgsl`): the
//! splats projected and depth-sorted on the GPU every frame, as the tile
//! rasterizer does, then one instanced quad per splat blended front to back
//! into a half-float accumulation texture (premultiplied colour, "under"
//! blending). What web-splat and most real-time viewers do; whether it beats
//! the tile rasterizer depends on the adapter (BENCHMARKS.md).

use bytemuck::{Pod, Zeroable};

use super::{buffer_entry, whole};
use crate::gpu::{GpuContext, Result, Shader, Tensor};
use crate::splat::project::{project, Projection};
use crate::splat::rasterize::depth_order;
use crate::splat::{RenderOptions, SplatCamera, Splats};

/// `shaders/view/quads.wgsl`.
pub static SHADER: Shader = crate::shader!("view/quads.wgsl");

const STORAGE: wgpu::BufferBindingType = wgpu::BufferBindingType::Storage { read_only: true };

/// The accumulation format: blendable everywhere, 11 bits of precision
/// (PSNR against the f32 tile rasterizer in tests/view).
pub const ACCUM_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct QuadParams {
    width: f32,
    height: f32,
    max_alpha: f32,
    alpha_threshold: f32,
}

/// Bytes of the quad pass's uniform block (`QuadParams` in the shader).
pub const PARAMS_SIZE: usize = std::mem::size_of::<QuadParams>();

/// The quad pipeline and its accumulation texture (resized with the view).
pub struct QuadRenderer {
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::RenderPipeline,
    params: wgpu::Buffer,
    accum: Option<(u32, u32, wgpu::Texture, wgpu::TextureView)>,
}

/// What a quad frame keeps alive until its commands have run.
pub struct QuadFrame {
    /// The projected splats.
    pub projection: Projection,
    /// Splat ids front to back.
    pub order: Tensor,
}

impl QuadRenderer {
    /// Creates the pipeline on `ctx`'s device.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let device = ctx.device();
        let source = SHADER.resolved_source()?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(SHADER.name),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("quads"),
            entries: &[
                buffer_entry(
                    0,
                    wgpu::ShaderStages::VERTEX_FRAGMENT,
                    wgpu::BufferBindingType::Uniform,
                ),
                buffer_entry(1, wgpu::ShaderStages::VERTEX, STORAGE),
                buffer_entry(2, wgpu::ShaderStages::VERTEX, STORAGE),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("quads"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        // The "under" operator on premultiplied colour: what is already
        // there (nearer) keeps its share, the new splat fills the rest.
        let under = wgpu::BlendComponent {
            src_factor: wgpu::BlendFactor::OneMinusDstAlpha,
            dst_factor: wgpu::BlendFactor::One,
            operation: wgpu::BlendOperation::Add,
        };
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("quads"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_quad"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleStrip,
                ..Default::default()
            },
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_quad"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: ACCUM_FORMAT,
                    blend: Some(wgpu::BlendState {
                        color: under,
                        alpha: under,
                    }),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("quad params"),
            size: std::mem::size_of::<QuadParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Self {
            layout,
            pipeline,
            params,
            accum: None,
        })
    }

    /// The accumulation texture for a `width` x `height` view.
    fn accum(&mut self, ctx: &GpuContext, width: u32, height: u32) -> &wgpu::TextureView {
        if !matches!(&self.accum, Some((w, h, _, _)) if *w == width && *h == height) {
            let texture = ctx.device().create_texture(&wgpu::TextureDescriptor {
                label: Some("quad accumulation"),
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: ACCUM_FORMAT,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                    | wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            });
            let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
            self.accum = Some((width, height, texture, view));
        }
        &self.accum.as_ref().expect("created above").3
    }

    /// Projects and sorts `splats` on the compute engine, then records the
    /// quad pass into `encoder` (to be submitted after `ctx`'s pending
    /// work). Returns the accumulation texture's view and the buffers the
    /// pass reads, which must live until it has run.
    pub fn record(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        splats: &Splats,
        camera: &SplatCamera,
        options: &RenderOptions,
    ) -> Result<(QuadFrame, &wgpu::TextureView)> {
        let projection = project(ctx, splats, camera, options)?;
        let order = depth_order(ctx, &projection)?;
        let (width, height) = (camera.size.width as u32, camera.size.height as u32);
        let params = QuadParams {
            width: width as f32,
            height: height as f32,
            max_alpha: options.max_alpha,
            alpha_threshold: options.alpha_threshold,
        };
        ctx.queue()
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        let bind_group = ctx.device().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("quads"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: self.params.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: whole(&projection.projected),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: whole(&order),
                },
            ],
        });
        let n = splats.len as u32;
        let pipeline = self.pipeline.clone();
        let view = self.accum(ctx, width, height);
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("quads"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.draw(0..4, 0..n);
        }
        Ok((QuadFrame { projection, order }, view))
    }
}
