//! Embedding the splat renderer in an application's own winit + wgpu app:
//! the application creates the instance, surface, adapter and device as it
//! likes, hands the device and queue to the engine
//! (`GpuContext::from_device`), and each frame asks `ViewRenderer` to draw
//! onto its surface texture. Here the camera circles the splats' centre.
//!
//!     cargo run --release --example embed_viewer -- splats.ply

use std::sync::Arc;
use std::time::Instant;

use glam::DVec3;
use winit::application::ApplicationHandler;
use winit::event::WindowEvent;
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::window::{Window, WindowId};

use splatting_tapir::geometry::{Camera, Pose};
use splatting_tapir::gpu::OptionalFeatures;
use splatting_tapir::splat::{ply, RenderOptions, SplatCamera, Splats};
use splatting_tapir::view::{RenderPath, ViewRenderer};
use splatting_tapir::GpuContext;

struct Running {
    surface: wgpu::Surface<'static>,
    window: Arc<Window>,
    config: wgpu::SurfaceConfiguration,
    ctx: GpuContext,
    renderer: ViewRenderer,
    splats: Splats,
}

struct App {
    host: splatting_tapir::splat::HostSplats,
    running: Option<Running>,
    start: Instant,
}

impl App {
    fn open(&mut self, event_loop: &ActiveEventLoop) -> anyhow::Result<Running> {
        let window = Arc::new(
            event_loop.create_window(Window::default_attributes().with_title("embedded splats"))?,
        );
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_with_display_handle_from_env(
                Box::new(event_loop.owned_display_handle()),
            ));
        let surface = instance.create_surface(window.clone())?;
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            compatible_surface: Some(&surface),
            ..Default::default()
        }))?;
        // The application's own device: the engine works with whatever
        // limits and features it has (its real limits let big scenes bind;
        // the optional features it uses, where the adapter has them, pick
        // its fast kernels).
        let features = OptionalFeatures::from_features(adapter.features());
        let (device, queue) =
            pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
                required_features: features.to_features(),
                required_limits: adapter.limits(),
                ..Default::default()
            }))?;
        let size = window.inner_size();
        let config = surface
            .get_default_config(&adapter, size.width.max(1), size.height.max(1))
            .ok_or_else(|| anyhow::anyhow!("the surface does not suit the adapter"))?;
        surface.configure(&device, &config);
        let ctx = GpuContext::from_device(device, queue);
        let splats = Splats::upload(&ctx, &self.host)?;
        let renderer = ViewRenderer::new(&ctx, RenderOptions::default())?;
        Ok(Running {
            surface,
            window,
            config,
            ctx,
            renderer,
            splats,
        })
    }

    fn draw(&mut self) -> anyhow::Result<()> {
        let Some(r) = &mut self.running else {
            return Ok(());
        };
        let (w, h) = (r.config.width, r.config.height);
        let (centre, spread) = self.host.centre_and_spread();
        let angle = self.start.elapsed().as_secs_f64() * 0.3;
        let eye = centre + 2.5 * spread.max(1e-3) * DVec3::new(angle.sin(), -0.3, -angle.cos());
        let pose = Pose::look_at(eye, centre, DVec3::NEG_Y);
        let intrinsics = Camera::from_fov(w, h, 75.0);
        let camera = SplatCamera::from_camera(&intrinsics, &pose);
        let frame = match r.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t)
            | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            _ => {
                r.surface.configure(r.ctx.device(), &r.config);
                return Ok(());
            }
        };
        let view = frame.texture.create_view(&Default::default());
        r.renderer.draw(
            &r.ctx,
            &r.splats,
            &camera,
            RenderPath::Tiles,
            &view,
            r.config.format,
            "embedded",
        )?;
        r.window.pre_present_notify();
        r.ctx.queue().present(frame);
        Ok(())
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.running.is_none() {
            match self.open(event_loop) {
                Ok(r) => self.running = Some(r),
                Err(e) => {
                    eprintln!("{e:#}");
                    event_loop.exit();
                }
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) if size.width > 0 && size.height > 0 => {
                if let Some(r) = &mut self.running {
                    r.config.width = size.width;
                    r.config.height = size.height;
                    r.surface.configure(r.ctx.device(), &r.config);
                }
            }
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.draw() {
                    eprintln!("{e:#}");
                    event_loop.exit();
                }
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, _: &ActiveEventLoop) {
        if let Some(r) = &self.running {
            r.window.request_redraw();
        }
    }
}

fn main() -> anyhow::Result<()> {
    let path = std::env::args()
        .nth(1)
        .ok_or_else(|| anyhow::anyhow!("usage: embed_viewer <splats.ply>"))?;
    let host = ply::read_ply(std::path::Path::new(&path))?;
    let event_loop = EventLoop::new()?;
    event_loop.set_control_flow(ControlFlow::Poll);
    let mut app = App {
        host,
        running: None,
        start: Instant::now(),
    };
    event_loop.run_app(&mut app)?;
    Ok(())
}
