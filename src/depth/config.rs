//! Which Depth-Anything a checkpoint is: encoder size, tapped layers, neck
//! widths and head type, from a Hugging Face `config.json`, a preset, or the
//! tensor shapes; always checked against the file before inference.

use std::path::Path;

use serde_json::Value;

use super::naming::{BlockTensor, Naming};
use super::DepthError;
use crate::gpu::Weights;

/// What the head predicts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DepthKind {
    /// Affine-invariant inverse depth (ReLU head); raw model units.
    Relative,
    /// Metric depth in metres: `sigmoid(x) * max_depth`.
    Metric {
        /// Largest depth the head can output (Hypersim indoor 20 m, VKITTI outdoor 80 m).
        max_depth: f32,
    },
}

impl DepthKind {
    /// What the maps of a model of this kind hold.
    pub fn unit(self) -> crate::geometry::DepthUnit {
        match self {
            DepthKind::Relative => crate::geometry::DepthUnit::Relative,
            DepthKind::Metric { .. } => crate::geometry::DepthUnit::Metres,
        }
    }
}

/// Encoder size of the published checkpoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncoderSize {
    /// ViT-S/14, 24.8 M parameters with the head.
    Small,
    /// ViT-B/14, 97.5 M.
    Base,
    /// ViT-L/14, 335.3 M.
    Large,
}

/// Model generation: only the tapped layers differ.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Version {
    /// Depth-Anything (2024): the last four blocks.
    V1,
    /// Depth-Anything-V2: blocks spread over the depth.
    V2,
}

/// Everything the forward pass needs to know about a checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthConfig {
    /// Token width D.
    pub hidden: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Attention heads.
    pub heads: usize,
    /// MLP width (4 D for every published model).
    pub mlp_hidden: usize,
    /// Patch size (14).
    pub patch: usize,
    /// LayerNorm epsilon of the encoder (1e-6).
    pub eps: f32,
    /// Hidden states fed to the neck, as `out_indices` (0 = embeddings, i = after block i).
    pub out_indices: Vec<usize>,
    /// Reassemble widths, one per tapped layer.
    pub neck_hidden_sizes: Vec<usize>,
    /// Reassemble resize factors (4, 2, 1, 0.5).
    pub reassemble_factors: Vec<f32>,
    /// Fusion width F.
    pub fusion_hidden: usize,
    /// Width of the head's last hidden conv (32).
    pub head_hidden: usize,
    /// Relative or metric head.
    pub kind: DepthKind,
}

impl DepthConfig {
    /// A published configuration.
    pub fn preset(size: EncoderSize, version: Version, kind: DepthKind) -> Self {
        let (hidden, layers, heads, neck, fusion) = match size {
            EncoderSize::Small => (384, 12, 6, vec![48, 96, 192, 384], 64),
            EncoderSize::Base => (768, 12, 12, vec![96, 192, 384, 768], 128),
            EncoderSize::Large => (1024, 24, 16, vec![256, 512, 1024, 1024], 256),
        };
        let out_indices = match (version, size) {
            (Version::V1, EncoderSize::Large) => vec![21, 22, 23, 24],
            (Version::V1, _) => vec![9, 10, 11, 12],
            (Version::V2, EncoderSize::Large) => vec![5, 12, 18, 24],
            (Version::V2, _) => vec![3, 6, 9, 12],
        };
        Self {
            hidden,
            layers,
            heads,
            mlp_hidden: 4 * hidden,
            patch: 14,
            eps: 1e-6,
            out_indices,
            neck_hidden_sizes: neck,
            reassemble_factors: vec![4.0, 2.0, 1.0, 0.5],
            fusion_hidden: fusion,
            head_hidden: 32,
            kind,
        }
    }

    /// Parses a Hugging Face `DepthAnythingConfig` `config.json`.
    pub fn from_hf_json(text: &str, path: &Path) -> Result<Self, DepthError> {
        let bad = |msg: String| DepthError::Config {
            path: path.to_path_buf(),
            msg,
        };
        let root: Value = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        if let Some(t) = root.get("model_type").and_then(Value::as_str) {
            if t != "depth_anything" {
                return Err(bad(format!(
                    "model_type is '{t}', expected 'depth_anything'"
                )));
            }
        }
        let bb = root
            .get("backbone_config")
            .ok_or_else(|| bad("no backbone_config".into()))?;
        let get = |v: &Value, key: &str, default: Option<f64>| -> Result<f64, DepthError> {
            match v.get(key) {
                Some(x) => x
                    .as_f64()
                    .ok_or_else(|| bad(format!("'{key}' is not a number: {x}"))),
                None => default.ok_or_else(|| bad(format!("missing '{key}'"))),
            }
        };
        let list = |v: &Value, key: &str| -> Result<Vec<f64>, DepthError> {
            v.get(key)
                .and_then(Value::as_array)
                .ok_or_else(|| bad(format!("missing list '{key}'")))?
                .iter()
                .map(|x| {
                    x.as_f64()
                        .ok_or_else(|| bad(format!("'{key}' holds a non-number: {x}")))
                })
                .collect()
        };
        if bb.get("use_swiglu_ffn").and_then(Value::as_bool) == Some(true) {
            return Err(bad("SwiGLU encoders (ViT-g) are not supported".into()));
        }
        let hidden = get(bb, "hidden_size", Some(768.0))? as usize;
        let kind = match root
            .get("depth_estimation_type")
            .and_then(Value::as_str)
            .unwrap_or("relative")
        {
            "relative" => DepthKind::Relative,
            "metric" => DepthKind::Metric {
                max_depth: get(&root, "max_depth", Some(1.0))? as f32,
            },
            other => return Err(bad(format!("unknown depth_estimation_type '{other}'"))),
        };
        let to_usize = |v: Vec<f64>| v.into_iter().map(|x| x as usize).collect::<Vec<_>>();
        let config = Self {
            hidden,
            layers: get(bb, "num_hidden_layers", Some(12.0))? as usize,
            heads: get(bb, "num_attention_heads", Some(12.0))? as usize,
            mlp_hidden: (hidden as f64 * get(bb, "mlp_ratio", Some(4.0))?) as usize,
            patch: get(&root, "patch_size", Some(14.0))? as usize,
            eps: get(bb, "layer_norm_eps", Some(1e-6))? as f32,
            out_indices: to_usize(list(bb, "out_indices")?),
            neck_hidden_sizes: to_usize(list(&root, "neck_hidden_sizes")?),
            reassemble_factors: list(&root, "reassemble_factors")?
                .into_iter()
                .map(|x| x as f32)
                .collect(),
            fusion_hidden: get(&root, "fusion_hidden_size", Some(256.0))? as usize,
            head_hidden: get(&root, "head_hidden_size", Some(32.0))? as usize,
            kind,
        };
        if get(&root, "head_in_index", Some(-1.0))? != -1.0 {
            return Err(bad("only head_in_index = -1 is supported".into()));
        }
        if let Some(false) = bb.get("apply_layernorm").and_then(Value::as_bool) {
            return Err(bad("apply_layernorm = false is not supported".into()));
        }
        config.check_consistent().map_err(bad)?;
        Ok(config)
    }

    /// Reads [`DepthConfig::from_hf_json`] from a file.
    pub fn read_hf_json(path: impl AsRef<Path>) -> Result<Self, DepthError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|error| DepthError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_hf_json(&text, path)
    }

    fn check_consistent(&self) -> Result<(), String> {
        let stages = self.neck_hidden_sizes.len();
        if stages == 0
            || stages != self.reassemble_factors.len()
            || stages != self.out_indices.len()
        {
            return Err(format!(
                "{} neck widths, {} reassemble factors and {} tapped layers must agree",
                stages,
                self.reassemble_factors.len(),
                self.out_indices.len()
            ));
        }
        if let Some(&i) = self.out_indices.iter().find(|&&i| i > self.layers) {
            return Err(format!("tapped layer {i} beyond {} blocks", self.layers));
        }
        if let Some(f) = self
            .reassemble_factors
            .iter()
            .find(|&&f| !matches!(f, 4.0 | 2.0 | 1.0 | 0.5))
        {
            return Err(format!("reassemble factor {f} (supported: 4, 2, 1, 0.5)"));
        }
        if self.heads == 0 || self.hidden % self.heads != 0 {
            return Err(format!(
                "{} heads do not divide width {}",
                self.heads, self.hidden
            ));
        }
        Ok(())
    }

    /// Infers the architecture from the tensor shapes; the tapped layers
    /// (V1 or V2) and the head type cannot be seen in the shapes and are given.
    pub fn infer(weights: &Weights, version: Version, kind: DepthKind) -> Result<Self, DepthError> {
        let naming = Naming::detect(weights)?;
        let shape = |name: String| {
            weights.shape_of(&name).ok_or_else(|| DepthError::Config {
                path: weights.path().to_path_buf(),
                msg: format!("cannot infer the model: no tensor '{name}'"),
            })
        };
        let patch = shape(naming.patch_weight())?;
        let hidden = patch[0];
        let size = match hidden {
            384 => EncoderSize::Small,
            768 => EncoderSize::Base,
            1024 => EncoderSize::Large,
            other => {
                return Err(DepthError::Config {
                    path: weights.path().to_path_buf(),
                    msg: format!("encoder width {other} is not a published Depth-Anything size; pass a config.json"),
                })
            }
        };
        Ok(Self::preset(size, version, kind))
    }

    /// The checkpoint's tensors, with Hugging Face names and shapes, in file order.
    /// Every tensor of a checkpoint of this config in `naming`, name and
    /// shape, where the position embedding has `pos_tokens` rows (1370 for
    /// the published models).
    pub fn tensors(&self, naming: Naming, pos_tokens: usize) -> Vec<(String, Vec<usize>)> {
        let c = self;
        let (d, m, f) = (c.hidden, c.mlp_hidden, c.fusion_hidden);
        let mut out: Vec<(String, Vec<usize>)> = vec![
            (naming.cls(), vec![1, 1, d]),
            (naming.mask(), vec![1, d]),
            (naming.pos(), vec![1, pos_tokens, d]),
            (naming.patch_weight(), vec![d, 3, c.patch, c.patch]),
            (naming.patch_bias(), vec![d]),
        ];
        let wb = |out: &mut Vec<(String, Vec<usize>)>, prefix: String, w: Vec<usize>| {
            let bias = vec![w[0]];
            out.push((format!("{prefix}.weight"), w));
            out.push((format!("{prefix}.bias"), bias));
        };
        for i in 0..c.layers {
            wb(&mut out, naming.block(i, BlockTensor::Norm1), vec![d]);
            let qkv = naming.qkv(i);
            let rows = if qkv.len() == 1 { 3 * d } else { d };
            for p in qkv {
                wb(&mut out, p, vec![rows, d]);
            }
            wb(&mut out, naming.block(i, BlockTensor::Out), vec![d, d]);
            out.push((naming.layer_scale(i, 1), vec![d]));
            wb(&mut out, naming.block(i, BlockTensor::Norm2), vec![d]);
            wb(&mut out, naming.block(i, BlockTensor::Fc1), vec![m, d]);
            wb(&mut out, naming.block(i, BlockTensor::Fc2), vec![d, m]);
            out.push((naming.layer_scale(i, 2), vec![d]));
        }
        wb(&mut out, naming.final_norm(), vec![d]);
        let stages = c.neck_hidden_sizes.len();
        for (i, (&ci, &factor)) in c
            .neck_hidden_sizes
            .iter()
            .zip(&c.reassemble_factors)
            .enumerate()
        {
            wb(&mut out, naming.project(i), vec![ci, d, 1, 1]);
            if factor > 1.0 {
                let k = factor as usize;
                wb(&mut out, naming.resize(i), vec![ci, ci, k, k]);
            } else if factor < 1.0 {
                wb(&mut out, naming.resize(i), vec![ci, ci, 3, 3]);
            }
            out.push((naming.neck_conv(i), vec![f, ci, 3, 3]));
        }
        for j in 0..stages {
            wb(
                &mut out,
                naming.fusion_projection(j, stages),
                vec![f, f, 1, 1],
            );
            for unit in 1..=2 {
                for conv in 1..=2 {
                    wb(
                        &mut out,
                        naming.fusion_conv(j, stages, unit, conv),
                        vec![f, f, 3, 3],
                    );
                }
            }
        }
        wb(&mut out, naming.head(1), vec![f / 2, f, 3, 3]);
        wb(&mut out, naming.head(2), vec![c.head_hidden, f / 2, 3, 3]);
        wb(&mut out, naming.head(3), vec![1, c.head_hidden, 1, 1]);
        out
    }
}
