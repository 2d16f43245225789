//! Depth-Anything against transformers' `DepthAnythingForDepthEstimation`
//! (fixtures from tools/depth_anything_fixtures.py, transformers 4.57.6).
//!
//! Each case's checkpoint is regenerated here from the shared seeded
//! generator, with the official names and shapes, and loaded through the
//! real loader; the fixture holds the reference's inputs and outputs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use image::RgbImage;
use splatting_tapir::depth::model::PosInterpolation;
use splatting_tapir::depth::{
    DepthConfig, DepthError, DepthKind, DepthModel, EncoderSize, Naming, Preprocess, SizeRule,
    Version,
};
use splatting_tapir::gpu::synthetic;
use splatting_tapir::gpu::{WeightError, Weights};
use splatting_tapir::ops::{HostTensor, Resize};
use splatting_tapir::Tensor;

use crate::common::{assert_close, ctx, max_diff};

/// The seed of tools/depth_anything_fixtures.py.
const SEED: u64 = 20241214;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/depth")
        .join(name)
}

fn read(weights: &Weights, name: &str) -> HostTensor {
    let shape = weights
        .shape_of(name)
        .unwrap_or_else(|| panic!("fixture has no '{name}'"));
    HostTensor::new(&shape, weights.host(name, &shape).unwrap())
}

fn gpu(t: &Tensor) -> HostTensor {
    HostTensor::from_gpu(ctx(), t).unwrap()
}

/// (config, official tensor list as transformers reports it).
fn case(name: &str) -> (DepthConfig, Vec<(String, Vec<usize>)>) {
    let config = DepthConfig::read_hf_json(fixture(&format!("{name}.config.json"))).unwrap();
    let text = std::fs::read_to_string(fixture(&format!("{name}.tensors.json"))).unwrap();
    let list: Vec<(String, Vec<usize>)> = serde_json::from_str(&text).unwrap();
    (config, list)
}

/// The tiny metric case's checkpoint (official names, seeded values) as
/// `dir/model.safetensors` with its `config.json` beside it, as in a Hugging
/// Face repository; returns the weights' path.
pub(crate) fn tiny_metric_checkpoint(dir: &Path) -> PathBuf {
    let name = "tiny_v2_metric_56x84";
    let (_, list) = case(name);
    let weights = dir.join("model.safetensors");
    synthetic::write_checkpoint(&weights, &list, SEED).unwrap();
    std::fs::copy(
        fixture(&format!("{name}.config.json")),
        dir.join("config.json"),
    )
    .unwrap();
    weights
}

fn sorted(mut v: Vec<(String, Vec<usize>)>) -> Vec<(String, Vec<usize>)> {
    v.sort();
    v
}

/// Writes the case's checkpoint into `dir` and loads it.
fn model(name: &str, dir: &Path) -> (DepthModel, PathBuf) {
    let (config, list) = case(name);
    let path = dir.join(format!("{name}.safetensors"));
    synthetic::write_checkpoint(&path, &list, SEED).unwrap();
    let weights = Weights::open(&path).unwrap();
    (
        DepthModel::load(ctx(), &weights, config, None).unwrap(),
        path,
    )
}

const TINY: [&str; 4] = [
    "tiny_v2_relative_70x70",
    "tiny_v1_metric_98x126",
    "tiny_v2_metric_56x84",
    "tiny_v1_relative_84x84",
];

#[test]
fn tensor_names_and_shapes_are_the_official_ones() {
    for name in TINY.iter().chain(&["small_v2_518x518"]) {
        let (config, list) = case(name);
        let pos = list
            .iter()
            .find(|(n, _)| n == "backbone.embeddings.position_embeddings")
            .unwrap()
            .1[1];
        assert_eq!(
            sorted(config.tensors(Naming::HuggingFace, pos)),
            sorted(list),
            "{name}"
        );
    }
    let (config, _) = case("small_v2_518x518");
    let preset = DepthConfig::preset(
        splatting_tapir::depth::EncoderSize::Small,
        splatting_tapir::depth::Version::V2,
        splatting_tapir::depth::DepthKind::Relative,
    );
    assert_eq!(config, preset, "config.json of V2-Small equals the preset");
    let total: usize = preset
        .tensors(Naming::HuggingFace, 1370)
        .iter()
        .map(|(_, s)| s.iter().product::<usize>())
        .sum();
    assert_eq!(total, 24_785_089, "Depth-Anything-V2-Small parameter count");
}

#[test]
fn tiny_models_match_transformers_stage_by_stage() {
    let dir = tempfile::tempdir().unwrap();
    for name in TINY {
        let (m, _) = model(name, dir.path());
        let fx = Weights::open(fixture(&format!("{name}.safetensors"))).unwrap();
        let pixels = read(&fx, "pixel_values").to_gpu(ctx()).unwrap();
        let s = m.forward_stages(ctx(), &pixels).unwrap();
        let tol = 1e-4;
        assert_close(
            &gpu(&s.embeddings),
            &read(&fx, "embeddings"),
            tol,
            &format!("{name} embeddings"),
        );
        for (i, f) in s.features.iter().enumerate() {
            let what = format!("{name} feature_maps.{i}");
            assert_close(
                &gpu(f),
                &read(&fx, &format!("feature_maps.{i}")),
                tol,
                &what,
            );
        }
        for (i, r) in s.reassembled.iter().enumerate() {
            let what = format!("{name} reassemble.{i}");
            assert_close(&gpu(r), &read(&fx, &format!("reassemble.{i}")), tol, &what);
        }
        for (i, f) in s.fused.iter().enumerate() {
            let what = format!("{name} fusion.{i}");
            assert_close(&gpu(f), &read(&fx, &format!("fusion.{i}")), tol, &what);
        }
        let want = read(&fx, "depth");
        assert_close(&gpu(&s.depth), &want, tol, &format!("{name} depth"));
        // transformers' post_process_depth_estimation (bicubic to a target size).
        let post = read(&fx, "post_depth");
        let (_, h, w) = (post.shape[0], post.shape[1], post.shape[2]);
        let d = s
            .depth
            .reshape(&[1, 1, want.shape[1], want.shape[2]])
            .unwrap();
        let got = gpu(&Resize::bicubic((h, w)).forward(ctx(), &d).unwrap());
        assert_close(
            &HostTensor::new(&[1, h, w], got.data),
            &post,
            tol,
            &format!("{name} post-processed"),
        );
    }
}

#[test]
fn non_square_inputs_need_the_transformers_position_interpolation() {
    // The original code's scale_factor interpolation gives another function on
    // inputs that are not 518x518-like: the option must matter, and the
    // default for Hugging Face checkpoints must be transformers' rule.
    let dir = tempfile::tempdir().unwrap();
    let name = "tiny_v1_metric_98x126";
    let (config, list) = case(name);
    let path = dir.path().join("m.safetensors");
    synthetic::write_checkpoint(&path, &list, SEED).unwrap();
    let weights = Weights::open(&path).unwrap();
    let original =
        DepthModel::load(ctx(), &weights, config, Some(PosInterpolation::ScaleFactor)).unwrap();
    let fx = Weights::open(fixture(&format!("{name}.safetensors"))).unwrap();
    let pixels = read(&fx, "pixel_values").to_gpu(ctx()).unwrap();
    let got = gpu(&original.forward_stages(ctx(), &pixels).unwrap().embeddings);
    let want = read(&fx, "embeddings");
    let diff = max_diff(&got.data, &want.data);
    assert!(
        diff > 1e-2,
        "scale_factor interpolation should differ, max diff {diff}"
    );
}

/// The Hugging Face checkpoint renamed to the original repositories' names
/// (names as in Depth-Anything-V2's dpt.py / dinov2.py), Q|K|V fused.
fn to_original(list: &[(String, Vec<usize>)], stages: usize) -> Vec<(String, String)> {
    let mut map = Vec::new();
    for (name, _) in list {
        let n = name
            .replace(
                "backbone.embeddings.position_embeddings",
                "pretrained.pos_embed",
            )
            .replace(
                "backbone.embeddings.patch_embeddings.projection",
                "pretrained.patch_embed.proj",
            )
            .replace("backbone.embeddings.", "pretrained.")
            .replace("backbone.encoder.layer.", "pretrained.blocks.")
            .replace("attention.output.dense", "attn.proj")
            .replace("layer_scale1.lambda1", "ls1.gamma")
            .replace("layer_scale2.lambda1", "ls2.gamma")
            .replace("backbone.layernorm", "pretrained.norm")
            .replace("neck.reassemble_stage.layers.", "R.")
            .replace("neck.convs.", "C.")
            .replace("head.conv1", "depth_head.scratch.output_conv1")
            .replace("head.conv2", "depth_head.scratch.output_conv2.0")
            .replace("head.conv3", "depth_head.scratch.output_conv2.2");
        let n = if let Some(rest) = n.strip_prefix("R.") {
            let (i, leaf) = rest.split_once('.').unwrap();
            match leaf.split_once('.').unwrap() {
                ("projection", t) => format!("depth_head.projects.{i}.{t}"),
                (_, t) => format!("depth_head.resize_layers.{i}.{t}"),
            }
        } else if let Some(rest) = n.strip_prefix("C.") {
            let (i, _) = rest.split_once('.').unwrap();
            format!(
                "depth_head.scratch.layer{}_rn.weight",
                i.parse::<usize>().unwrap() + 1
            )
        } else if let Some(rest) = n.strip_prefix("neck.fusion_stage.layers.") {
            let (j, leaf) = rest.split_once('.').unwrap();
            let k = stages - j.parse::<usize>().unwrap();
            let leaf = leaf
                .replace("projection", "out_conv")
                .replace("residual_layer", "resConfUnit")
                .replace("convolution", "conv");
            format!("depth_head.scratch.refinenet{k}.{leaf}")
        } else {
            n
        };
        map.push((name.clone(), n));
    }
    map
}

/// (name, shape, values) of one of the q, k, v tensors of a block.
type Part = (String, Vec<usize>, Vec<f32>);

#[test]
fn original_checkpoint_names_give_the_same_model() {
    let dir = tempfile::tempdir().unwrap();
    let name = "tiny_v2_metric_56x84";
    let (config, list) = case(name);
    let stages = config.neck_hidden_sizes.len();
    let mut tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)> = BTreeMap::new();
    let mut qkv: BTreeMap<String, Vec<Part>> = BTreeMap::new();
    for ((hf, shape), (_, orig)) in list.iter().zip(to_original(&list, stages)) {
        let n = shape.iter().product();
        let values = synthetic::Init::standard(hf, shape).values(hf, SEED, n);
        if let Some(pos) = orig.find(".attention.attention.") {
            let leaf = orig.rsplit('.').next().unwrap();
            let key = format!("{}.attn.qkv.{leaf}", &orig[..pos]);
            qkv.entry(key)
                .or_default()
                .push((orig.clone(), shape.clone(), values));
        } else {
            tensors.insert(orig, (shape.clone(), values));
        }
    }
    for (key, mut parts) in qkv {
        // Fused order is q, k, v.
        let rank = |n: &str| {
            ["query", "key", "value"]
                .iter()
                .position(|p| n.contains(&format!(".{p}.")))
                .unwrap()
        };
        parts.sort_by_key(|(n, _, _)| rank(n));
        let mut shape = parts[0].1.clone();
        shape[0] *= 3;
        let data = parts.into_iter().flat_map(|(_, _, v)| v).collect();
        tensors.insert(key, (shape, data));
    }
    // Spot checks of names read in the original code.
    for n in [
        "pretrained.blocks.0.attn.qkv.weight",
        "pretrained.blocks.5.ls2.gamma",
        "depth_head.scratch.refinenet4.resConfUnit1.conv1.weight",
        "depth_head.scratch.refinenet1.out_conv.bias",
        "depth_head.resize_layers.3.weight",
        "depth_head.scratch.layer4_rn.weight",
        "depth_head.scratch.output_conv2.2.bias",
    ] {
        assert!(tensors.contains_key(n), "{n}");
    }
    let path = dir.path().join("original.safetensors");
    synthetic::write_f32(&path, &tensors).unwrap();
    let weights = Weights::open(&path).unwrap();
    assert_eq!(Naming::detect(&weights).unwrap(), Naming::Original);
    let m = DepthModel::load(ctx(), &weights, config, Some(PosInterpolation::Size)).unwrap();
    let fx = Weights::open(fixture(&format!("{name}.safetensors"))).unwrap();
    let pixels = read(&fx, "pixel_values").to_gpu(ctx()).unwrap();
    let got = gpu(&m.forward(ctx(), &pixels).unwrap());
    assert_close(&got, &read(&fx, "depth"), 1e-4, "original naming");
}

#[test]
fn loader_errors_name_the_tensor_and_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let name = "tiny_v2_relative_70x70";
    let (config, list) = case(name);
    let load = |list: &[(String, Vec<usize>)], file: &str| -> DepthError {
        let path = dir.path().join(file);
        synthetic::write_checkpoint(&path, list, SEED).unwrap();
        match Weights::open(&path) {
            Err(e) => e.into(),
            Ok(w) => DepthModel::load(ctx(), &w, config.clone(), None)
                .err()
                .expect("load must fail"),
        }
    };
    // A renamed tensor.
    let target = "backbone.encoder.layer.3.mlp.fc1.weight";
    let renamed: Vec<_> = list
        .iter()
        .map(|(n, s)| {
            let n = if n == target {
                n.replace("fc1", "fc_1")
            } else {
                n.clone()
            };
            (n, s.clone())
        })
        .collect();
    let e = load(&renamed, "renamed.safetensors");
    let msg = e.to_string();
    assert!(
        matches!(e, DepthError::Weights(WeightError::Missing { .. })),
        "{msg}"
    );
    assert!(msg.contains(target) && msg.contains("[128, 32]"), "{msg}");
    // A wrong shape.
    let conv = "neck.convs.2.weight";
    let reshaped: Vec<_> = list
        .iter()
        .map(|(n, s)| {
            (
                n.clone(),
                if n == conv {
                    vec![16, 32, 1, 1]
                } else {
                    s.clone()
                },
            )
        })
        .collect();
    let msg = load(&reshaped, "shape.safetensors").to_string();
    assert!(
        msg.contains(conv) && msg.contains("[16, 32, 1, 1]") && msg.contains("[16, 32, 3, 3]"),
        "{msg}"
    );
    // A truncated file.
    let path = dir.path().join("full.safetensors");
    synthetic::write_checkpoint(&path, &list, SEED).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 1000]).unwrap();
    let e = Weights::open(&cut).err().expect("truncated");
    let msg = e.to_string();
    assert!(
        matches!(e, WeightError::Truncated { .. }) && msg.contains("truncated"),
        "{msg}"
    );
    // A config that does not describe the file (more blocks in the file).
    let fewer = DepthConfig {
        layers: 5,
        out_indices: vec![2, 3, 4, 5],
        ..config.clone()
    };
    let w = Weights::open(&path).unwrap();
    let msg = DepthModel::load(ctx(), &w, fewer, None)
        .err()
        .unwrap()
        .to_string();
    assert!(msg.contains("backbone.encoder.layer.5"), "{msg}");
}

#[test]
fn preprocessing_matches_the_dpt_image_processor() {
    let fx = Weights::open(fixture("preprocess.safetensors")).unwrap();
    for i in 0..3 {
        let img = read(&fx, &format!("image.{i}"));
        let (h, w) = (img.shape[0], img.shape[1]);
        let rgb = RgbImage::from_raw(
            w as u32,
            h as u32,
            img.data.iter().map(|&v| v as u8).collect(),
        )
        .unwrap();
        let target = read(&fx, &format!("target.{i}")).data[0] as usize;
        let pre = Preprocess {
            rule: SizeRule::HuggingFace,
            target,
        };
        let (pixels, (oh, ow)) = pre.pixels(&rgb);
        let want = read(&fx, &format!("pixel_values.{i}"));
        assert_eq!(want.shape, [1, 3, oh, ow], "image {i}: size rule");
        // Bit-exact resampling leaves only float rounding of the normalisation.
        assert_close(
            &HostTensor::new(&[1, 3, oh, ow], pixels),
            &want,
            1e-6,
            &format!("image {i}"),
        );
    }
    // 640x480 goes to 518x686 under both rules (the published examples).
    for rule in [SizeRule::HuggingFace, SizeRule::LowerBound] {
        let p = Preprocess { rule, target: 518 };
        assert_eq!(p.input_size((480, 640)), (518, 686), "{rule:?}");
    }
    assert_eq!(
        Preprocess {
            rule: SizeRule::LowerBound,
            target: 518
        }
        .input_size((1080, 1920)),
        (518, 924)
    );
}

/// The full Depth-Anything-V2-Small (24.8 M parameters) against transformers.
fn small(name: &str, (h, w): (usize, usize)) {
    let dir = tempfile::tempdir().unwrap();
    let (m, _) = model(name, dir.path());
    let fx = Weights::open(fixture(&format!("{name}.safetensors"))).unwrap();
    let values: Vec<f32> = synthetic::uniform("pixel_values", SEED, 3 * h * w)
        .into_iter()
        .map(|u| 2.0 * u)
        .collect();
    let pixels = Tensor::from_slice(ctx(), &values, &[1, 3, h, w]).unwrap();
    let s = m.forward_stages(ctx(), &pixels).unwrap();
    let head = |t: &Tensor| {
        let t = splatting_tapir::ops::narrow(ctx(), t, 1, 0, 8).unwrap();
        gpu(&t)
    };
    let sub4 = |t: &Tensor, channels: usize| {
        let x = gpu(t);
        let (c, hh, ww) = (x.shape[1], x.shape[2], x.shape[3]);
        let (sh, sw) = (hh.div_ceil(4), ww.div_ceil(4));
        let mut data = Vec::new();
        for ch in 0..channels.min(c) {
            for y in (0..hh).step_by(4) {
                for xx in (0..ww).step_by(4) {
                    data.push(x.data[(ch * hh + y) * ww + xx]);
                }
            }
        }
        HostTensor::new(&[1, channels.min(c), sh, sw], data)
    };
    let tol = 1e-4;
    assert_close(
        &head(&s.embeddings),
        &read(&fx, "embeddings_head"),
        tol,
        "embeddings",
    );
    for (i, f) in s.features.iter().enumerate() {
        let want = read(&fx, &format!("feature_maps.{i}_head"));
        assert_close(&head(f), &want, tol, &format!("{name} feature_maps.{i}"));
    }
    for (i, r) in s.reassembled.iter().enumerate() {
        let want = read(&fx, &format!("reassemble.{i}_sub4"));
        assert_close(&sub4(r, 4), &want, tol, &format!("{name} reassemble.{i}"));
    }
    for (i, f) in s.fused.iter().enumerate() {
        let want = read(&fx, &format!("fusion.{i}_sub4"));
        assert_close(&sub4(f, 4), &want, tol, &format!("{name} fusion.{i}"));
    }
    let d = s.depth.reshape(&[1, 1, h, w]).unwrap();
    let got = sub4(&d, 1);
    let want = read(&fx, "depth_sub4");
    // The criterion: max abs error <= 1e-3 x max |reference|.
    assert_close(
        &HostTensor::new(&want.shape, got.data),
        &want,
        1e-3,
        &format!("{name} depth"),
    );
}

#[test]
fn small_v2_518x518_matches_transformers() {
    small("small_v2_518x518", (518, 518));
}

#[test]
fn small_v2_518x686_matches_transformers() {
    small("small_v2_518x686", (518, 686));
}

#[test]
fn depth_command_writes_three_outputs_per_frame() {
    let dir = tempfile::tempdir().unwrap();
    let weights = tiny_metric_checkpoint(dir.path());
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for (i, stem) in ["frame_2", "frame_10", "frame_1"].iter().enumerate() {
        let img = RgbImage::from_fn(60, 45, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, (40 * i) as u8])
        });
        img.save(frames.join(format!("{stem}.png"))).unwrap();
    }
    let out = dir.path().join("out");
    let run = |input: &Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args(["depth", "--weights"])
            .arg(&weights)
            .arg("--size")
            .arg("56")
            .arg(input)
            .arg("--out")
            .arg(&out)
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .output()
            .unwrap()
    };
    let r = run(&frames);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for stem in ["frame_1", "frame_2", "frame_10"] {
        let bytes = std::fs::read(out.join(format!("{stem}.npy"))).unwrap();
        let (shape, data) = splatting_tapir::npy::decode_f32(&bytes).unwrap();
        assert_eq!(shape, [45, 60], "{stem}.npy is H x W at the frame's size");
        assert!(
            data.iter().all(|d| (0.0..=20.5).contains(d)),
            "metric depth within max_depth"
        );
        let png = image::open(out.join(format!("{stem}.png"))).unwrap();
        assert!(
            matches!(png, image::DynamicImage::ImageLuma16(_)),
            "16-bit PNG"
        );
        let mm = png.to_luma16();
        let (x, y) = (17, 23);
        let want = (data[y * 60 + x] * 1000.0).round() as u16;
        assert_eq!(mm.get_pixel(x as u32, y as u32)[0], want, "millimetres");
        let preview = image::open(out.join(format!("{stem}.preview.png"))).unwrap();
        assert_eq!((preview.width(), preview.height()), (60, 45));
    }
    // Issue 18: each written map is the library's output for its frame
    // (the same checkpoint and size through `DepthEstimator`), and the
    // frames' maps differ from one another.
    let mut estimator = splatting_tapir::depth::DepthEstimator::load(
        ctx(),
        &weights,
        splatting_tapir::depth::ConfigSource::HfJson(&dir.path().join("config.json")),
    )
    .unwrap();
    estimator.preprocess = Preprocess {
        target: 56,
        ..estimator.preprocess
    };
    let mut maps = Vec::new();
    for stem in ["frame_1", "frame_2", "frame_10"] {
        let bytes = std::fs::read(out.join(format!("{stem}.npy"))).unwrap();
        let (_, written) = splatting_tapir::npy::decode_f32(&bytes).unwrap();
        let frame = image::open(frames.join(format!("{stem}.png")))
            .unwrap()
            .to_rgb8();
        let want = estimator
            .infer(ctx(), &estimator.preprocess.prepare(&frame))
            .unwrap();
        let worst = written
            .iter()
            .zip(&want.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            worst <= 1e-4,
            "{stem}.npy differs from the library's map by {worst}"
        );
        maps.push(written);
    }
    for (i, j) in [(0, 1), (1, 2), (0, 2)] {
        let diff = maps[i]
            .iter()
            .zip(&maps[j])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(diff > 1e-3, "maps {i} and {j} are the same map ({diff})");
    }
    // A re-run reuses finished frames.
    let before = std::fs::metadata(out.join("frame_2.npy"))
        .unwrap()
        .modified()
        .unwrap();
    let r = run(&frames);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(
        r.status.success() && stdout.contains("3 frames already done"),
        "{stdout}"
    );
    let after = std::fs::metadata(out.join("frame_2.npy"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after, "finished frames are not rewritten");
    // An unreadable frame is named.
    std::fs::write(frames.join("frame_3.png"), b"not a png").unwrap();
    let r = run(&frames);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && err.contains("frame_3.png"), "{err}");
}

/// Issue 17, defects 1, 4 and 5 for `depth`: outputs never land on the
/// inputs, frames whose stems collide keep separate outputs, a bad output
/// location fails before any work and leaves nothing behind, and a re-run
/// recomputes what changed or is damaged.
#[test]
fn depth_command_protects_inputs_and_recomputes_what_changed() {
    let dir = tempfile::tempdir().unwrap();
    let weights = tiny_metric_checkpoint(dir.path());
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let img = |k: u32| {
        RgbImage::from_fn(60, 45, move |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5 + k * 30) as u8, (k * 70) as u8])
        })
    };
    // Two frames share the stem "f".
    img(0).save(frames.join("f.png")).unwrap();
    img(1).save(frames.join("f.jpg")).unwrap();
    img(2).save(frames.join("g.png")).unwrap();
    let snapshot = |d: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| {
                let p = e.unwrap().path();
                let bytes = if p.is_file() {
                    std::fs::read(&p).unwrap()
                } else {
                    Vec::new()
                };
                (p.file_name().unwrap().to_string_lossy().into_owned(), bytes)
            })
            .collect();
        v.sort();
        v
    };
    let before = snapshot(&frames);
    let depth = |input: &Path, out: &Path, size: &str, w: &Path| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args(["depth", "--weights"])
            .arg(w)
            .args(["--config"])
            .arg(dir.path().join("config.json"))
            .args(["--size", size])
            .arg(input)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // Defect 1: the input folder, a folder inside it, or the folder holding
    // a single input image, as --out: refused, the frames untouched.
    for out in [frames.clone(), frames.join("depth")] {
        let (ok, _, err) = depth(&frames, &out, "56", &weights);
        assert!(!ok && err.contains("overlaps the input"), "{err}");
    }
    let (ok, _, err) = depth(&frames.join("g.png"), &frames, "56", &weights);
    assert!(!ok && err.contains("input image's folder"), "{err}");
    assert_eq!(snapshot(&frames), before, "the frames were touched");
    assert!(!frames.join("depth").exists());
    // Defect 5: --out naming a file, and a failure before any output (a
    // missing checkpoint) leaves no new folder behind.
    let file = dir.path().join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let (ok, _, err) = depth(&frames, &file, "56", &weights);
    assert!(
        !ok && err.contains("a_file") && err.contains("is a file"),
        "{err}"
    );
    let out = dir.path().join("out");
    let (ok, _, err) = depth(&frames, &out, "56", &dir.path().join("missing.safetensors"));
    assert!(!ok && err.contains("missing.safetensors"), "{err}");
    assert!(!out.exists(), "a failed run left {}", out.display());
    // Colliding stems keep separate outputs, named by the whole file name.
    let (ok, stdout, err) = depth(&frames, &out, "56", &weights);
    assert!(ok, "{err}");
    assert!(stdout.contains("3 depth maps written"), "{stdout}");
    let read = |n: &str| std::fs::read(out.join(n)).unwrap();
    for n in [
        "f.png.npy",
        "f.jpg.npy",
        "g.npy",
        "f.png.png",
        "f.jpg.preview.png",
    ] {
        assert!(out.join(n).exists(), "{n} missing");
    }
    assert_ne!(read("f.png.npy"), read("f.jpg.npy"), "two frames, two maps");
    // Defect 4: a truncated .npy and a zero-byte PNG are recomputed, the
    // intact frame reused; the recomputed files equal the first run's.
    let (npy, png) = (read("g.npy"), read("f.png.png"));
    std::fs::write(out.join("g.npy"), &npy[..npy.len() / 2]).unwrap();
    std::fs::write(out.join("f.png.png"), b"").unwrap();
    let (ok, stdout, err) = depth(&frames, &out, "56", &weights);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("1 frames already done") && stdout.contains("2 depth maps written"),
        "{stdout}"
    );
    assert_eq!(read("g.npy"), npy);
    assert_eq!(read("f.png.png"), png);
    // Another --size, or another checkpoint: every map recomputed.
    let (ok, stdout, err) = depth(&frames, &out, "70", &weights);
    assert!(
        ok && stdout.contains("3 depth maps written"),
        "{stdout}{err}"
    );
    assert_ne!(read("g.npy"), npy, "--size 70 gives another map");
    // Replaced in place by one of the same size (another seed).
    let at70 = read("g.npy");
    let (_, list) = case("tiny_v2_metric_56x84");
    synthetic::write_checkpoint(&weights, &list, SEED + 1).unwrap();
    let (ok, stdout, err) = depth(&frames, &out, "70", &weights);
    assert!(
        ok && stdout.contains("3 depth maps written"),
        "{stdout}{err}"
    );
    assert_ne!(read("g.npy"), at70, "another checkpoint gives another map");
}

/// An original Depth-Anything checkpoint (`depth_anything_vits14.pth`'s
/// layout) against the original repository's own code (tools/
/// depth_anything_original_fixtures.py: LiheYoung/Depth-Anything at
/// 1d03336, ViT-S) at a non-square size, loaded with the default options
/// (so the original's scale_factor position interpolation), under the
/// state_dict key list that code really has.
#[test]
fn original_repository_checkpoints_match_its_code_off_square() {
    let dir = tempfile::tempdir().unwrap();
    let name = "original_v1_vits_196x280";
    let list: Vec<(String, Vec<usize>)> = serde_json::from_str(
        &std::fs::read_to_string(fixture(&format!("{name}.tensors.json"))).unwrap(),
    )
    .unwrap();
    // The key list this project expects of original checkpoints is the real
    // one, names and shapes.
    let config = DepthConfig::preset(EncoderSize::Small, Version::V1, DepthKind::Relative);
    let ours = sorted(config.tensors(Naming::Original, 1370));
    let theirs = sorted(list.clone());
    let missing: Vec<_> = theirs.iter().filter(|t| !ours.contains(t)).collect();
    let extra: Vec<_> = ours.iter().filter(|t| !theirs.contains(t)).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "not expected: {missing:?}; expected but absent: {extra:?}"
    );
    let path = dir.path().join("depth_anything_vits14.safetensors");
    synthetic::write_checkpoint(&path, &list, SEED).unwrap();
    let weights = Weights::open(&path).unwrap();
    assert_eq!(Naming::detect(&weights).unwrap(), Naming::Original);
    let m = DepthModel::load(ctx(), &weights, config.clone(), None).unwrap();
    let (h, w) = (196, 280);
    let values: Vec<f32> = synthetic::uniform("pixel_values", SEED, 3 * h * w)
        .into_iter()
        .map(|u| 2.0 * u)
        .collect();
    let pixels = Tensor::from_slice(ctx(), &values, &[1, 3, h, w]).unwrap();
    let s = m.forward_stages(ctx(), &pixels).unwrap();
    // Every `step`-th token of `[1, T, D]` from token `first`.
    let tokens = |t: &Tensor, first: usize, step: usize| {
        let x = gpu(t);
        let (n, d) = (x.shape[1], x.shape[2]);
        let rows: Vec<usize> = (first..n).step_by(step).collect();
        let data = rows
            .iter()
            .flat_map(|&r| x.data[r * d..(r + 1) * d].to_vec())
            .collect();
        HostTensor::new(&[1, rows.len(), d], data)
    };
    let fx = Weights::open(fixture(&format!("{name}.safetensors"))).unwrap();
    assert_close(
        &tokens(&s.embeddings, 0, 4),
        &read(&fx, "embeddings_sub4"),
        1e-4,
        "embeddings (scale_factor position interpolation)",
    );
    for (i, f) in s.features.iter().enumerate() {
        // The original returns the patch tokens only: skip the class token.
        let want = read(&fx, &format!("feature_maps.{i}_sub8"));
        assert_close(&tokens(f, 1, 8), &want, 1e-4, &format!("tapped layer {i}"));
    }
    // The control: transformers' size-based interpolation is another
    // function at this size, so the default is what made the match.
    let hf = DepthModel::load(
        ctx(),
        &weights,
        config.clone(),
        Some(PosInterpolation::Size),
    )
    .unwrap();
    let other = tokens(&hf.forward_stages(ctx(), &pixels).unwrap().embeddings, 0, 4);
    let want = read(&fx, "embeddings_sub4");
    let off = max_diff(&other.data, &want.data);
    assert!(
        off > 1e-2,
        "the size rule matches too ({off}): the test cannot tell them apart"
    );
    let d = gpu(&s.depth);
    let sub2: Vec<f32> = (0..h)
        .step_by(2)
        .flat_map(|y| (0..w).step_by(2).map(move |x| (y, x)))
        .map(|(y, x)| d.data[y * w + x])
        .collect();
    let want = read(&fx, "depth_sub2");
    assert!(
        want.data.iter().filter(|&&v| v > 0.0).count() > 1000,
        "the reference depth is mostly ReLU zeros"
    );
    assert_close(&HostTensor::new(&want.shape, sub2), &want, 1e-3, "depth");
}
