//! The viewer's window (feature `viewer`): a winit application that draws
//! the splats into its surface with [`ViewRenderer`], the fly/orbit
//! controls ([`CameraController`]) on keys, mouse and wheel, training
//! cameras to jump to and a path to play through them, screenshots with
//! their camera, and `--script` files that drive the same inputs one line a
//! frame (how the tests run it under Xvfb). The `view` command parses its
//! options into [`ViewerOptions`] and calls [`run`].

use std::collections::{HashSet, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use glam::DVec3;
use winit::dpi::PhysicalSize;
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::window::Window;

mod events;

use super::error::{Context, Result, ViewError};
use super::script::{parse_script, Action, Step};
use super::{CameraController, ControlMode, Motion, RenderPath, ViewRenderer};
use crate::fileio::write_png;
use crate::geometry::{Camera, Distortion, Pose};
use crate::gpu::GpuContext;
use crate::splat::cameras::{load_cameras, NamedCamera as View};
use crate::splat::path::fly_through;
use crate::splat::{ply, RenderOptions, SplatCamera, Splats};

macro_rules! bail {
    ($($t:tt)*) => { return Err(ViewError::new(format!($($t)*))) };
}

/// What the viewer shows and how it starts.
#[derive(Clone, Debug)]
pub struct ViewerOptions {
    /// A splat PLY (INRIA layout or SuperSplat compressed).
    pub splats: PathBuf,
    /// Training cameras to jump to and fly through (a COLMAP model, a
    /// transforms.json, or a TUM trajectory with `intrinsics` and `size`).
    pub cameras: Option<PathBuf>,
    /// A TUM trajectory's intrinsics: a calibration.txt, or fx,fy,cx,cy.
    pub intrinsics: Option<String>,
    /// A TUM trajectory's image size.
    pub size: Option<(u32, u32)>,
    /// Window size (default: the first camera's image size, or 1280x720).
    pub window: Option<(u32, u32)>,
    /// The renderer to start with.
    pub renderer: RenderPath,
    /// Background colour.
    pub background: [f32; 3],
    /// Frames of the camera path Space plays.
    pub path_frames: usize,
    /// Folder screenshots are written to.
    pub screenshots: PathBuf,
    /// Inputs to run, one line per frame (see [`super::script::parse_script`]).
    pub script: Option<PathBuf>,
}

/// The window camera for a `w` x `h` window from the reference camera
/// `base`: the same focal length scaled to the window's height, centred, so
/// a window of the camera's size sees exactly the camera's view.
fn window_camera(base: &Camera, w: u32, h: u32) -> Camera {
    let s = h as f64 / base.height as f64;
    // Scaled in the corner convention (pixel edges scale, centres do not).
    Camera {
        width: w,
        height: h,
        fx: base.fx * s,
        fy: base.fy * s,
        cx: (base.cx + 0.5) * s - 0.5 + (w as f64 - base.width as f64 * s) / 2.0,
        cy: (base.cy + 0.5) * s - 0.5,
        distortion: Distortion::default(),
    }
}

/// Everything that lives with the window.
struct Session {
    // The surface borrows the window: declared first, dropped first.
    surface: wgpu::Surface<'static>,
    window: Arc<Window>,
    config: wgpu::SurfaceConfiguration,
    ctx: GpuContext,
    renderer: ViewRenderer,
    splats: Splats,
}

struct App<'p> {
    options: ViewerOptions,
    print: &'p mut dyn FnMut(&str),
    splat_count: usize,
    host: Option<crate::splat::HostSplats>,
    views: Vec<View>,
    base: Camera,
    controller: CameraController,
    path: RenderPath,
    session: Option<Session>,
    held: HashSet<Action>,
    script: VecDeque<Step>,
    waiting: usize,
    playing: Option<(Vec<Pose>, usize)>,
    camera_index: Option<usize>,
    cursor: (f64, f64),
    dragging: bool,
    last_click: Option<(Instant, (f64, f64))>,
    last_frame: Option<Instant>,
    fps: f64,
    shots: usize,
    error: Option<ViewError>,
}

impl App<'_> {
    fn fail(&mut self, event_loop: &ActiveEventLoop, e: ViewError) {
        if self.error.is_none() {
            self.error = Some(e);
        }
        event_loop.exit();
    }

    fn start(&mut self, event_loop: &ActiveEventLoop) -> Result<()> {
        let (w, h) = self
            .options
            .window
            .unwrap_or((self.base.width, self.base.height));
        let window = Arc::new(
            event_loop
                .create_window(
                    Window::default_attributes()
                        .with_title(format!(
                            "splatting-tapir view: {}",
                            self.options.splats.display()
                        ))
                        .with_inner_size(PhysicalSize::new(w, h)),
                )
                .context("opening the viewer window")?,
        );
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_with_display_handle_from_env(
                Box::new(event_loop.owned_display_handle()),
            ));
        let surface = instance
            .create_surface(window.clone())
            .context("creating a wgpu surface for the window")?;
        let adapter = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
            .into_iter()
            .filter(|a| a.is_surface_supported(&surface))
            .min_by_key(|a| crate::gpu::context::device_type_rank(a.get_info().device_type))
            .context("no GPU adapter can present to this window (is a Vulkan driver installed?)")?;
        let ctx = GpuContext::from_adapter(&adapter)?;
        let info = ctx.adapter_info();
        (self.print)(&format!(
            "adapter: {} ({:?}, {:?})",
            info.name, info.device_type, info.backend
        ));
        let size = window.inner_size();
        let mut config = surface
            .get_default_config(&adapter, size.width.max(1), size.height.max(1))
            .context("the window's surface is not supported by the adapter")?;
        // The render's values are display-referred: a plain 8-bit format
        // shows them as they are; an sRGB one is handled in the shader.
        let caps = surface.get_capabilities(&adapter);
        if let Some(f) = caps.formats.iter().find(|f| !f.is_srgb()) {
            config.format = *f;
        }
        surface.configure(ctx.device(), &config);
        let host = self.host.take().context("splats uploaded once")?;
        let splats = Splats::upload(&ctx, &host)?;
        let renderer = ViewRenderer::new(
            &ctx,
            RenderOptions {
                background: self.options.background,
                ..RenderOptions::default()
            },
        )?;
        self.session = Some(Session {
            surface,
            window,
            config,
            ctx,
            renderer,
            splats,
        });
        Ok(())
    }

    fn camera(&self) -> Option<SplatCamera> {
        let s = self.session.as_ref()?;
        let c = window_camera(&self.base, s.config.width, s.config.height);
        Some(SplatCamera::from_camera(&c, &self.controller.pose))
    }

    fn jump(&mut self, index: usize) {
        if let Some((_, _, pose)) = self.views.get(index) {
            self.controller.set_pose(*pose);
            self.camera_index = Some(index);
            self.playing = None;
        }
    }

    fn press(&mut self, a: Action, held_for: f64, event_loop: &ActiveEventLoop) -> Result<()> {
        let n = self.views.len();
        match a {
            Action::Forward
            | Action::Back
            | Action::Left
            | Action::Right
            | Action::Up
            | Action::Down => {
                if held_for > 0.0 {
                    let mut held = HashSet::from([a]);
                    std::mem::swap(&mut held, &mut self.held);
                    self.controller.fly(self.motion(), held_for, self.boost());
                    self.held = held;
                }
            }
            Action::Faster | Action::Slower => {}
            Action::NextCamera if n > 0 => self.jump(self.camera_index.map_or(0, |i| (i + 1) % n)),
            Action::PreviousCamera if n > 0 => {
                self.jump(self.camera_index.map_or(n - 1, |i| (i + n - 1) % n))
            }
            Action::Camera(i) => self.jump(i),
            Action::NextCamera | Action::PreviousCamera => {}
            Action::Play => {
                if self.playing.is_some() {
                    self.playing = None;
                } else if n > 0 {
                    let keys: Vec<Pose> = self.views.iter().map(|v| v.2).collect();
                    self.playing = Some((fly_through(&keys, self.options.path_frames.max(2)), 0));
                }
            }
            Action::Screenshot => {
                self.shots += 1;
                let name = format!("screenshot_{:04}.png", self.shots);
                self.screenshot(&name)?;
            }
            Action::ToggleMode => {
                self.controller.mode = match self.controller.mode {
                    ControlMode::Fly => ControlMode::Orbit,
                    ControlMode::Orbit => ControlMode::Fly,
                }
            }
            Action::ToggleRenderer => {
                self.path = match self.path {
                    RenderPath::Tiles => RenderPath::Quads,
                    RenderPath::Quads => RenderPath::Tiles,
                }
            }
            Action::Quit => event_loop.exit(),
        }
        Ok(())
    }

    fn motion(&self) -> Motion {
        let axis = |pos: Action, neg: Action| {
            (self.held.contains(&pos) as i32 - self.held.contains(&neg) as i32) as f64
        };
        Motion {
            right: axis(Action::Right, Action::Left),
            down: axis(Action::Down, Action::Up),
            forward: axis(Action::Forward, Action::Back),
        }
    }

    fn boost(&self) -> f64 {
        match (
            self.held.contains(&Action::Faster),
            self.held.contains(&Action::Slower),
        ) {
            (true, false) => 4.0,
            (false, true) => 0.25,
            _ => 1.0,
        }
    }

    /// Writes the view as the window shows it (no overlay) to `name` under
    /// --screenshots, with its camera: `<name>.txt` a TUM line
    /// (camera-to-world) and `<name>.json` the intrinsics (OpenCV convention).
    fn screenshot(&mut self, name: &str) -> Result<()> {
        let camera = self.camera().context("no window yet")?;
        let intrinsics = {
            let s = self.session.as_ref().context("no window yet")?;
            window_camera(&self.base, s.config.width, s.config.height)
        };
        let path = self.path;
        let s = self.session.as_mut().context("no window yet")?;
        let img = s.renderer.render_rgb(&s.ctx, &s.splats, &camera, path)?;
        std::fs::create_dir_all(&self.options.screenshots)
            .with_context(|| format!("creating {}", self.options.screenshots.display()))?;
        let file = self.options.screenshots.join(name);
        write_png(&file, &img)?;
        let pose = self.controller.pose;
        let q = glam::DQuat::from_mat3(&pose.rotation);
        let t = pose.translation;
        std::fs::write(
            file.with_extension("txt"),
            format!(
                "0 {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n",
                t.x, t.y, t.z, q.x, q.y, q.z, q.w
            ),
        )
        .with_context(|| format!("writing {}", file.with_extension("txt").display()))?;
        let json = serde_json::json!({
            "width": intrinsics.width,
            "height": intrinsics.height,
            "fx": intrinsics.fx,
            "fy": intrinsics.fy,
            "cx": intrinsics.cx,
            "cy": intrinsics.cy,
            "renderer": path.name(),
        });
        std::fs::write(file.with_extension("json"), format!("{json:#}\n"))
            .with_context(|| format!("writing {}", file.with_extension("json").display()))?;
        (self.print)(&format!("screenshot: {}", file.display()));
        Ok(())
    }

    fn double_click(&mut self, x: f64, y: f64) -> Result<()> {
        let camera = self.camera().context("no window yet")?;
        let s = self.session.as_ref().context("no window yet")?;
        let (px, py) = (x.max(0.0) as usize, y.max(0.0) as usize);
        if let Some(depth) = s.renderer.depth_at(&s.ctx, &s.splats, &camera, (px, py))? {
            // The pixel centre's ray, scaled to the expected depth (z).
            let ray = DVec3::new(
                (px as f64 + 0.5 - camera.cx) / camera.fx,
                (py as f64 + 0.5 - camera.cy) / camera.fy,
                1.0,
            );
            let pose = self.controller.pose;
            self.controller
                .focus(pose.rotation * (ray * depth) + pose.translation);
            self.controller.mode = ControlMode::Orbit;
        }
        Ok(())
    }

    fn run_step(&mut self, step: Step, event_loop: &ActiveEventLoop) -> Result<()> {
        match step {
            Step::Key(a, seconds) => self.press(a, seconds, event_loop)?,
            Step::Drag(dx, dy) => self.controller.look(dx, dy),
            Step::Scroll(s) => self.scroll(s),
            Step::DoubleClick(x, y) => self.double_click(x, y)?,
            Step::Camera(i) => {
                if i >= self.views.len() {
                    bail!("script: camera {i} of {} cameras", self.views.len());
                }
                self.jump(i)
            }
            Step::Screenshot(name) => self.screenshot(&name)?,
            Step::Wait(frames) => self.waiting = frames,
            Step::Resize(w, h) => {
                if let Some(s) = &self.session {
                    // Applied when the window system answers with `Resized`.
                    let _ = s.window.request_inner_size(PhysicalSize::new(w, h));
                }
            }
        }
        Ok(())
    }

    fn scroll(&mut self, steps: f64) {
        match self.controller.mode {
            ControlMode::Orbit => self.controller.zoom(steps),
            ControlMode::Fly => self.controller.fly(
                Motion {
                    forward: steps.signum(),
                    ..Motion::default()
                },
                0.25 * steps.abs(),
                self.boost(),
            ),
        }
    }

    fn frame(&mut self) -> Result<()> {
        let now = Instant::now();
        if let Some(last) = self.last_frame {
            let dt = (now - last).as_secs_f64();
            self.fps = if self.fps > 0.0 {
                0.8 * self.fps + 0.2 / dt.max(1e-6)
            } else {
                1.0 / dt.max(1e-6)
            };
            // A slow frame must not throw the camera across the scene.
            let motion = self.motion();
            self.controller.fly(motion, dt.min(0.25), self.boost());
        }
        self.last_frame = Some(now);
        if let Some((path, i)) = &mut self.playing {
            self.controller.set_pose(path[*i]);
            *i += 1;
            if *i == path.len() {
                self.playing = None;
            }
        }
        // Moved away from the camera it jumped to: no longer "at" it.
        if let Some(i) = self.camera_index {
            if self
                .views
                .get(i)
                .is_none_or(|v| v.2 != self.controller.pose)
            {
                self.camera_index = None;
            }
        }
        let camera = self.camera().context("no window yet")?;
        let text = format!(
            "{:.1} fps | {} splats | {} | {}{}",
            self.fps,
            self.splat_count,
            match self.controller.mode {
                ControlMode::Fly => "fly",
                ControlMode::Orbit => "orbit",
            },
            self.path.name(),
            match (self.camera_index, &self.playing) {
                (_, Some(_)) => " | playing".to_string(),
                (Some(i), None) => format!(" | camera {}/{}", i + 1, self.views.len()),
                _ => String::new(),
            }
        );
        let path = self.path;
        let s = self.session.as_mut().context("no window yet")?;
        let texture = match s.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t)
            | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                s.surface.configure(s.ctx.device(), &s.config);
                return Ok(());
            }
            wgpu::CurrentSurfaceTexture::Timeout | wgpu::CurrentSurfaceTexture::Occluded => {
                return Ok(())
            }
            other => bail!("the window's surface failed: {other:?}"),
        };
        let view = texture
            .texture
            .create_view(&wgpu::TextureViewDescriptor::default());
        s.renderer.draw(
            &s.ctx,
            &s.splats,
            &camera,
            path,
            &view,
            s.config.format,
            &text,
        )?;
        s.window.pre_present_notify();
        s.ctx.queue().present(texture);
        s.ctx.sync()?;
        Ok(())
    }
}

/// Why no window can open here, if that is known before trying.
fn no_display() -> Option<&'static str> {
    let unix_like = cfg!(all(
        unix,
        not(target_os = "macos"),
        not(target_os = "android")
    ));
    let set = |v: &str| std::env::var_os(v).is_some_and(|s| !s.is_empty());
    (unix_like && !set("DISPLAY") && !set("WAYLAND_DISPLAY")).then_some(
        "no display: the viewer needs a window, and neither DISPLAY nor WAYLAND_DISPLAY is set \
         (on a machine without a screen run it under `xvfb-run`, or use `splatting-tapir render` \
         for images and a fly-through video)",
    )
}

/// Opens the window and runs the viewer until it is closed (or the
/// script quits); `print` gets the adapter line and each screenshot's path.
pub fn run(options: ViewerOptions, print: &mut dyn FnMut(&str)) -> Result<()> {
    let args = &options;
    if let Some(msg) = no_display() {
        bail!("{msg}");
    }
    let host = ply::read_ply(&args.splats)?;
    let views = match &args.cameras {
        Some(c) => {
            let v = load_cameras(c, args.intrinsics.as_deref(), args.size)?;
            if v.is_empty() {
                bail!("{}: no cameras", c.display());
            }
            v
        }
        None => Vec::new(),
    };
    let script = match &args.script {
        Some(p) => parse_script(p)?,
        None => VecDeque::new(),
    };
    // Without cameras: a 75° horizontal field of view at 1280x720, looking
    // along +z at the splats' centre from outside their spread.
    let (base, controller) = match views.first() {
        Some((_, camera, _)) => {
            let poses: Vec<Pose> = views.iter().map(|v| v.2).collect();
            (camera.pinhole(), CameraController::for_cameras(&poses))
        }
        None => {
            let (w, h) = args.window.unwrap_or((1280, 720));
            let camera = Camera::from_fov(w, h, 75.0);
            let (centre, spread) = host.centre_and_spread();
            let eye = centre - DVec3::Z * (2.0 * spread.max(1e-3));
            let pose = Pose::look_at(eye, centre, DVec3::NEG_Y);
            let mut c = CameraController::new(pose, centre, DVec3::NEG_Y, 0.2 * spread.max(1e-3));
            c.mode = ControlMode::Orbit;
            (camera, c)
        }
    };
    let event_loop = EventLoop::new().map_err(|e| {
        ViewError::new(format!(
            "no display: the viewer could not connect to one ({e}); run it under `xvfb-run`, \
             or use `splatting-tapir render`"
        ))
    })?;
    event_loop.set_control_flow(ControlFlow::Poll);
    let mut app = App {
        splat_count: host.len(),
        host: Some(host),
        views,
        base,
        controller,
        path: args.renderer,
        options: options.clone(),
        print,
        session: None,
        held: HashSet::new(),
        script,
        waiting: 0,
        playing: None,
        camera_index: None,
        cursor: (0.0, 0.0),
        dragging: false,
        last_click: None,
        last_frame: None,
        fps: 0.0,
        shots: 0,
        error: None,
    };
    event_loop
        .run_app(&mut app)
        .context("the viewer's event loop failed")?;
    // Surface before window, then the device.
    app.session = None;
    match app.error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
