//! Pyramids against OpenCV (golden values from tests/data/gen_golden.py) and hand-computed cases.

mod common;
use vctx::config::{Filter, ScaleDist};
use vctx::pyramid::{band_sizes, blur, pyr_down, pyr_up, reflect101, Pyramid};
use vctx::Plane;

fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn pyr_down_and_pyr_up_match_opencv_odd_and_even_sizes() {
    let g = common::json("pyramid_golden.json");
    let cases = g["cases"].as_array().unwrap();
    assert!(cases.len() >= 10);
    let mut tmp = Plane::default();
    for c in cases {
        let (h, w) = (
            c["h"].as_u64().unwrap() as usize,
            c["w"].as_u64().unwrap() as usize,
        );
        let src = Plane::from_vec(w, h, common::floats(&c["input"])).unwrap();
        let mut down = Plane::default();
        pyr_down(&src, &mut down, &mut tmp);
        assert_eq!(
            (down.width, down.height),
            (
                c["down_w"].as_u64().unwrap() as usize,
                c["down_h"].as_u64().unwrap() as usize
            ),
            "pyr_down size of {w}x{h}"
        );
        let e = max_abs(&down.data, &common::floats(&c["down"]));
        assert!(e <= 1e-12, "pyr_down {w}x{h}: max error {e}");
        for up in c["up"].as_array().unwrap() {
            let (uh, uw) = (
                up["h"].as_u64().unwrap() as usize,
                up["w"].as_u64().unwrap() as usize,
            );
            if uh == 0 || uw == 0 {
                continue;
            }
            let mut dst = Plane::default();
            pyr_up(&src, uw, uh, &mut dst, &mut tmp);
            let e = max_abs(&dst.data, &common::floats(&up["data"]));
            assert!(e <= 1e-12, "pyr_up {w}x{h} -> {uw}x{uh}: max error {e}");
        }
    }
}

#[test]
fn pyr_up_of_a_row_repeats_the_last_sample_as_the_spec_says() {
    // SPEC §2.1: a row [0, 1, 2, 3] becomes [0.25, 0.5, 1, 1.5, 2, 2.5, 2.875, 3].
    let src = Plane::from_vec(4, 1, vec![0.0, 1.0, 2.0, 3.0]).unwrap();
    let (mut dst, mut tmp) = (Plane::default(), Plane::default());
    pyr_up(&src, 8, 2, &mut dst, &mut tmp);
    let want = [0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 2.875, 3.0];
    assert_eq!(dst.row(0), &want);
    assert_eq!(dst.row(1), &want);
}

#[test]
fn reflect101_does_not_repeat_the_edge() {
    let idx: Vec<usize> = (-3..8).map(|p| reflect101(p, 5)).collect();
    assert_eq!(idx, vec![3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1]);
    assert_eq!(reflect101(-1, 1), 0);
    assert_eq!(reflect101(2, 2), 0);
    assert_eq!(reflect101(-2, 2), 0);
}

#[test]
fn blur_of_an_impulse_is_the_binomial_kernel_with_unit_variance() {
    let mut img = Plane::zeros(9, 9);
    img.data[4 * 9 + 4] = 1.0;
    let (mut out, mut tmp) = (Plane::default(), Plane::default());
    blur(&img, &mut out, &mut tmp);
    let k = [1.0, 4.0, 6.0, 4.0, 1.0];
    let mut var = 0.0;
    for y in 0..9 {
        for x in 0..9 {
            let want = if (2..7).contains(&y) && (2..7).contains(&x) {
                k[y - 2] * k[x - 2] / 256.0
            } else {
                0.0
            };
            assert!((out.at(y, x) - want).abs() < 1e-15, "({y},{x})");
            var += out.at(y, x) * (x as f64 - 4.0).powi(2);
        }
    }
    assert!((var - 1.0).abs() < 1e-14, "1-D variance {var}");
    // Reflect-101 at an edge (a gather: out[x] = Σ_d k_d s[reflect(x + d)]): an impulse at
    // x = 0 is read by out[0..3] only, with weights 6, 4, 1 (reflected reads land on zeros).
    let mut edge = Plane::zeros(5, 1);
    edge.data[0] = 1.0;
    blur(&edge, &mut out, &mut tmp);
    // Vertically a 1-row image reflects onto itself: the column factor is 1.
    let want = [6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0, 0.0, 0.0];
    for (o, w) in out.data.iter().zip(want) {
        assert!((o - w).abs() < 1e-15, "{:?}", out.data);
    }
}

#[test]
fn band_sizes_follow_the_spacing() {
    assert_eq!(
        band_sizes(ScaleDist::HalfOctave, 6, 640, 480),
        vec![
            (640, 480),
            (640, 480),
            (320, 240),
            (320, 240),
            (160, 120),
            (160, 120)
        ]
    );
    assert_eq!(
        band_sizes(ScaleDist::Octave, 3, 45, 61),
        vec![(45, 61), (23, 31), (12, 16)]
    );
}

#[test]
fn laplace_bands_of_a_constant_image_are_zero_and_gauss_bands_constant() {
    let img = Plane::from_vec(21, 17, vec![0.7; 21 * 17]).unwrap();
    for dist in [ScaleDist::Octave, ScaleDist::HalfOctave] {
        let mut p = Pyramid::new(dist, Filter::Laplace, 4, 21, 17);
        p.build(&img);
        for (k, b) in p.bands.iter().enumerate() {
            assert!(
                b.data.iter().all(|v| v.abs() < 1e-14),
                "{dist} laplace band {k}"
            );
        }
        let mut p = Pyramid::new(dist, Filter::Gauss, 4, 21, 17);
        p.build(&img);
        for (k, b) in p.bands.iter().enumerate() {
            assert!(
                b.data.iter().all(|v| (v - 0.7).abs() < 1e-14),
                "{dist} gauss band {k}"
            );
        }
    }
}

#[test]
fn octave_laplace_bands_plus_the_expanded_next_level_rebuild_the_level() {
    // band_k = G_k − pyr_up(G_{k+1}): adding the expansion back gives G_k, and G_0 is the image.
    let img = common::random_plane(37, 29, 3);
    let mut lap = Pyramid::new(ScaleDist::Octave, Filter::Laplace, 3, 37, 29);
    let mut gau = Pyramid::new(ScaleDist::Octave, Filter::Gauss, 4, 37, 29);
    lap.build(&img);
    gau.build(&img);
    assert_eq!(gau.bands[0].data, img.data);
    let (mut up, mut tmp) = (Plane::default(), Plane::default());
    for k in 0..3 {
        let g = &gau.bands[k];
        pyr_up(&gau.bands[k + 1], g.width, g.height, &mut up, &mut tmp);
        let rebuilt: Vec<f64> = lap.bands[k]
            .data
            .iter()
            .zip(&up.data)
            .map(|(b, u)| b + u)
            .collect();
        assert!(max_abs(&rebuilt, &g.data) < 1e-14, "band {k}");
    }
}
