//! TAPIR's iterative refinement (tapnet's `refine_pips` and `PIPSMLPMixer`):
//! local correlations around the current estimate, a depthwise-conv mixer
//! over time, and an additive update of position, logits and features.

use bytemuck::{Pod, Zeroable};

mod mixer;
pub use mixer::{CausalState, Mixer};

use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};
use crate::ops::elementwise::check_u32;
use crate::ops::{grid_1d, launch, Activation, HostTensor};

/// `shaders/track/refine.wgsl`.
pub static SHADER: Shader = crate::shader!("track/refine.wgsl");

const WG: u32 = 256;
/// Per-track feature width: hires (128) then lowres (256) channels.
pub const FEATURE: usize = 384;
const HIRES: usize = 128;
/// Mixer output: position (2), logits (2), feature update (384).
const UPDATE: usize = 4 + FEATURE;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct InputParams {
    queries: u32,
    frames: u32,
    frame0: u32,
    total_frames: u32,
    width: u32,
    levels: u32,
    patch: u32,
    _pad: u32,
    dims: [[u32; 4]; 3],
    scale: [[f32; 4]; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct MixParams {
    rows: u32,
    frames: u32,
    channels: u32,
    left: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct UpdateParams {
    rows: u32,
    width: u32,
    scale_x: f32,
    scale_y: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct StepParams {
    rows: u32,
    channels: u32,
    _pad: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct TileParams {
    queries: u32,
    frames: u32,
    _pad: [u32; 2],
}

crate::kernel_entry!(static MIXER_INPUT: InputParams = SHADER, "mixer_input";);
crate::kernel_entry!(static TEMPORAL_MIX: MixParams = SHADER, "temporal_mix";);
crate::kernel_entry!(static UPDATE_KERNEL: UpdateParams = SHADER, "update";);
crate::kernel_entry!(static TILE_QUERIES: TileParams = SHADER, "tile_queries";);
crate::kernel_entry!(static TEMPORAL_STEP: StepParams = SHADER, "temporal_step";);

/// How patch coordinates are normalised before bilinear sampling.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PatchSampling {
    /// Cell coordinates as they are (the JAX model the checkpoints were
    /// trained with).
    #[default]
    Raster,
    /// tapnet torch's `map_coordinates_2d`, which divides x by the grid
    /// height as well as y: identical on square grids, stretched in x on
    /// non-square ones. Only for reproducing the torch code.
    TorchHeightOnly,
}

/// Builds the mixer input `[N, T, 4 + 384 + 49·levels]` for the frames of
/// one grid slab: zeros (tapnet zeroes the position input), the logits, the
/// track feature, and per pyramid level the 7×7 bilinear correlations
/// (zeros outside the grid) between the level's grid around the current
/// estimate and the track feature (hires part for level 0, lowres after).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MixerInput {
    /// Patch side (7).
    pub patch: usize,
    /// Initial-resolution size (height, width) the positions are in.
    pub initial: (usize, usize),
    /// Coordinate normalisation.
    pub sampling: PatchSampling,
}

/// The state of a chunk of tracks on the GPU.
pub struct TrackState {
    /// `[N, T, 2]` (x, y) in initial-resolution pixels.
    pub pos: Tensor,
    /// `[N, T, 2]` occlusion and expected-distance logits.
    pub logits: Tensor,
    /// `[N, T, 384]` mixer features.
    pub feat: Tensor,
}

impl MixerInput {
    fn params(
        &self,
        state: &[&[usize]; 3],
        grids: &[&[usize]],
        frame0: usize,
    ) -> Result<InputParams> {
        let err = |m: String| GpuError::shape("mixer_input", m);
        let (&[n, total, 2], &[n2, t2, 2], &[n3, t3, FEATURE]) = (state[0], state[1], state[2])
        else {
            return Err(err(format!("state shapes {state:?}")));
        };
        if (n2, n3, t2, t3) != (n, n, total, total) || grids.is_empty() || grids.len() > 3 {
            return Err(err(format!(
                "state shapes {state:?}, {} grid levels",
                grids.len()
            )));
        }
        let frames = grids[0][0];
        let mut dims = [[0u32; 4]; 3];
        let mut scale = [[0f32; 4]; 3];
        for (l, g) in grids.iter().enumerate() {
            let &[gf, gh, gw, c] = *g else {
                return Err(err(format!("grid {g:?} is not [F, h, w, C]")));
            };
            let want = if l == 0 { HIRES } else { FEATURE - HIRES };
            if gf != frames || c != want || frame0 + frames > total {
                return Err(err(format!(
                    "grid {l} {g:?} for frames {frame0}.. of {total}"
                )));
            }
            dims[l] = [gh as u32, gw as u32, c as u32, 0];
            let torch = match self.sampling {
                PatchSampling::Raster => 1.0,
                PatchSampling::TorchHeightOnly => gw as f32 / gh as f32,
            };
            scale[l] = [
                gw as f32 / self.initial.1 as f32,
                gh as f32 / self.initial.0 as f32,
                torch,
                0.0,
            ];
            check_u32("mixer_input", gf * gh * gw * c)?;
        }
        let width = 4 + FEATURE + self.patch * self.patch * grids.len();
        check_u32("mixer_input", n * total * width)?;
        Ok(InputParams {
            queries: n as u32,
            frames: frames as u32,
            frame0: frame0 as u32,
            total_frames: total as u32,
            width: width as u32,
            levels: grids.len() as u32,
            patch: self.patch as u32,
            _pad: 0,
            dims,
            scale,
        })
    }

    /// Width of the mixer input for `levels` pyramid levels.
    pub fn width(&self, levels: usize) -> usize {
        4 + FEATURE + self.patch * self.patch * levels
    }

    /// Writes frames `frame0 ..` of `out` `[N, T, width]` from the slab's
    /// grids (`[F, h, w, C]` per level, hires first).
    pub fn forward(
        &self,
        ctx: &GpuContext,
        state: &TrackState,
        grids: &[&Tensor],
        frame0: usize,
        out: &Tensor,
    ) -> Result<()> {
        let shapes: Vec<&[usize]> = grids.iter().map(|g| g.shape()).collect();
        let p = self.params(
            &[state.pos.shape(), state.logits.shape(), state.feat.shape()],
            &shapes,
            frame0,
        )?;
        if out.shape()
            != [
                p.queries as usize,
                p.total_frames as usize,
                p.width as usize,
            ]
        {
            return Err(GpuError::shape(
                "mixer_input",
                format!("output {:?}", out.shape()),
            ));
        }
        // 4 bilinear corners x up to 256 / 4 texels per correlation.
        ctx.check_loop_budget("mixer_input", 4 * (FEATURE - HIRES) as u64 / 4)?;
        let g = |l: usize| grids[l.min(grids.len() - 1)];
        let spec = MIXER_INPUT.kernel().with("WG", WG);
        let n = (p.queries * p.frames * p.width) as usize;
        launch(
            ctx,
            &spec,
            &p,
            &[
                &state.pos,
                &state.logits,
                &state.feat,
                g(0),
                g(1),
                g(2),
                out,
            ],
            grid_1d(ctx, n, WG),
        )
    }

    /// CPU reference (f64), writing the same frames of `out`.
    pub fn reference(
        &self,
        pos: &HostTensor,
        logits: &HostTensor,
        feat: &HostTensor,
        grids: &[&HostTensor],
        frame0: usize,
        out: &mut HostTensor,
    ) {
        let shapes: Vec<&[usize]> = grids.iter().map(|g| g.shape.as_slice()).collect();
        let p = self
            .params(&[&pos.shape, &logits.shape, &feat.shape], &shapes, frame0)
            .expect("valid shapes");
        let (total, width, pp) = (
            p.total_frames as usize,
            p.width as usize,
            self.patch * self.patch,
        );
        let half = (self.patch / 2) as f64;
        for q in 0..p.queries as usize {
            for tl in 0..p.frames as usize {
                let track = q * total + frame0 + tl;
                let row = &mut out.data[track * width..(track + 1) * width];
                let f = &feat.data[track * FEATURE..(track + 1) * FEATURE];
                row[..2].fill(0.0);
                row[2..4].copy_from_slice(&logits.data[2 * track..2 * track + 2]);
                row[4..4 + FEATURE].copy_from_slice(f);
                for (l, g) in grids.iter().enumerate() {
                    let [gh, gw, c, _] = p.dims[l].map(|v| v as usize);
                    let [sx, sy, sz, _] = p.scale[l].map(|v| v as f64);
                    let fq = if l == 0 { &f[..HIRES] } else { &f[HIRES..] };
                    for s in 0..pp {
                        let cx = pos.data[2 * track] as f64 * sx + (s % self.patch) as f64 - half;
                        let cy =
                            pos.data[2 * track + 1] as f64 * sy + (s / self.patch) as f64 - half;
                        let (px, py) = (cx * sz - 0.5, cy - 0.5);
                        let (x0, y0) = (px.floor() as i64, py.floor() as i64);
                        let mut acc = 0.0;
                        for (xi, yi) in [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)] {
                            if xi < 0 || yi < 0 || xi >= gw as i64 || yi >= gh as i64 {
                                continue;
                            }
                            let wt =
                                (1.0 - (px - xi as f64).abs()) * (1.0 - (py - yi as f64).abs());
                            let cell = ((tl * gh + yi as usize) * gw + xi as usize) * c;
                            let dot: f64 =
                                (0..c).map(|k| g.data[cell + k] as f64 * fq[k] as f64).sum();
                            acc += wt * dot;
                        }
                        row[4 + FEATURE + l * pp + s] = acc as f32;
                    }
                }
            }
        }
    }
}

/// The temporal half of a PIPs mixer block, fused: for `normed` (the layer
/// norm of `skip`) `[N, T, C]`, channel c feeds the 4 depthwise channels
/// 4c + j of `mlp1_up` (k = 3), tanh-GELU, `mlp1_up_1` (k = 3), and the 4
/// are summed back (`x[..., 0::4] + … + x[..., 3::4]`); `skip` is added.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TemporalMix {
    /// Causal convolutions (all padding on the left) instead of SAME.
    pub causal: bool,
}

/// `mlp1_up` and `mlp1_up_1`: weights `[4C, 1, 3]` and biases `[4C]`.
pub struct TemporalWeights {
    pub(super) up: (Tensor, Tensor),
    pub(super) up1: (Tensor, Tensor),
}

impl TemporalWeights {
    /// `mlp1_up` weight `[4C, 1, 3]` and bias, `mlp1_up_1` weight and bias.
    pub fn new(up: Tensor, up_bias: Tensor, up1: Tensor, up1_bias: Tensor) -> Self {
        Self {
            up: (up, up_bias),
            up1: (up1, up1_bias),
        }
    }
}

impl TemporalMix {
    fn params(&self, x: &[usize], w: &[usize]) -> Result<MixParams> {
        let (&[n, t, c], &[o, 1, 3]) = (x, w) else {
            return Err(GpuError::shape(
                "temporal_mix",
                format!("x {x:?}, weight {w:?}"),
            ));
        };
        if o != 4 * c {
            return Err(GpuError::shape(
                "temporal_mix",
                format!("x {x:?} needs weight [{}, 1, 3], got {w:?}", 4 * c),
            ));
        }
        check_u32("temporal_mix", n * t * o)?;
        Ok(MixParams {
            rows: n as u32,
            frames: t as u32,
            channels: c as u32,
            left: if self.causal { 2 } else { 1 },
        })
    }

    /// Runs on the GPU.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        normed: &Tensor,
        skip: &Tensor,
        w: &TemporalWeights,
    ) -> Result<Tensor> {
        let p = self.params(normed.shape(), w.up.0.shape())?;
        if skip.shape() != normed.shape() {
            return Err(GpuError::shape(
                "temporal_mix",
                format!("skip {:?}", skip.shape()),
            ));
        }
        let y = Tensor::uninit(ctx, normed.shape())?;
        let spec = TEMPORAL_MIX.kernel().with("WG", WG);
        launch(
            ctx,
            &spec,
            &p,
            &[normed, skip, &w.up.0, &w.up.1, &w.up1.0, &w.up1.1, &y],
            grid_1d(ctx, normed.numel(), WG),
        )?;
        Ok(y)
    }

    /// Weights of [`TemporalMix::forward_step`] from `mlp1_up` weight `[4C, 1, 3]`,
    /// bias, `mlp1_up_1` weight and bias: 8 values per depthwise channel.
    pub fn pack_step_weights([w, b, w1, b1]: [&[f32]; 4]) -> Vec<f32> {
        (0..b.len())
            .flat_map(|o| {
                [
                    w[3 * o],
                    w[3 * o + 1],
                    w[3 * o + 2],
                    b[o],
                    w1[3 * o],
                    w1[3 * o + 1],
                    w1[3 * o + 2],
                    b1[o],
                ]
            })
            .collect()
    }

    /// One new frame of the causal block: `normed` and `skip` `[N, C]`, packed
    /// weights `[4C, 8]`, and the state (last two inputs `[N, 2, C]`, last two
    /// GELU outputs `[N, 2, 4C]`), which is advanced in place. Stepping
    /// through a sequence from a zero state gives the causal
    /// [`TemporalMix::forward`] of the whole sequence, frame by frame (its
    /// reference is that of the whole sequence).
    pub fn forward_step(
        &self,
        ctx: &GpuContext,
        normed: &Tensor,
        skip: &Tensor,
        packed: &Tensor,
        (x_ctx, h_ctx): (&Tensor, &Tensor),
    ) -> Result<Tensor> {
        let &[n, c] = normed.shape() else {
            return Err(GpuError::shape(
                "temporal_step",
                format!("input {:?}", normed.shape()),
            ));
        };
        if !self.causal
            || skip.shape() != normed.shape()
            || packed.shape() != [4 * c, 8]
            || x_ctx.shape() != [n, 2, c]
            || h_ctx.shape() != [n, 2, 4 * c]
        {
            return Err(GpuError::shape(
                "temporal_step",
                format!(
                    "causal {} input {:?}, skip {:?}, weights {:?}, state {:?} {:?}",
                    self.causal,
                    normed.shape(),
                    skip.shape(),
                    packed.shape(),
                    x_ctx.shape(),
                    h_ctx.shape()
                ),
            ));
        }
        check_u32("temporal_step", n * 8 * c)?;
        let y = Tensor::uninit(ctx, normed.shape())?;
        let p = StepParams {
            rows: n as u32,
            channels: c as u32,
            _pad: [0; 2],
        };
        let spec = TEMPORAL_STEP.kernel().with("WG", WG);
        launch(
            ctx,
            &spec,
            &p,
            &[normed, skip, packed, x_ctx, h_ctx, &y],
            grid_1d(ctx, n * c, WG),
        )?;
        Ok(y)
    }

    /// CPU reference (f64), written as tapnet's two grouped Conv1d calls.
    pub fn reference(
        &self,
        normed: &HostTensor,
        skip: &HostTensor,
        w: [&HostTensor; 4],
    ) -> HostTensor {
        let p = self
            .params(&normed.shape, &w[0].shape)
            .expect("valid shapes");
        let (n, t, c, left) = (
            p.rows as usize,
            p.frames as usize,
            p.channels as usize,
            p.left as i64,
        );
        let conv = |input: &dyn Fn(i64) -> f64, wt: &[f32], b: f32, ti: i64| -> f64 {
            (0..3)
                .map(|k| {
                    let s = ti + k - left;
                    if s < 0 || s >= t as i64 {
                        0.0
                    } else {
                        wt[k as usize] as f64 * input(s)
                    }
                })
                .sum::<f64>()
                + b as f64
        };
        let mut out = skip.data.clone();
        for seq in 0..n {
            for ch in 0..c {
                for j in 0..4 {
                    let o = 4 * ch + j;
                    let x = |s: i64| normed.data[(seq * t + s as usize) * c + ch] as f64;
                    let h = |s: i64| {
                        Activation::GeluTanh.apply(conv(
                            &x,
                            &w[0].data[3 * o..3 * o + 3],
                            w[1].data[o],
                            s,
                        ) as f32) as f64
                    };
                    for ti in 0..t {
                        out[(seq * t + ti) * c + ch] +=
                            conv(&h, &w[2].data[3 * o..3 * o + 3], w[3].data[o], ti as i64) as f32;
                    }
                }
            }
        }
        HostTensor::new(&normed.shape, out)
    }
}

/// Adds the mixer output `[N·T, 388]` to a chunk's state: position (scaled
/// from refinement-resolution to initial-resolution pixels), logits, features.
pub fn update(ctx: &GpuContext, res: &Tensor, state: &TrackState, scale: (f32, f32)) -> Result<()> {
    let rows = state.pos.numel() / 2;
    if res.numel() != rows * UPDATE || state.feat.numel() != rows * FEATURE {
        return Err(GpuError::shape(
            "update",
            format!("mixer output {:?} for {rows} tracks", res.shape()),
        ));
    }
    let p = UpdateParams {
        rows: rows as u32,
        width: UPDATE as u32,
        scale_x: scale.0,
        scale_y: scale.1,
    };
    let spec = UPDATE_KERNEL.kernel().with("WG", WG);
    launch(
        ctx,
        &spec,
        &p,
        &[res, &state.pos, &state.logits, &state.feat],
        grid_1d(ctx, res.numel(), WG),
    )
}

/// Fills `feat` `[N, T, 384]` with the query features (hires `[N, 128]`,
/// lowres `[N, 256]`) on every frame: the first iteration's track features.
pub fn tile_queries(
    ctx: &GpuContext,
    hires: &Tensor,
    lowres: &Tensor,
    feat: &Tensor,
) -> Result<()> {
    let &[n, t, FEATURE] = feat.shape() else {
        return Err(GpuError::shape(
            "tile_queries",
            format!("features {:?}", feat.shape()),
        ));
    };
    if hires.numel() != n * HIRES || lowres.numel() != n * (FEATURE - HIRES) {
        return Err(GpuError::shape(
            "tile_queries",
            format!("queries {:?} {:?}", hires.shape(), lowres.shape()),
        ));
    }
    let p = TileParams {
        queries: n as u32,
        frames: t as u32,
        _pad: [0; 2],
    };
    let spec = TILE_QUERIES.kernel().with("WG", WG);
    launch(
        ctx,
        &spec,
        &p,
        &[hires, lowres, feat],
        grid_1d(ctx, feat.numel(), WG),
    )
}
