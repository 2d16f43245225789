//! The GPU renderer: projection, depth sort, tile binning, tile-sorted
//! intersection lists and front-to-back compositing
//! (`shaders/splat/tiles.wgsl`, `rasterize.wgsl`), and the backward pass
//! (`rasterize_backward.wgsl`, its subgroup-summing and compare-and-swap
//! twins); on CPU adapters both passes in the strips layout
//! (`rasterize_strips.wgsl`, `rasterize_backward_strips.wgsl`). The CPU
//! twin is [`super::reference::render`].

use bytemuck::{Pod, Zeroable};

use super::camera::SplatCamera;
use super::gpu::Splats;
use super::project::{
    project, project_backward, tile_grid, Projection, SplatGrads, V_PROJECTED_STRIDE,
};
use super::RenderOptions;
use crate::gpu::kernel::grid_1d;
use crate::gpu::{AdapterClass, GpuContext, GpuError, Result, Shader, Tensor};
use crate::ops::{ExclusiveScan, RadixSort};

/// `shaders/splat/tiles.wgsl`.
pub static TILES: Shader = crate::shader!("splat/tiles.wgsl");
/// `shaders/splat/rasterize.wgsl`.
pub static RASTERIZE: Shader = crate::shader!("splat/rasterize.wgsl");
/// `shaders/splat/rasterize_strips.wgsl` (32 pixels per invocation, for CPU adapters).
pub static RASTERIZE_STRIPS: Shader = crate::shader!("splat/rasterize_strips.wgsl");
/// `shaders/splat/rasterize_backward.wgsl` (native f32 atomics).
pub static BACKWARD: Shader = crate::shader!("splat/rasterize_backward.wgsl");
/// `shaders/splat/rasterize_backward_subgroup.wgsl` (subgroup sums, then f32 atomics).
pub static BACKWARD_SUBGROUP: Shader = crate::shader!("splat/rasterize_backward_subgroup.wgsl");
/// `shaders/splat/rasterize_backward_strips.wgsl` (32 pixels per invocation, f32 atomics).
pub static BACKWARD_STRIPS: Shader = crate::shader!("splat/rasterize_backward_strips.wgsl");
/// `shaders/splat/rasterize_backward_strips_cas.wgsl` (32 pixels per invocation, compare-and-swap).
pub static BACKWARD_STRIPS_CAS: Shader = crate::shader!("splat/rasterize_backward_strips_cas.wgsl");
/// `shaders/splat/rasterize_backward_strips_subgroup.wgsl` (32 pixels per invocation, subgroup sums).
pub static BACKWARD_STRIPS_SUBGROUP: Shader =
    crate::shader!("splat/rasterize_backward_strips_subgroup.wgsl");
/// `shaders/splat/rasterize_backward_cas.wgsl` (compare-and-swap).
pub static BACKWARD_CAS: Shader = crate::shader!("splat/rasterize_backward_cas.wgsl");

const WG: u32 = 256;
/// Intersections per tile a CPU adapter composites in one dispatch: the
/// kernels' loops then stay under llvmpipe's 65,535 iterations per
/// invocation (one per entry and one per batch of 256).
const CPU_WINDOW: u32 = 240 * 256;
const FORWARD_STATE: usize = 8;
const BACKWARD_STATE: usize = 5;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct TileParams {
    n: u32,
    tiles_x: u32,
    tiles_y: u32,
    isects: u32,
    alpha_threshold: f32,
    _pad: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct RasterParams {
    background: [f32; 4],
    width: u32,
    height: u32,
    tiles_x: u32,
    window_start: u32,
    window_len: u32,
    first_window: u32,
    last_window: u32,
    _pad0: u32,
    max_alpha: f32,
    alpha_threshold: f32,
    transmittance_min: f32,
    _pad1: u32,
}

crate::kernel_entry!(static IOTA: TileParams = TILES, "iota";);
crate::kernel_entry!(static GATHER_COUNTS: TileParams = TILES, "gather_counts";);
crate::kernel_entry!(static WRITE_ISECTS: TileParams = TILES, "write_isects";);
crate::kernel_entry!(static TILE_BOUNDS: TileParams = TILES, "tile_bounds";);
crate::kernel_entry!(static RASTERIZE_FORWARD: RasterParams = RASTERIZE, "rasterize_forward";);
crate::kernel_entry!(static RASTERIZE_FORWARD_STRIPS: RasterParams = RASTERIZE_STRIPS, "rasterize_forward";);
crate::kernel_entry!(static RASTERIZE_BACKWARD: RasterParams = BACKWARD, "rasterize_backward";);
crate::kernel_entry!(static RASTERIZE_BACKWARD_CAS: RasterParams = BACKWARD_CAS, "rasterize_backward";);
crate::kernel_entry!(static RASTERIZE_BACKWARD_SUBGROUP: RasterParams = BACKWARD_SUBGROUP, "rasterize_backward";);
crate::kernel_entry!(static RASTERIZE_BACKWARD_STRIPS: RasterParams = BACKWARD_STRIPS, "rasterize_backward";);
crate::kernel_entry!(static RASTERIZE_BACKWARD_STRIPS_CAS: RasterParams = BACKWARD_STRIPS_CAS, "rasterize_backward";);
crate::kernel_entry!(static RASTERIZE_BACKWARD_STRIPS_SUBGROUP: RasterParams = BACKWARD_STRIPS_SUBGROUP, "rasterize_backward";);

/// How both passes lay a tile's pixels over invocations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// One pixel per invocation, each splat staged in workgroup memory
    /// (gsplat's and brush's layout: what a GPU runs well).
    PerPixel,
    /// Eight invocations per tile, 32 pixels each in registers, each splat
    /// read once per invocation and, backward, its gradient summed over the
    /// invocation's pixels before it is added: llvmpipe turns every storage
    /// or workgroup load in a loop into a scalar loop over its lanes.
    Strips,
}

/// How the backward pass adds gradients from many pixels into one splat.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Atomics {
    /// Summed over each subgroup, then `atomicAdd` on `atomic<f32>` by one
    /// lane (the adapter has subgroups and SHADER_FLOAT32_ATOMIC): a pixel's
    /// or, in the strips layout, an invocation's terms.
    Subgroup,
    /// `atomicAdd` on `atomic<f32>` per lane (SHADER_FLOAT32_ATOMIC).
    Native,
    /// A compare-and-swap loop on the bits (any adapter).
    CompareExchange,
}

/// Renders splats and differentiates the render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rasterizer {
    /// Constants of the renderer.
    pub options: RenderOptions,
    /// The layout of both passes.
    pub layout: Layout,
    /// How the backward pass sums gradients.
    pub atomics: Atomics,
}

/// A render and what its backward pass needs.
pub struct Render {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// `[H, W, 3]` colour, background included.
    pub rgb: Tensor,
    /// `[H, W]` expected depth (0 where nothing was drawn).
    pub depth: Tensor,
    /// `[H, W]` accumulated alpha `1 - T`.
    pub alpha: Tensor,
    /// (tile, splat) intersections.
    pub intersections: usize,
    /// The projected splats.
    pub projection: Projection,
    isect_splats: Tensor,
    tile_ranges: Tensor,
    last: Tensor,
    windows: Vec<(u32, u32)>,
}

impl Render {
    /// The colour read back: values (0..1 unclamped, `[H, W, 3]`) for
    /// metrics and 8-bit pixels for files.
    pub fn image(&self, ctx: &GpuContext) -> Result<(Vec<f64>, image::RgbImage)> {
        let rgb: Vec<f64> = self.rgb.to_vec(ctx)?.iter().map(|&v| v as f64).collect();
        let px: Vec<u8> = rgb
            .iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        let img = image::RgbImage::from_raw(self.width as u32, self.height as u32, px)
            .expect("the render has width x height x 3 values");
        Ok((rgb, img))
    }
}

/// The splats of `projection` front to back: ids sorted by camera depth,
/// culled splats last (their key is `u32::MAX`). The compositing order of
/// both the tile rasterizer and the viewer's quads.
pub fn depth_order(ctx: &GpuContext, projection: &Projection) -> Result<Tensor> {
    let n = projection.len;
    let ids = Tensor::uninit(ctx, &[n.max(1)])?;
    let p = TileParams {
        n: n as u32,
        tiles_x: 0,
        tiles_y: 0,
        isects: 0,
        alpha_threshold: 0.0,
        _pad: [0; 3],
    };
    let iota = IOTA.kernel().with("WG", WG);
    iota.launch(ctx, &p, &[ids.binding()], grid_1d(ctx, n, WG))?;
    let (_, order) = RadixSort { bits: 32 }.forward(ctx, &projection.depth_keys, &ids, n)?;
    Ok(order)
}

impl Rasterizer {
    /// A rasterizer with `options`, float atomics where the adapter has them.
    pub fn new(ctx: &GpuContext, options: RenderOptions) -> Self {
        Self {
            options,
            // On llvmpipe the strips layout is ten times faster in both
            // passes (BENCHMARKS.md); on a GPU, where it would leave most
            // lanes idle, it is unmeasured (none lent).
            layout: match ctx.kernel_class() {
                AdapterClass::Cpu => Layout::Strips,
                AdapterClass::Gpu => Layout::PerPixel,
            },
            // Summing over subgroups first is what gsplat does on CUDA (a warp
            // sum before each atomic). On llvmpipe, in the strips layout where
            // each add already stands for 32 pixels, the subgroup sum gains
            // nothing (1.37 s against 1.28 s, BENCHMARKS.md): CPU adapters add
            // per invocation.
            atomics: match (
                ctx.features().f32_atomics,
                ctx.features().subgroups,
                ctx.kernel_class(),
            ) {
                (true, true, AdapterClass::Gpu) => Atomics::Subgroup,
                (true, _, _) => Atomics::Native,
                _ => Atomics::CompareExchange,
            },
        }
    }

    fn raster_params(
        &self,
        camera: &SplatCamera,
        window: (u32, u32),
        first: bool,
        last: bool,
    ) -> RasterParams {
        let o = &self.options;
        RasterParams {
            background: [o.background[0], o.background[1], o.background[2], 0.0],
            width: camera.size.width as u32,
            height: camera.size.height as u32,
            tiles_x: tile_grid(camera)[0],
            window_start: window.0,
            window_len: window.1,
            first_window: first as u32,
            last_window: last as u32,
            _pad0: 0,
            max_alpha: o.max_alpha,
            alpha_threshold: o.alpha_threshold,
            transmittance_min: o.transmittance_min,
            _pad1: 0,
        }
    }

    /// Renders `splats` through `camera`.
    pub fn render(
        &self,
        ctx: &GpuContext,
        splats: &Splats,
        camera: &SplatCamera,
    ) -> Result<Render> {
        let (w, h) = (camera.size.width, camera.size.height);
        if w == 0 || h == 0 {
            return Err(GpuError::shape(
                "render",
                format!("image size {}", camera.size),
            ));
        }
        let projection = project(ctx, splats, camera, &self.options)?;
        self.composite(ctx, projection, camera)
    }

    /// The compositing half of [`Rasterizer::render`]: tile binning, the
    /// sort and the compositing of splats already projected for `camera`
    /// (how the tests feed gsplat's own projected splats to the kernels).
    pub fn composite(
        &self,
        ctx: &GpuContext,
        projection: Projection,
        camera: &SplatCamera,
    ) -> Result<Render> {
        let (w, h) = (camera.size.width, camera.size.height);
        let tiles = tile_grid(camera);
        let num_tiles = (tiles[0] * tiles[1]) as usize;
        let n = projection.len;
        let tp = |isects: usize| TileParams {
            n: n as u32,
            tiles_x: tiles[0],
            tiles_y: tiles[1],
            isects: isects as u32,
            alpha_threshold: self.options.alpha_threshold,
            _pad: [0; 3],
        };
        let order = depth_order(ctx, &projection)?;
        // Intersection offsets in depth order; the word after the last is the total.
        let offsets = Tensor::uninit(ctx, &[n + 1])?;
        let p = tp(0);
        let gather = GATHER_COUNTS.kernel().with("WG", WG);
        let bindings = [
            order.binding(),
            projection.tile_counts.binding(),
            offsets.binding(),
        ];
        gather.launch(ctx, &p, &bindings, grid_1d(ctx, n + 1, WG))?;
        ExclusiveScan.forward(ctx, &offsets, n + 1)?;
        let total = bytemuck::cast_slice::<f32, u32>(&offsets.read_range(ctx, n, 1)?)[0] as usize;
        let tile_keys = Tensor::uninit(ctx, &[total.max(1)])?;
        let isect_splats = Tensor::uninit(ctx, &[total.max(1)])?;
        let p = tp(total);
        let write = WRITE_ISECTS.kernel().with("WG", WG);
        let bindings = [
            order.binding(),
            projection.tile_counts.binding(),
            projection.projected.binding(),
            offsets.binding(),
            tile_keys.binding(),
            isect_splats.binding(),
        ];
        write.launch(ctx, &p, &bindings, grid_1d(ctx, n, WG))?;
        // Stable sort on the tile bits only: each tile stays in depth order.
        // The bits hold `num_tiles` itself, the key of write_isects' filler.
        let bits = (usize::BITS - num_tiles.leading_zeros()).max(1);
        let (sorted_tiles, sorted_splats) =
            RadixSort { bits }.forward(ctx, &tile_keys, &isect_splats, total)?;
        let tile_ranges = Tensor::from_u32(ctx, &vec![0; 2 * num_tiles], &[2 * num_tiles])?;
        let bounds = TILE_BOUNDS.kernel().with("WG", WG);
        let bindings = [sorted_tiles.binding(), tile_ranges.binding()];
        bounds.launch(ctx, &p, &bindings, grid_1d(ctx, total, WG))?;
        let longest = longest_list(ctx, &tile_ranges, total)?;
        let window = match ctx.adapter_class() {
            AdapterClass::Cpu => CPU_WINDOW,
            AdapterClass::Gpu => longest.max(1),
        };
        let windows = windows(longest, window);
        // Composite.
        let rgb = Tensor::uninit(ctx, &[h, w, 3])?;
        let depth = Tensor::uninit(ctx, &[h, w])?;
        let alpha = Tensor::uninit(ctx, &[h, w])?;
        let last = Tensor::uninit(ctx, &[h, w, 2])?;
        let state = if windows.len() > 1 {
            Tensor::uninit(ctx, &[h * w, FORWARD_STATE])?
        } else {
            Tensor::uninit(ctx, &[1])?
        };
        let kernel = match self.layout {
            Layout::PerPixel => RASTERIZE_FORWARD.kernel(),
            Layout::Strips => RASTERIZE_FORWARD_STRIPS.kernel(),
        };
        for (k, &window) in windows.iter().enumerate() {
            let rp = self.raster_params(camera, window, k == 0, k + 1 == windows.len());
            let bindings = [
                projection.projected.binding(),
                sorted_splats.binding(),
                tile_ranges.binding(),
                state.binding(),
                rgb.binding(),
                depth.binding(),
                alpha.binding(),
                last.binding(),
            ];
            kernel.launch(ctx, &rp, &bindings, [tiles[0], tiles[1], 1])?;
        }
        Ok(Render {
            width: w,
            height: h,
            rgb,
            depth,
            alpha,
            intersections: total,
            projection,
            isect_splats: sorted_splats,
            tile_ranges,
            last,
            windows,
        })
    }

    /// Renders `camera`'s view and reads it back: values (0..1 unclamped,
    /// `[H, W, 3]`) for metrics and 8-bit pixels for files.
    pub fn render_image(
        &self,
        ctx: &GpuContext,
        splats: &Splats,
        camera: &SplatCamera,
    ) -> Result<(Vec<f64>, image::RgbImage)> {
        self.render(ctx, splats, camera)?.image(ctx)
    }

    /// Gradients of the splat parameters from the gradient of the image:
    /// `v_image` is `[H, W, 5]` (d rgb, d depth, d alpha per pixel).
    pub fn backward(
        &self,
        ctx: &GpuContext,
        splats: &Splats,
        camera: &SplatCamera,
        render: &Render,
        v_image: &Tensor,
    ) -> Result<(SplatGrads, Tensor)> {
        let v_projected = self.composite_backward(ctx, camera, render, v_image)?;
        let grads = project_backward(
            ctx,
            splats,
            camera,
            &self.options,
            &render.projection,
            &v_projected,
        )?;
        Ok((grads, v_projected))
    }

    /// The compositing half of [`Rasterizer::backward`]: the gradient of
    /// every projected splat, `[N, V_PROJECTED_STRIDE]` (mean2d, conic,
    /// opacity, rgb, depth).
    pub fn composite_backward(
        &self,
        ctx: &GpuContext,
        camera: &SplatCamera,
        render: &Render,
        v_image: &Tensor,
    ) -> Result<Tensor> {
        let (w, h) = (render.width, render.height);
        if v_image.numel() != w * h * 5 {
            return Err(GpuError::shape(
                "render backward",
                format!(
                    "image gradient {:?}, expected [{h}, {w}, 5]",
                    v_image.shape()
                ),
            ));
        }
        let n = render.projection.len;
        let v_projected = Tensor::zeros(ctx, &[n.max(1), V_PROJECTED_STRIDE])?;
        let entry = match (self.layout, self.atomics) {
            (Layout::PerPixel, Atomics::Subgroup) => &RASTERIZE_BACKWARD_SUBGROUP,
            (Layout::PerPixel, Atomics::Native) => &RASTERIZE_BACKWARD,
            (Layout::PerPixel, Atomics::CompareExchange) => &RASTERIZE_BACKWARD_CAS,
            (Layout::Strips, Atomics::Subgroup) => &RASTERIZE_BACKWARD_STRIPS_SUBGROUP,
            (Layout::Strips, Atomics::Native) => &RASTERIZE_BACKWARD_STRIPS,
            (Layout::Strips, Atomics::CompareExchange) => &RASTERIZE_BACKWARD_STRIPS_CAS,
        };
        let kernel = entry.kernel();
        let windows = &render.windows;
        let state = if windows.len() > 1 {
            Tensor::uninit(ctx, &[h * w, BACKWARD_STATE])?
        } else {
            Tensor::uninit(ctx, &[1])?
        };
        let tiles = tile_grid(camera);
        let count = windows.len();
        // From the back of each list to the front: the per-pixel state
        // (transmittance, what lies behind) carried in `state`.
        for (k, &window) in windows.iter().rev().enumerate() {
            let rp = self.raster_params(camera, window, k == 0, k + 1 == count);
            let bindings = [
                render.projection.projected.binding(),
                render.isect_splats.binding(),
                render.tile_ranges.binding(),
                state.binding(),
                render.depth.binding(),
                render.alpha.binding(),
                render.last.binding(),
                v_image.binding(),
                v_projected.binding(),
            ];
            kernel.launch(ctx, &rp, &bindings, [tiles[0], tiles[1], 1])?;
        }
        Ok(v_projected)
    }
}

/// The longest tile list: read back on a CPU adapter, whose loop budget
/// bounds how much of a list one dispatch may take; the total elsewhere
/// (one window takes every list whole).
fn longest_list(ctx: &GpuContext, tile_ranges: &Tensor, total: usize) -> Result<u32> {
    if ctx.adapter_class() != AdapterClass::Cpu {
        return Ok(total as u32);
    }
    let r = tile_ranges.to_u32_vec(ctx)?;
    Ok(r.chunks(2)
        .map(|c| c[1].saturating_sub(c[0]))
        .max()
        .unwrap_or(0))
}

/// Windows `(start, length)` of `window` entries covering a list of
/// `longest`, one dispatch each (at least one).
fn windows(longest: u32, window: u32) -> Vec<(u32, u32)> {
    let count = longest.div_ceil(window).max(1);
    (0..count).map(|k| (k * window, window)).collect()
}
