//! Posed images for training (issue 27 item 13): images a model names that
//! do not exist are named (or skipped when asked), an image whose size is not
//! its camera's names the file, and COLMAP's own layout (`images/` beside
//! `sparse/0`) is found from either folder.

use std::path::Path;

use splatting_tapir::splat::scene::{MissingImages, Scene, SceneSource};

fn transforms(dir: &Path, frames: &[&str]) -> std::path::PathBuf {
    let list: Vec<String> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            format!(
                r#"{{"file_path": "{f}", "transform_matrix": [[1,0,0,{i}],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}"#
            )
        })
        .collect();
    let p = dir.join("transforms.json");
    std::fs::write(
        &p,
        format!(
            r#"{{"fl_x": 30, "w": 32, "h": 24, "frames": [{}]}}"#,
            list.join(",")
        ),
    )
    .unwrap();
    p
}

#[test]
fn missing_and_misfit_images_are_named_and_colmaps_layout_is_found() {
    let dir = tempfile::tempdir().unwrap();
    for n in ["a", "b"] {
        image::RgbImage::new(32, 24)
            .save(dir.path().join(format!("{n}.png")))
            .unwrap();
    }
    image::RgbImage::new(16, 12)
        .save(dir.path().join("small.png"))
        .unwrap();
    let p = transforms(dir.path(), &["a.png", "gone.png", "b.png"]);
    let source = SceneSource::detect(&p, None).unwrap();
    let e = Scene::load(&source, 1, 100, MissingImages::Refuse)
        .unwrap_err()
        .to_string();
    for words in ["1 of the 3 images", "gone.png", "--skip-missing-images"] {
        assert!(e.contains(words), "'{words}' not in: {e}");
    }
    let scene = Scene::load(&source, 1, 100, MissingImages::Skip).unwrap();
    assert_eq!(scene.views.len(), 2);
    transforms(dir.path(), &["a.png", "small.png"]);
    let e = Scene::load(&source, 1, 100, MissingImages::Refuse)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("small.png") && e.contains("16x12") && e.contains("32x24"),
        "{e}"
    );

    // COLMAP's layout: <scene>/images beside <scene>/sparse/0.
    let scene_dir = dir.path().join("scene");
    let model = scene_dir.join("sparse/0");
    std::fs::create_dir_all(&model).unwrap();
    std::fs::create_dir_all(scene_dir.join("images")).unwrap();
    std::fs::write(model.join("cameras.txt"), "1 PINHOLE 32 24 30 30 16 12\n").unwrap();
    std::fs::write(model.join("images.txt"), "1 1 0 0 0 0 0 0 1 a.png\n\n").unwrap();
    std::fs::write(model.join("points3D.txt"), "").unwrap();
    for from in [&scene_dir, &model] {
        match SceneSource::detect(from, None).unwrap() {
            SceneSource::Colmap { images, .. } => {
                assert_eq!(images, scene_dir.join("images"), "from {}", from.display())
            }
            other => panic!("{other:?}"),
        }
    }
}
