//! `vctx demo`: the scale-invariance experiment on the bundled CC0 textures (brick, grass,
//! gravel). Train on 128x128 windows of the upper half of each texture at one zoom; classify
//! windows of the lower half seen from 1x, √2x and 2x the distance (a window √2 or 2 times
//! larger, resampled to 128x128); compare the thesis's pipeline at 1 and 6 half-octave scales,
//! trained with band shifts (SPEC §9.1: each training window also gives the samples of its
//! bands shifted by one and two half-octaves, the views from √2x and 2x farther), and the
//! default configuration (the thesis's bands concatenated, shrinkage, a signed square root,
//! band shifts).

use crate::app::eval::evaluate;
use crate::classify::Model;
use crate::config::{Config, Mode};
use crate::cpu::CpuExtractor;
use crate::error::Result;
use crate::image::decode_gray;
use crate::plane::Plane;
use std::path::Path;

const TEXTURES: [(&str, &[u8]); 3] = [
    ("brick", include_bytes!("../../data/brick.png")),
    ("grass", include_bytes!("../../data/grass.png")),
    ("gravel", include_bytes!("../../data/gravel.png")),
];
const WIN: usize = 128;
/// Zoom factors (distance ratios) of the test windows.
pub const ZOOMS: [(&str, f64); 3] = [
    ("1x", 1.0),
    ("sqrt2x", std::f64::consts::SQRT_2),
    ("2x", 2.0),
];

fn crop(img: &Plane, x: usize, y: usize, side: usize) -> Plane {
    let mut p = Plane::default();
    p.copy_rect_from(img, x, y, side, side);
    p
}

/// A window `side` px wide resampled to WIN x WIN (bilinear, the `image` crate's Triangle).
fn view(img: &Plane, x: usize, y: usize, side: usize) -> Plane {
    let c = crop(img, x, y, side);
    if side == WIN {
        return c;
    }
    c.resampled(WIN, WIN)
}

/// Training windows (upper half) and test windows per zoom (lower half) of each texture.
#[allow(clippy::type_complexity)]
fn windows() -> Result<(Vec<(String, Plane)>, Vec<Vec<(String, Plane)>>)> {
    let mut train = Vec::new();
    let mut test = vec![Vec::new(); ZOOMS.len()];
    for (name, bytes) in TEXTURES {
        let img =
            decode_gray(bytes).map_err(|e| e.for_source(&format!("<embedded {name}.png>")))?;
        let half = img.height / 2;
        for y in (0..=half - WIN).step_by(64) {
            for x in (0..=img.width - WIN).step_by(64) {
                train.push((name.to_string(), crop(&img, x, y, WIN)));
            }
        }
        for (zi, (_, z)) in ZOOMS.iter().enumerate() {
            let side = (WIN as f64 * z).round() as usize;
            for y in (half..=img.height - side).step_by(40) {
                for x in (0..=img.width - side).step_by(48) {
                    test[zi].push((name.to_string(), view(&img, x, y, side)));
                }
            }
        }
    }
    Ok((train, test))
}

/// Runs the demo, prints the recognition table and writes `demo_lda.png` into `out_dir`.
pub fn run(out_dir: &Path) -> Result<String> {
    let (train, test) = windows()?;
    let mut report = format!(
        "vctx demo: 3 CC0 textures, {} training windows of {WIN}x{WIN} at 1x; test windows of the other half\n\n",
        train.len()
    );
    report.push_str(&format!("{:<28}", "config \\ test distance"));
    for (zn, _) in ZOOMS {
        report.push_str(&format!("{zn:>9}"));
    }
    report.push('\n');
    // The thesis's pipeline at one and six scales, with band shifts, and today's default.
    let thesis = |scales: u32, shifts: u32| {
        let mut cfg = Config::thesis();
        cfg.features.scales = scales;
        cfg.classifier.scale_shifts = shifts;
        cfg
    };
    let configs = [
        ("thesis, 1 scale", thesis(1, 0)),
        ("thesis, 6 half-octave scales", thesis(6, 0)),
        ("thesis + 2 band shifts", thesis(6, 2)),
        ("default", Config::default()),
    ];
    let mut plot_model = None;
    for (label, cfg) in configs {
        let shifts = cfg.classifier.scale_shifts;
        let is_default = cfg == Config::default();
        let mut ex = CpuExtractor::new(&cfg.features)?;
        let mut model = Model::new(cfg);
        for (i, (name, img)) in train.iter().enumerate() {
            let samples = ex.extract_shifts(img, shifts as usize)?;
            model.train_samples(name, &samples, &format!("train window {i}"))?;
        }
        report.push_str(&format!("{label:<28}"));
        let mut test_feats = Vec::new();
        for (zi, set) in test.iter().enumerate() {
            let mut samples = Vec::new();
            let mut labels = Vec::new();
            for (i, (name, img)) in set.iter().enumerate() {
                samples.push((format!("test window {i}"), ex.extract(img)?));
                labels.push(name.clone());
            }
            let r = evaluate(&mut model, &samples, &labels, Mode::Transformed)?;
            report.push_str(&format!("{:>8.1}%", 100.0 * r.accuracy));
            test_feats.push((samples, labels, zi));
        }
        report.push('\n');
        if is_default {
            let train_feats: Vec<(String, Vec<f64>)> = train
                .iter()
                .map(|(n, img)| Ok((n.clone(), ex.extract(img)?)))
                .collect::<Result<_>>()?;
            plot_model = Some((model, train_feats, test_feats));
        }
    }
    if let Some((mut model, train_feats, test_feats)) = plot_model {
        let names = model.class_names();
        let lda = model.lda()?;
        let index = |l: &str| names.iter().position(|n| n == l).unwrap_or(0);
        let mut samples: Vec<(&[f64], usize, bool)> = train_feats
            .iter()
            .map(|(name, v)| (&v[..], index(name), false))
            .collect();
        // Held-out windows from twice the distance, hollow.
        if let Some((test, labels, _)) = test_feats.last() {
            samples.extend(
                test.iter()
                    .zip(labels)
                    .map(|((_, v), l)| (&v[..], index(l), true)),
            );
        }
        std::fs::create_dir_all(out_dir).map_err(|e| crate::Error::io(out_dir, e))?;
        let path = out_dir.join("demo_lda.png");
        crate::app::plot::lda_scatter_png(
            &path,
            "vctx demo: the default configuration, test windows from 2x the distance",
            lda,
            &names,
            &samples,
        )?;
        report.push_str(&format!(
            "\nplot: {} (the default configuration; first two discriminant axes; filled: training windows, hollow: test windows at 2x)\n",
            path.display()
        ));
    }
    Ok(report)
}
