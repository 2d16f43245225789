//! PIPs' MLP-Mixer (tapnet's `PIPSMLPMixer`): the blocks that turn a
//! track's local correlations and features over time into its update, run
//! whole (offline TAPIR) or one frame at a time with a causal state
//! (online BootsTAPIR). Its temporal convolutions are [`TemporalMix`].

use super::{TemporalMix, TemporalWeights, UPDATE};
use crate::gpu::{GpuContext, GpuError, Result, Tensor, Weights};
use crate::ops::{Activation, Binary, BinaryOp, LayerNorm, Matmul};
use crate::track::config::{TapirConfig, TrackError};

struct MixerBlock {
    norm: Tensor,
    temporal: TemporalWeights,
    /// Causal models: the temporal weights packed per depthwise channel for
    /// `temporal_step` (weight 3, bias, weight 3, bias).
    step: Option<Tensor>,
    norm1: Tensor,
    up: (Tensor, Tensor),
    down: (Tensor, Tensor),
}

/// `torch_pips_mixer`: linear to 512, 12 blocks, layer norm, linear to 388.
pub struct Mixer {
    linear: (Tensor, Tensor),
    blocks: Vec<MixerBlock>,
    norm: Tensor,
    linear1: (Tensor, Tensor),
    temporal: TemporalMix,
}

impl Mixer {
    /// Uploads `torch_pips_mixer.*`.
    pub fn load(
        ctx: &GpuContext,
        weights: &Weights,
        config: &TapirConfig,
    ) -> std::result::Result<Self, TrackError> {
        let t = |name: &str, shape: &[usize]| {
            weights.tensor(ctx, &format!("torch_pips_mixer.{name}"), shape)
        };
        let wb = |name: &str, w: &[usize]| -> std::result::Result<(Tensor, Tensor), TrackError> {
            Ok((
                t(&format!("{name}.weight"), w)?,
                t(&format!("{name}.bias"), &[w[0]])?,
            ))
        };
        let h = config.mixer_hidden;
        let blocks = (0..config.mixer_blocks)
            .map(|i| {
                let p = format!("blocks.{i}");
                let step = config
                    .causal
                    .then(|| -> std::result::Result<Tensor, TrackError> {
                        let host = |n: &str, s: &[usize]| {
                            weights.host(&format!("torch_pips_mixer.{p}.{n}"), s)
                        };
                        let (w, b) = (
                            host("mlp1_up.weight", &[4 * h, 1, 3])?,
                            host("mlp1_up.bias", &[4 * h])?,
                        );
                        let (w1, b1) = (
                            host("mlp1_up_1.weight", &[4 * h, 1, 3])?,
                            host("mlp1_up_1.bias", &[4 * h])?,
                        );
                        let packed = TemporalMix::pack_step_weights([&w, &b, &w1, &b1]);
                        Ok(Tensor::from_slice(ctx, &packed, &[4 * h, 8])?)
                    })
                    .transpose()?;
                Ok(MixerBlock {
                    step,
                    norm: t(&format!("{p}.layer_norm.weight"), &[h])?,
                    temporal: TemporalWeights {
                        up: wb(&format!("{p}.mlp1_up"), &[4 * h, 1, 3])?,
                        up1: wb(&format!("{p}.mlp1_up_1"), &[4 * h, 1, 3])?,
                    },
                    norm1: t(&format!("{p}.layer_norm_1.weight"), &[h])?,
                    up: wb(&format!("{p}.conv_channels_mixer.mlp2_up"), &[4 * h, h])?,
                    down: wb(&format!("{p}.conv_channels_mixer.mlp2_down"), &[h, 4 * h])?,
                })
            })
            .collect::<std::result::Result<_, TrackError>>()?;
        Ok(Self {
            linear: wb("linear", &[h, config.mixer_input()])?,
            blocks,
            norm: t("layer_norm.weight", &[h])?,
            linear1: wb("linear_1", &[UPDATE, h])?,
            temporal: TemporalMix {
                causal: config.causal,
            },
        })
    }

    /// The mixer on `x` `[N, T, C_in]` (every track's frames as a sequence):
    /// returns `[N·T, 388]`.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        let &[n, t, c] = x.shape() else {
            return Err(GpuError::shape("mixer", format!("input {:?}", x.shape())));
        };
        self.run(ctx, &x.reshape(&[n * t, c])?, &mut |_, b, normed, skip| {
            let w = normed.dim(1);
            let mixed = self.temporal.forward(
                ctx,
                &normed.reshape(&[n, t, w])?,
                &skip.reshape(&[n, t, w])?,
                &b.temporal,
            )?;
            mixed.reshape(&[n * t, w])
        })
    }

    /// The causal mixer on one new frame per track, `x` `[N, C_in]`, given
    /// (and advancing) the state of the frames before: returns `[N, 388]`.
    pub fn forward_step(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        state: &CausalState,
    ) -> Result<Tensor> {
        let &[n, _] = x.shape() else {
            return Err(GpuError::shape(
                "mixer step",
                format!("input {:?}", x.shape()),
            ));
        };
        if state.blocks.len() != self.blocks.len() || state.rows != n {
            return Err(GpuError::shape(
                "mixer step",
                format!(
                    "state for {} rows x {} blocks, input {:?}",
                    state.rows,
                    state.blocks.len(),
                    x.shape()
                ),
            ));
        }
        let step = TemporalMix { causal: true };
        self.run(ctx, x, &mut |i, b, normed, skip| {
            let packed = b.step.as_ref().ok_or_else(|| {
                GpuError::shape(
                    "mixer step",
                    "the mixer was loaded for offline (non-causal) use",
                )
            })?;
            let (x_ctx, h_ctx) = &state.blocks[i];
            step.forward_step(ctx, normed, skip, packed, (x_ctx, h_ctx))
        })
    }

    /// Linear in, the blocks (their temporal half given by `temporal(block
    /// index, block, layer-normed input, input)` on `[rows, 512]`), layer
    /// norm, linear out.
    fn run(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        temporal: &mut dyn FnMut(usize, &MixerBlock, &Tensor, &Tensor) -> Result<Tensor>,
    ) -> Result<Tensor> {
        let ln = LayerNorm { eps: 1e-5 };
        let add = Binary::new(BinaryOp::Add);
        let gelu = Matmul {
            act: Activation::GeluTanh,
            ..Matmul::linear()
        };
        let lin = Matmul::linear();
        let mut h = lin.forward(ctx, x, &self.linear.0, Some(&self.linear.1))?;
        for (i, b) in self.blocks.iter().enumerate() {
            let normed = ln.forward(ctx, &h, &b.norm, None)?;
            let mixed = temporal(i, b, &normed, &h)?;
            let y = ln.forward(ctx, &mixed, &b.norm1, None)?;
            let y = gelu.forward(ctx, &y, &b.up.0, Some(&b.up.1))?;
            let y = lin.forward(ctx, &y, &b.down.0, Some(&b.down.1))?;
            h = add.forward(ctx, &y, &mixed)?;
        }
        let y = ln.forward(ctx, &h, &self.norm, None)?;
        lin.forward(ctx, &y, &self.linear1.0, Some(&self.linear1.1))
    }

    /// A zero state (nothing seen yet) for `rows` tracks.
    pub fn initial_state(&self, ctx: &GpuContext, rows: usize) -> Result<CausalState> {
        let h = self.linear.0.dim(0);
        let blocks = (0..self.blocks.len())
            .map(|_| {
                Ok((
                    Tensor::zeros(ctx, &[rows, 2, h])?,
                    Tensor::zeros(ctx, &[rows, 2, 4 * h])?,
                ))
            })
            .collect::<Result<_>>()?;
        Ok(CausalState { rows, blocks })
    }
}

/// What a causal mixer remembers of a track's past frames: per block, the
/// last two normalised inputs `[N, 2, 512]` and GELU outputs `[N, 2, 2048]`
/// (about 0.25 MB per track and refinement iteration).
pub struct CausalState {
    rows: usize,
    blocks: Vec<(Tensor, Tensor)>,
}

impl CausalState {
    /// Forgets the past of track `row` (a new query takes its place), as
    /// tapnet's `update_query_features` resets the causal state it replaces.
    pub fn reset_row(&self, ctx: &GpuContext, row: usize) -> Result<()> {
        if row >= self.rows {
            return Err(GpuError::shape(
                "CausalState::reset_row",
                format!("row {row} of {}", self.rows),
            ));
        }
        for (inputs, gelu) in &self.blocks {
            for t in [inputs, gelu] {
                let per_row = t.numel() / self.rows;
                t.write_at(ctx, row * per_row, &vec![0.0; per_row])?;
            }
        }
        Ok(())
    }
}
