//! TAPIR and BootsTAPIR checkpoints: variants, hyper-parameters, and the
//! exact tensor list of tapnet's torch state_dict
//! (`tapnet/torch/tapir_model.py`, `nets.py`).

use std::path::PathBuf;

use thiserror::Error;

use crate::gpu::{WeightError, Weights};

/// Problems with a tracker checkpoint.
#[derive(Debug, Error)]
pub enum TrackError {
    /// A tensor is missing or has the wrong shape, or the file is damaged.
    #[error(transparent)]
    Weights(#[from] WeightError),
    /// GPU work failed.
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    /// Frames or queries the tracker cannot use.
    #[error("{0}")]
    Input(String),
    /// The file is not the variant asked for, or no known variant.
    #[error("{path}: {msg}")]
    Variant {
        /// The weights file.
        path: PathBuf,
        /// What does not fit.
        msg: String,
    },
}

/// The published networks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TapirVariant {
    /// TAPIR (`tapir_checkpoint_panning`): ResNet features, no extra convs,
    /// no pooled pyramid level; 31.07 M parameters.
    Tapir,
    /// BootsTAPIR (`bootstapir_checkpoint_v2`, and the causal one): five
    /// extra conv blocks on the low-resolution features and one pooled
    /// pyramid level; 54.70 M parameters.
    #[value(name = "bootstapir")]
    BootsTapir,
}

/// Whether the mixer's temporal convolutions see the future.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Temporal {
    /// Centred convolutions over the whole clip (TAPIR, BootsTAPIR).
    Offline,
    /// Causal convolutions, frame by frame (the online BootsTAPIR).
    Causal,
}

/// Hyper-parameters of a tracker, as tapnet's `TAPIR(...)` takes them.
#[derive(Clone, Debug, PartialEq)]
pub struct TapirConfig {
    /// The network.
    pub variant: TapirVariant,
    /// Causal temporal convolutions in the mixer (the online model). The
    /// shapes are the same as offline, so this cannot be detected: it is the
    /// caller's choice and must match the checkpoint.
    pub causal: bool,
    /// Sharpness of the cost-volume soft-argmax. The defaults are the JAX
    /// training configs the checkpoints come from: 20 for TAPIR
    /// (configs/tapir_config.py), 10 for BootsTAPIR
    /// (configs/tapir_bootstrap_config.py, and tapnet's JAX colabs); tapnet's
    /// torch port defaults to 20 for both.
    pub softmax_temperature: f32,
    /// Refinement iterations per resolution.
    pub pips_iterations: usize,
    /// Correlation patch side (7 → 49 values per level).
    pub patch_size: usize,
    /// Mixer width.
    pub mixer_hidden: usize,
    /// Mixer blocks.
    pub mixer_blocks: usize,
    /// ResNet blocks per group.
    pub blocks_per_group: [usize; 4],
    /// Input resolution of the initial estimate.
    pub initial_resolution: (usize, usize),
}

/// ResNet group widths and strides (the hires grid is group 1, lowres group 3).
const GROUPS: [(usize, usize); 4] = [(64, 1), (128, 2), (256, 2), (256, 1)];
/// Channels of the low- and high-resolution feature grids.
const LOWRES: usize = 256;
const HIRES: usize = 128;
const EXTRA_CONV_BLOCKS: usize = 5;

impl TapirConfig {
    /// The reference defaults for a variant.
    pub fn new(variant: TapirVariant, temporal: Temporal) -> Self {
        Self {
            variant,
            causal: temporal == Temporal::Causal,
            softmax_temperature: match variant {
                TapirVariant::Tapir => 20.0,
                TapirVariant::BootsTapir => 10.0,
            },
            pips_iterations: 4,
            patch_size: 7,
            mixer_hidden: 512,
            mixer_blocks: 12,
            blocks_per_group: [2, 2, 2, 2],
            initial_resolution: (256, 256),
        }
    }

    /// Pooled pyramid levels beyond the two grids (0 TAPIR, 1 BootsTAPIR).
    pub fn pyramid_level(&self) -> usize {
        match self.variant {
            TapirVariant::Tapir => 0,
            TapirVariant::BootsTapir => 1,
        }
    }

    /// Mixer input per (query, frame): occlusion, distance, the two feature
    /// vectors and the correlations of every level (486 TAPIR, 535 BootsTAPIR).
    pub fn mixer_input(&self) -> usize {
        let corr = self.patch_size * self.patch_size * (self.pyramid_level() + 2);
        4 + HIRES + LOWRES + corr
    }

    /// Mixer output: position (2), occlusion, distance, feature updates.
    pub fn mixer_output(&self) -> usize {
        4 + HIRES + LOWRES
    }

    /// Tells the variant from the shapes (mixer input width, extra convs)
    /// and refuses files that match neither or contradict `expected`.
    pub fn detect(
        weights: &Weights,
        expected: Option<TapirVariant>,
        temporal: Temporal,
    ) -> Result<Self, TrackError> {
        let err = |msg: String| TrackError::Variant {
            path: weights.path().to_path_buf(),
            msg,
        };
        let name = "torch_pips_mixer.linear.weight";
        let mixer_in = weights
            .shape_of(name)
            .and_then(|s| s.get(1).copied())
            .ok_or_else(|| {
                err(format!(
                    "no '{name}': not a TAPIR checkpoint (torch state_dict names)"
                ))
            })?;
        let extra = weights.contains("extra_convs.blocks.0.conv.weight");
        let tapir = Self::new(TapirVariant::Tapir, temporal);
        let boots = Self::new(TapirVariant::BootsTapir, temporal);
        let found = match (mixer_in, extra) {
            (n, false) if n == tapir.mixer_input() => tapir,
            (n, true) if n == boots.mixer_input() => boots,
            (n, e) => {
                return Err(err(format!(
                    "mixer input {n} with extra convs {}: neither TAPIR ({} without) nor \
                     BootsTAPIR ({} with); an old v1 BootsTAPIR checkpoint?",
                    if e { "present" } else { "absent" },
                    tapir.mixer_input(),
                    boots.mixer_input()
                )))
            }
        };
        if let Some(want) = expected {
            if want != found.variant {
                return Err(err(format!(
                    "the file is {:?} but {want:?} was asked for",
                    found.variant
                )));
            }
        }
        found.check(weights)?;
        Ok(found)
    }

    /// Every expected tensor present with its shape, and nothing else.
    pub fn check(&self, weights: &Weights) -> Result<(), TrackError> {
        if let Some(extra) = weights.check_shapes(&self.tensors())?.first() {
            return Err(TrackError::Variant {
                path: weights.path().to_path_buf(),
                msg: format!("unexpected tensor '{extra}' for {:?}", self.variant),
            });
        }
        Ok(())
    }

    /// The state_dict of tapnet's torch `TAPIR` for this configuration:
    /// names and shapes.
    pub fn tensors(&self) -> Vec<(String, Vec<usize>)> {
        let mut out: Vec<(String, Vec<usize>)> = Vec::new();
        let mut push = |name: String, shape: Vec<usize>| out.push((name, shape));
        push("resnet_torch.initial_conv.weight".into(), vec![64, 3, 7, 7]);
        let mut cin = 64;
        for (g, &(cout, _stride)) in GROUPS.iter().enumerate() {
            for b in 0..self.blocks_per_group[g] {
                let p = format!("resnet_torch.block_groups.{g}.blocks.{b}");
                let block_in = if b == 0 { cin } else { cout };
                if b == 0 {
                    push(format!("{p}.proj_conv.weight"), vec![cout, block_in, 1, 1]);
                }
                for n in 0..2 {
                    let c = if n == 0 { block_in } else { cout };
                    push(format!("{p}.bn_{n}.weight"), vec![c]);
                    push(format!("{p}.bn_{n}.bias"), vec![c]);
                }
                push(format!("{p}.conv_0.weight"), vec![cout, block_in, 3, 3]);
                push(format!("{p}.conv_1.weight"), vec![cout, cout, 3, 3]);
            }
            cin = cout;
        }
        let cv = "torch_cost_volume_track_mods";
        for (name, w) in [
            ("hid1", vec![16, 1, 3, 3]),
            ("hid2", vec![1, 16, 3, 3]),
            ("hid3", vec![32, 16, 3, 3]),
            ("hid4", vec![16, 32]),
            ("occ_out", vec![2, 16]),
        ] {
            let bias = vec![w[0]];
            push(format!("{cv}.{name}.weight"), w);
            push(format!("{cv}.{name}.bias"), bias);
        }
        let (h, wide) = (self.mixer_hidden, 4 * self.mixer_hidden);
        let m = "torch_pips_mixer";
        push(format!("{m}.linear.weight"), vec![h, self.mixer_input()]);
        push(format!("{m}.linear.bias"), vec![h]);
        for i in 0..self.mixer_blocks {
            let p = format!("{m}.blocks.{i}");
            push(format!("{p}.layer_norm.weight"), vec![h]);
            for conv in ["mlp1_up", "mlp1_up_1"] {
                push(format!("{p}.{conv}.weight"), vec![wide, 1, 3]);
                push(format!("{p}.{conv}.bias"), vec![wide]);
            }
            push(format!("{p}.layer_norm_1.weight"), vec![h]);
            push(
                format!("{p}.conv_channels_mixer.mlp2_up.weight"),
                vec![wide, h],
            );
            push(format!("{p}.conv_channels_mixer.mlp2_up.bias"), vec![wide]);
            push(
                format!("{p}.conv_channels_mixer.mlp2_down.weight"),
                vec![h, wide],
            );
            push(format!("{p}.conv_channels_mixer.mlp2_down.bias"), vec![h]);
        }
        push(format!("{m}.layer_norm.weight"), vec![h]);
        push(format!("{m}.linear_1.weight"), vec![self.mixer_output(), h]);
        push(format!("{m}.linear_1.bias"), vec![self.mixer_output()]);
        if self.variant == TapirVariant::BootsTapir {
            for i in 0..EXTRA_CONV_BLOCKS {
                let p = format!("extra_convs.blocks.{i}");
                push(format!("{p}.layer_norm.weight"), vec![LOWRES]);
                push(format!("{p}.layer_norm.bias"), vec![LOWRES]);
                push(format!("{p}.conv.weight"), vec![4 * LOWRES, LOWRES, 3, 3]);
                push(format!("{p}.conv.bias"), vec![4 * LOWRES]);
                push(format!("{p}.conv_1.weight"), vec![LOWRES, 4 * LOWRES, 3, 3]);
                push(format!("{p}.conv_1.bias"), vec![LOWRES]);
            }
        }
        out
    }
}
