//! The two tensor namings Depth-Anything checkpoints come with.
//!
//! * Hugging Face `*-hf` repositories (`model.safetensors`): DINOv2 as
//!   `backbone.encoder.layer.N.attention.attention.query …`, DPT as
//!   `neck.*` / `head.*` (the on-disk names of transformers 4.x; 5.x keeps
//!   them on disk and renames in memory only).
//! * The original repositories (`depth_anything_v2_vits.pth`, converted with
//!   `tools/convert_depth_anything.py`): `pretrained.blocks.N.attn.qkv` (one
//!   fused Q|K|V linear), `depth_head.scratch.refinenetK` with K = 4 for the
//!   deepest fusion stage.

use super::DepthError;
use crate::gpu::Weights;

/// Which naming a checkpoint uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Naming {
    /// Hugging Face transformers.
    HuggingFace,
    /// The original DepthAnything / Depth-Anything-V2 code.
    Original,
}

/// A tensor of one transformer block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockTensor {
    /// Pre-attention LayerNorm.
    Norm1,
    /// Pre-MLP LayerNorm.
    Norm2,
    /// Attention output projection.
    Out,
    /// MLP expansion.
    Fc1,
    /// MLP contraction.
    Fc2,
}

impl Naming {
    /// Tells the naming from the file's tensor names.
    pub fn detect(weights: &Weights) -> Result<Self, DepthError> {
        if weights.contains("backbone.embeddings.cls_token") {
            Ok(Naming::HuggingFace)
        } else if weights.contains("pretrained.cls_token") {
            Ok(Naming::Original)
        } else {
            Err(DepthError::Config {
                path: weights.path().to_path_buf(),
                msg: "not a Depth-Anything checkpoint: neither 'backbone.embeddings.cls_token' \
                      (Hugging Face) nor 'pretrained.cls_token' (original) is present"
                    .into(),
            })
        }
    }

    /// CLS token `[1, 1, D]`.
    pub fn cls(&self) -> String {
        self.embed("cls_token", "cls_token")
    }

    /// Mask token `[1, D]` (training only, listed for completeness).
    pub fn mask(&self) -> String {
        self.embed("mask_token", "mask_token")
    }

    /// Position embeddings `[1, 1 + G², D]`.
    pub fn pos(&self) -> String {
        self.embed("position_embeddings", "pos_embed")
    }

    /// Patch embedding conv weight `[D, 3, 14, 14]`.
    pub fn patch_weight(&self) -> String {
        self.embed(
            "patch_embeddings.projection.weight",
            "patch_embed.proj.weight",
        )
    }

    /// Patch embedding bias `[D]`.
    pub fn patch_bias(&self) -> String {
        self.embed("patch_embeddings.projection.bias", "patch_embed.proj.bias")
    }

    pub(super) fn embed(&self, hf: &str, original: &str) -> String {
        match self {
            Naming::HuggingFace => format!("backbone.embeddings.{hf}"),
            Naming::Original => format!("pretrained.{original}"),
        }
    }

    /// Block `i` (0-based) tensor prefix, e.g. `backbone.encoder.layer.3.mlp.fc1`.
    pub fn block(&self, i: usize, t: BlockTensor) -> String {
        let leaf = match (self, t) {
            (_, BlockTensor::Norm1) => "norm1",
            (_, BlockTensor::Norm2) => "norm2",
            (_, BlockTensor::Fc1) => "mlp.fc1",
            (_, BlockTensor::Fc2) => "mlp.fc2",
            (Naming::HuggingFace, BlockTensor::Out) => "attention.output.dense",
            (Naming::Original, BlockTensor::Out) => "attn.proj",
        };
        format!("{}.{leaf}", self.block_prefix(i))
    }

    /// Block `i`'s layer scale `n` (1: attention, 2: MLP).
    pub fn layer_scale(&self, i: usize, n: usize) -> String {
        match self {
            Naming::HuggingFace => format!("{}.layer_scale{n}.lambda1", self.block_prefix(i)),
            Naming::Original => format!("{}.ls{n}.gamma", self.block_prefix(i)),
        }
    }

    /// Block `i`'s Q, K, V projections: three prefixes (HF) or one fused (original).
    pub fn qkv(&self, i: usize) -> Vec<String> {
        let p = self.block_prefix(i);
        match self {
            Naming::HuggingFace => ["query", "key", "value"]
                .iter()
                .map(|n| format!("{p}.attention.attention.{n}"))
                .collect(),
            Naming::Original => vec![format!("{p}.attn.qkv")],
        }
    }

    pub(super) fn block_prefix(&self, i: usize) -> String {
        match self {
            Naming::HuggingFace => format!("backbone.encoder.layer.{i}"),
            Naming::Original => format!("pretrained.blocks.{i}"),
        }
    }

    /// The encoder's final LayerNorm prefix.
    pub fn final_norm(&self) -> String {
        match self {
            Naming::HuggingFace => "backbone.layernorm".into(),
            Naming::Original => "pretrained.norm".into(),
        }
    }

    /// Reassemble stage `i`: its 1x1 projection prefix.
    pub fn project(&self, i: usize) -> String {
        match self {
            Naming::HuggingFace => format!("neck.reassemble_stage.layers.{i}.projection"),
            Naming::Original => format!("depth_head.projects.{i}"),
        }
    }

    /// Reassemble stage `i`: its resize (transposed or strided conv) prefix.
    pub fn resize(&self, i: usize) -> String {
        match self {
            Naming::HuggingFace => format!("neck.reassemble_stage.layers.{i}.resize"),
            Naming::Original => format!("depth_head.resize_layers.{i}"),
        }
    }

    /// The 3x3 conv taking reassemble stage `i` to the fusion width (no bias).
    pub fn neck_conv(&self, i: usize) -> String {
        match self {
            Naming::HuggingFace => format!("neck.convs.{i}.weight"),
            Naming::Original => format!("depth_head.scratch.layer{}_rn.weight", i + 1),
        }
    }

    /// Fusion stage `j` (0 = deepest) of `stages`: its output projection prefix.
    pub fn fusion_projection(&self, j: usize, stages: usize) -> String {
        match self {
            Naming::HuggingFace => format!("neck.fusion_stage.layers.{j}.projection"),
            Naming::Original => format!("{}.out_conv", self.refinenet(j, stages)),
        }
    }

    /// Fusion stage `j`, residual unit `unit` (1, 2), conv `conv` (1, 2) prefix.
    pub fn fusion_conv(&self, j: usize, stages: usize, unit: usize, conv: usize) -> String {
        match self {
            Naming::HuggingFace => {
                format!("neck.fusion_stage.layers.{j}.residual_layer{unit}.convolution{conv}")
            }
            Naming::Original => {
                format!("{}.resConfUnit{unit}.conv{conv}", self.refinenet(j, stages))
            }
        }
    }

    pub(super) fn refinenet(&self, j: usize, stages: usize) -> String {
        format!("depth_head.scratch.refinenet{}", stages - j)
    }

    /// Head conv `n` (1, 2, 3) prefix.
    pub fn head(&self, n: usize) -> String {
        match (self, n) {
            (Naming::HuggingFace, n) => format!("head.conv{n}"),
            (Naming::Original, 1) => "depth_head.scratch.output_conv1".into(),
            (Naming::Original, 2) => "depth_head.scratch.output_conv2.0".into(),
            (Naming::Original, _) => "depth_head.scratch.output_conv2.2".into(),
        }
    }
}
