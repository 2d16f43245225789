//! Bilinear/bicubic resize, grid_sample and average pooling.

use splatting_tapir::ops::{AvgPool2, GridPadding, GridSample, HostTensor, Resize, SamplePoints};

use crate::common::{assert_close, ctx, random, TOL};

fn gpu(t: &splatting_tapir::Tensor) -> HostTensor {
    HostTensor::from_gpu(ctx(), t).unwrap()
}

#[test]
fn bilinear_align_corners_both_ways() {
    let c = ctx();
    let x = random(&[2, 3, 7, 10], 10);
    let gx = x.to_gpu(c).unwrap();
    for out in [(14, 20), (5, 3), (13, 37), (1, 1), (7, 10)] {
        for ac in [false, true] {
            let op = Resize::bilinear(out, ac);
            assert_close(
                &gpu(&op.forward(c, &gx).unwrap()),
                &op.reference(&x),
                TOL,
                &format!("{op:?}"),
            );
        }
    }
}

#[test]
fn antialiased_resize_is_jaxs_triangle_filter() {
    let c = ctx();
    // Shrinking 4 -> 2 widens the triangle to 2 input pixels: output 0 sits
    // at input 0.5 and weighs inputs 0, 1, 2 by 0.75, 0.75, 0.25 (input -1
    // does not exist, so the weights are normalised by 1.75), as
    // jax.image.resize(method="bilinear") computes them.
    let row = HostTensor::new(&[1, 1, 1, 4], vec![1.0, 2.0, 4.0, 8.0]);
    let op = Resize::antialiased((1, 2));
    let want = [
        (0.75 * 1.0 + 0.75 * 2.0 + 0.25 * 4.0) / 1.75,
        (0.25 * 2.0 + 0.75 * 4.0 + 0.75 * 8.0) / 1.75,
    ];
    let got = op.reference(&row);
    for (g, w) in got.data.iter().zip(want) {
        assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
    }
    assert!(
        (got.data[0] - 1.5).abs() > 0.1,
        "the same as plain bilinear"
    );
    let x = random(&[2, 3, 37, 50], 12);
    let gx = x.to_gpu(c).unwrap();
    // Shrinking by non-integer factors, by more than 2, enlarging (plain
    // bilinear there), and one side each way.
    for out in [(16, 16), (29, 40), (5, 7), (74, 101), (64, 20), (37, 50)] {
        let op = Resize::antialiased(out);
        assert_close(
            &gpu(&op.forward(c, &gx).unwrap()),
            &op.reference(&x),
            TOL,
            &format!("{op:?}"),
        );
    }
    assert_close(
        &Resize::antialiased((74, 101)).reference(&x),
        &Resize::bilinear((74, 101), false).reference(&x),
        1e-5,
        "enlarging is bilinear",
    );
    let band = gpu(&Resize::antialiased((29, 40))
        .forward_rows(c, &gx, 3, 9)
        .unwrap());
    let full = Resize::antialiased((29, 40)).reference(&x);
    let want: Vec<f32> = (0..6)
        .flat_map(|pl| full.data[(pl * 29 + 3) * 40..(pl * 29 + 12) * 40].to_vec())
        .collect();
    assert_close(&band, &HostTensor::new(&[2, 3, 9, 40], want), TOL, "band");
}

#[test]
fn row_bands_equal_the_full_resize() {
    let c = ctx();
    let x = random(&[1, 3, 9, 11], 13);
    let gx = x.to_gpu(c).unwrap();
    for op in [Resize::bilinear((23, 17), true), Resize::bicubic((23, 17))] {
        let full = op.reference(&x);
        for (row0, rows) in [(0, 5), (5, 11), (16, 7), (22, 1)] {
            let band = gpu(&op.forward_rows(c, &gx, row0, rows).unwrap());
            let want: Vec<f32> = (0..3)
                .flat_map(|pl| {
                    full.data[(pl * 23 + row0) * 17..(pl * 23 + row0 + rows) * 17].to_vec()
                })
                .collect();
            assert_close(
                &band,
                &HostTensor::new(&[1, 3, rows, 17], want),
                TOL,
                "band",
            );
        }
        assert!(op.forward_rows(c, &gx, 20, 4).is_err(), "band past the end");
    }
}

#[test]
fn bicubic_sizes_and_scale_factor() {
    let c = ctx();
    let x = random(&[1, 4, 37, 37], 11);
    let gx = x.to_gpu(c).unwrap();
    for out in [(37, 49), (16, 16), (74, 74), (3, 5)] {
        let op = Resize::bicubic(out);
        assert_close(
            &gpu(&op.forward(c, &gx).unwrap()),
            &op.reference(&x),
            TOL,
            &format!("{op:?}"),
        );
    }
    // DINOv2-style call: scale_factor given, output size rounded down.
    let op = Resize {
        scale_factor: Some((37.0 / 37.0 * (49.0 + 0.1) / 37.0, 1.0)),
        ..Resize::bicubic((49, 37))
    };
    let got = gpu(&op.forward(c, &gx).unwrap());
    assert_close(&got, &op.reference(&x), TOL, "bicubic scale_factor");
    assert_ne!(
        got,
        Resize::bicubic((49, 37)).reference(&x),
        "scale_factor must change the mapping"
    );
}

#[test]
fn grid_sample_padding_modes() {
    let c = ctx();
    let x = random(&[2, 3, 6, 9], 12);
    // Points inside, on and outside the image.
    let mut grid = random(&[2, 4, 5, 2], 13);
    for v in &mut grid.data {
        *v *= 1.3;
    }
    let (gx, gg) = (x.to_gpu(c).unwrap(), grid.to_gpu(c).unwrap());
    for padding in [GridPadding::Zeros, GridPadding::Border] {
        for align_corners in [false, true] {
            let op = GridSample {
                padding,
                align_corners,
            };
            assert_close(
                &gpu(&op.forward(c, &gx, &gg).unwrap()),
                &op.reference(&x, &grid),
                TOL,
                &format!("{op:?}"),
            );
        }
    }
    // Exact pixel centres return the pixel (align_corners=False convention).
    let centre = HostTensor::new(
        &[2, 1, 1, 2],
        vec![-1.0 + 1.0 / 9.0, -1.0 + 1.0 / 6.0, 0.0, 0.0],
    );
    let op = GridSample {
        padding: GridPadding::Zeros,
        align_corners: false,
    };
    let got = gpu(&op.forward(c, &gx, &centre.to_gpu(c).unwrap()).unwrap());
    assert!((got.data[0] - x.data[0]).abs() < 1e-6);
}

#[test]
fn avg_pool_floor_mode() {
    let c = ctx();
    let x = random(&[2, 3, 9, 8], 14);
    let got = gpu(&AvgPool2.forward(c, &x.to_gpu(c).unwrap()).unwrap());
    assert_eq!(got.shape, vec![2, 3, 4, 4]);
    assert_close(&got, &AvgPool2.reference(&x), TOL, "avg pool");
}

#[test]
fn sample_points_trilinear_both_paddings() {
    let c = ctx();
    let volume = random(&[2, 3, 5, 7, 8], 14);
    // In range, fractional t, exactly on cells, past every edge.
    let mut pts = vec![
        0.0, 0.0, 0.0, 1.25, 2.5, 3.75, 2.0, 4.0, 6.0, 0.5, -0.4, 6.3, -1.0, 5.2, -2.0, 2.7, 1.1,
        0.2,
    ];
    pts.extend(pts.clone());
    let points = HostTensor::new(&[2, 6, 3], pts);
    let (gv, gp) = (volume.to_gpu(c).unwrap(), points.to_gpu(c).unwrap());
    for padding in [GridPadding::Border, GridPadding::Zeros] {
        let op = SamplePoints { padding };
        let got = gpu(&op.forward(c, &gv, &gp).unwrap());
        assert_close(
            &got,
            &op.reference(&volume, &points),
            TOL,
            &format!("{padding:?}"),
        );
    }
    // On a cell centre the sample is that cell.
    let want = &volume.data[..8];
    let got = gpu(&SamplePoints {
        padding: GridPadding::Zeros,
    }
    .forward(c, &gv, &gp)
    .unwrap());
    assert_eq!(&got.data[..8], want);
}
