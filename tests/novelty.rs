//! The novelty test (SPEC §5.1, docs/NOVELTY.md): its stated false-alarm rate holds on
//! Gaussian classes (many classes, a class with few samples, one class, fewer samples than
//! dimensions, with and without shrinkage), it rejects what lies far from every class, and its
//! F calibration equals scipy's.

mod common;
use common::Rng;
use vctx::config::{Calibrate, Config, Covariance, FeatureConfig, NoveltyConfig};
use vctx::Model;

/// A model over `dim` features (3x3 masks of orders `orders`, so the descriptor has `dim`
/// values).
fn model(dim: usize) -> Model {
    let orders: Vec<u32> = match dim {
        1 => vec![0],
        6 => vec![0, 1],
        35 => vec![0, 1, 2],
        _ => panic!("no configuration of {dim} features"),
    };
    let cfg = Config {
        features: FeatureConfig {
            orders,
            ..FeatureConfig::thesis()
        },
        ..Config::thesis()
    };
    let m = Model::new(cfg);
    assert_eq!(m.dim(), dim);
    m
}

/// A Gaussian class: mean and a mixing matrix (covariance L Lᵀ), correlated features whose
/// spreads differ by four decades.
struct Class {
    mean: Vec<f64>,
}

fn mixing(d: usize, rng: &mut Rng) -> Vec<Vec<f64>> {
    (0..d)
        .map(|i| {
            let scale = 10f64.powf(2.0 * i as f64 / d as f64);
            (0..d).map(|_| rng.normal() * scale).collect()
        })
        .collect()
}

fn draw(c: &Class, l: &[Vec<f64>], rng: &mut Rng) -> Vec<f64> {
    let z: Vec<f64> = (0..l.len()).map(|_| rng.normal()).collect();
    c.mean
        .iter()
        .enumerate()
        .map(|(i, m)| m + l.iter().zip(&z).map(|(row, zj)| row[i] * zj).sum::<f64>())
        .collect()
}

/// The false-alarm rate over `trials` fresh training sets: classes of `counts` samples, each
/// trial testing `per` new samples of class 0 (its count is `counts[0]`).
fn false_alarms(d: usize, counts: &[usize], cfg: &NoveltyConfig, trials: usize, seed: u64) -> f64 {
    let mut rng = Rng(seed);
    let (mut alarms, mut tested) = (0usize, 0usize);
    let per = 40;
    for _ in 0..trials {
        let l = mixing(d, &mut rng);
        let classes: Vec<Class> = counts
            .iter()
            .map(|_| Class {
                mean: (0..d).map(|_| 30.0 * rng.normal()).collect(),
            })
            .collect();
        let mut m = model(d);
        for (k, (c, &n)) in classes.iter().zip(counts).enumerate() {
            for _ in 0..n {
                m.train(&format!("c{k}"), &draw(c, &l, &mut rng), "s")
                    .unwrap();
            }
        }
        for _ in 0..per {
            let x = draw(&classes[0], &l, &mut rng);
            let v = m.novelty(&x, Some(cfg), "t").unwrap();
            alarms += v.novel as usize;
            tested += 1;
        }
    }
    alarms as f64 / tested as f64
}

/// Samples within a trial share one estimate, so the rate varies more than a binomial's of all
/// samples: allow 7 of its standard errors (a design effect of about 3). Without the
/// 1 + 1/N_k factor, the class of 4 samples measures twice the stated rate.
fn assert_rate(rate: f64, fa: f64, trials: usize, what: &str) {
    let se = (fa * (1.0 - fa) / (trials * 40) as f64).sqrt();
    assert!(
        (rate - fa).abs() < 7.0 * se,
        "{what}: false-alarm rate {rate}, stated {fa} (binomial se {se})"
    );
}

/// The Gaussian calibration (the F quantile), whose stated rate these simulations check.
fn gaussian() -> NoveltyConfig {
    NoveltyConfig {
        calibrate: Calibrate::Gaussian,
        ..NoveltyConfig::default()
    }
}

fn exact(fa: f64) -> NoveltyConfig {
    NoveltyConfig {
        false_alarm: fa,
        shrinkage: 0.0,
        ..gaussian()
    }
}

#[test]
fn the_stated_false_alarm_rate_holds_on_gaussian_classes() {
    // Three classes, 6 features, well-sampled: Hotelling's calibration is exact.
    let rate = false_alarms(6, &[40, 30, 50], &exact(0.05), 300, 11);
    assert_rate(rate, 0.05, 300, "three classes");
    // The class tested has 4 samples (its mean is uncertain: the 1 + 1/N_k factor).
    let rate = false_alarms(6, &[4, 60, 60], &exact(0.05), 300, 12);
    assert_rate(rate, 0.05, 300, "a class of 4 samples");
    // One class only.
    let rate = false_alarms(6, &[60], &exact(0.05), 300, 13);
    assert_rate(rate, 0.05, 300, "one class");
    // Another rate.
    let rate = false_alarms(6, &[40, 30], &exact(0.2), 200, 14);
    assert_rate(rate, 0.2, 200, "rate 0.2");
}

#[test]
fn shrinkage_and_few_samples_keep_the_rate_at_most_the_stated_one() {
    // The default shrinkage (0.05 of the diagonal).
    let cfg = NoveltyConfig {
        false_alarm: 0.05,
        ..gaussian()
    };
    let rate = false_alarms(6, &[40, 30, 50], &cfg, 300, 21);
    assert!(rate <= 0.05 + 0.02, "shrunk: {rate}");
    // Fewer samples than dimensions (N − M = 9 < D = 35): the prior's weight rises so the
    // predictive distribution stays proper, and the test stays conservative.
    let rate = false_alarms(35, &[4, 4, 4], &exact(0.05), 100, 22);
    assert!(rate <= 0.05 + 0.02, "N − M < D: {rate}");
}

#[test]
fn far_samples_are_novel_and_the_statistics_are_reported() {
    let mut rng = Rng(31);
    let d = 6;
    let l = mixing(d, &mut rng);
    let a = Class { mean: vec![0.0; d] };
    let b = Class {
        mean: vec![200.0; d],
    };
    let mut m = model(d);
    for _ in 0..40 {
        m.train("a", &draw(&a, &l, &mut rng), "s").unwrap();
        m.train("b", &draw(&b, &l, &mut rng), "s").unwrap();
    }
    let cfg = gaussian();
    let t = m.novelty_test(&cfg).unwrap();
    assert_eq!((t.dims, t.dof), (6, 78.0));
    // ν₀ = α₀ ν / (1 − α₀) for α₀ = 0.05, ν = 78.
    assert!(
        (t.prior_dof - 0.05 * 78.0 / 0.95).abs() < 1e-12,
        "{}",
        t.prior_dof
    );
    let near = draw(&b, &l, &mut rng);
    let v = m.novelty(&near, Some(&cfg), "near").unwrap();
    assert!(!v.novel && v.nearest == 1, "{v:?}");
    let far = vec![-300.0; d];
    let v = m.novelty(&far, Some(&cfg), "far").unwrap();
    assert!(v.novel && v.statistic > v.threshold, "{v:?}");
    // A stricter rate gives a higher threshold.
    let strict = m
        .novelty(
            &far,
            Some(&NoveltyConfig {
                false_alarm: 0.001,
                ..cfg.clone()
            }),
            "far",
        )
        .unwrap();
    assert!(strict.threshold > v.threshold);
    // Undefined without spread, with an error saying why.
    let mut one = model(d);
    one.train("a", &vec![1.0; d], "s").unwrap();
    let e = one.novelty(&vec![1.0; d], None, "x").unwrap_err();
    assert!(e.to_string().contains("two or more samples"), "{e}");
}

#[test]
fn the_threshold_is_the_f_quantile_scipy_gives() {
    // With α₀ = 0 and ν ≥ p + 2, τ = p ν / (ν − p + 1) · F⁻¹(1 − fa; p, ν − p + 1): Hotelling.
    // Goldens from scipy.stats.f.ppf(q, p, nu).
    let mut rng = Rng(41);
    let d = 6;
    let l = mixing(d, &mut rng);
    let a = Class { mean: vec![0.0; d] };
    let mut m = model(d);
    // One class of 36 samples: ν = 35, p = 6, ν − p + 1 = 30.
    for _ in 0..36 {
        m.train("a", &draw(&a, &l, &mut rng), "s").unwrap();
    }
    let t = m.novelty_test(&exact(0.01)).unwrap();
    let want = 6.0 * 35.0 / 30.0 * 3.473476608667128;
    assert!(
        (t.threshold - want).abs() < 1e-8 * want,
        "{} vs {want}",
        t.threshold
    );
    // With the default shrinkage: ν₀ = 0.05 · 35 / 0.95, non-integer degrees of freedom:
    // p (ν + ν₀) / ν' · F⁻¹(0.99; 6, ν') with ν' = ν + ν₀ − p + 1, from scipy.
    let t = m
        .novelty_test(&NoveltyConfig {
            false_alarm: 0.01,
            ..gaussian()
        })
        .unwrap();
    let want = 23.81378906013525;
    assert!(
        (t.threshold - want).abs() < 1e-8 * want,
        "{} vs {want}",
        t.threshold
    );
}

#[test]
fn the_pair_statistic_is_the_class_statistic_against_a_sample_at_the_mean() {
    // pair(x, y) = (x − y)ᵀ W_α⁻¹ (x − y) / 2, and T²_k(x) = (x − μ_k)ᵀ W_α⁻¹ (x − μ_k) /
    // (1 + 1/N_k): with y the class mean, pair = T²_k (1 + 1/N_k) / 2.
    let mut rng = Rng(5);
    let l = mixing(6, &mut rng);
    let a = Class { mean: vec![3.0; 6] };
    let mut m = model(6);
    let mut sum = [0.0; 6];
    for _ in 0..25 {
        let x = draw(&a, &l, &mut rng);
        sum.iter_mut().zip(&x).for_each(|(s, v)| *s += v);
        m.train("a", &x, "s").unwrap();
    }
    let mean: Vec<f64> = sum.iter().map(|s| s / 25.0).collect();
    let t = m.novelty_test(&NoveltyConfig::default()).unwrap();
    for _ in 0..5 {
        let x = draw(&a, &l, &mut rng);
        let want = t.statistics(&x)[0].1 * (1.0 + 1.0 / 25.0) / 2.0;
        let got = t.pair(&x, &mean);
        assert!((got - want).abs() <= 1e-9 * want, "{got} vs {want}");
        // Symmetric, zero for one sample.
        assert!((t.pair(&mean, &x) - got).abs() <= 1e-12 * got);
        assert_eq!(t.pair(&x, &x), 0.0);
    }
}

#[test]
fn every_novelty_setting_is_checked() {
    let ok = NoveltyConfig::default();
    assert!(ok.validate().is_ok());
    let bad = [
        NoveltyConfig {
            false_alarm: 0.0,
            ..ok.clone()
        },
        NoveltyConfig {
            false_alarm: 1.0,
            ..ok.clone()
        },
        NoveltyConfig {
            persist: 0,
            ..ok.clone()
        },
        NoveltyConfig {
            shrinkage: 1.0,
            ..ok.clone()
        },
        NoveltyConfig {
            hold: 0.5,
            ..ok.clone()
        },
        NoveltyConfig {
            hold: f64::NAN,
            ..ok.clone()
        },
        NoveltyConfig {
            blocks: 1,
            ..ok.clone()
        },
        NoveltyConfig {
            margin: 0.0,
            ..ok.clone()
        },
        NoveltyConfig {
            retain: 100_000,
            ..ok.clone()
        },
        NoveltyConfig {
            train_within: 0.0,
            ..ok.clone()
        },
        NoveltyConfig {
            train_within: f64::INFINITY,
            ..ok.clone()
        },
        NoveltyConfig {
            hold_frames: 0,
            ..ok.clone()
        },
    ];
    let keys = [
        "false_alarm",
        "false_alarm",
        "persist",
        "shrinkage",
        "hold",
        "hold",
        "blocks",
        "margin",
        "retain",
        "train_within",
        "train_within",
        "hold_frames",
    ];
    for (c, key) in bad.iter().zip(keys) {
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(&format!("novelty.{key}")), "{e}");
    }
    // A per-class covariance has no F quantile: with the Gaussian calibration it says so.
    let e = NoveltyConfig {
        covariance: Covariance::Class,
        ..gaussian()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("not supported") && e.contains("blocks"), "{e}");
    // From TOML: the keys and their defaults.
    let c: Config = toml::from_str(
        "[novelty]\nhold = 1.0\nmerge = true\ntrain_within = 2.0\nhold_frames = 1000000\n",
    )
    .unwrap();
    assert_eq!((c.novelty.hold, c.novelty.merge), (1.0, true));
    assert_eq!(
        (c.novelty.train_within, c.novelty.hold_frames),
        (2.0, 1_000_000)
    );
    assert_eq!((ok.hold, ok.merge), (2.0, false));
    assert_eq!((ok.train_within, ok.hold_frames), (0.5, 12));
}

/// The held-out calibration, computed independently: for each class and each of its blocks, a
/// model trained afresh without the block's frames (the other classes whole) scores the block's
/// frames with the Gaussian test's statistic; τ is the largest score times the margin.
#[test]
fn the_blocks_threshold_is_the_largest_held_out_score() {
    let mut rng = Rng(61);
    let d = 6;
    let l = mixing(d, &mut rng);
    let means = [vec![0.0; d], vec![60.0; d]];
    let counts = [23usize, 11];
    let mut frames: Vec<Vec<Vec<f64>>> = Vec::new();
    let mut m = model(d);
    for (k, (mu, &n)) in means.iter().zip(&counts).enumerate() {
        let c = Class { mean: mu.clone() };
        let fs: Vec<Vec<f64>> = (0..n).map(|_| draw(&c, &l, &mut rng)).collect();
        for f in &fs {
            m.train(&format!("c{k}"), f, "s").unwrap();
        }
        frames.push(fs);
    }
    let cfg = NoveltyConfig {
        margin: 1.5,
        blocks: 5,
        ..NoveltyConfig::default()
    };
    let t = m.novelty_test(&cfg).unwrap().clone();
    let mut class_max = [f64::NEG_INFINITY; 2];
    let mut scored = 0;
    for (k, fs) in frames.iter().enumerate() {
        let n = fs.len();
        // Five blocks of nearly equal length, in order: i n / 5 .. (i + 1) n / 5.
        for b in 0..5 {
            let r = b * n / 5..(b + 1) * n / 5;
            let mut held = model(d);
            for (j, other) in frames.iter().enumerate() {
                for (i, f) in other.iter().enumerate() {
                    if j != k || !r.contains(&i) {
                        held.train(&format!("c{j}"), f, "s").unwrap();
                    }
                }
            }
            let ht = held.novelty_test(&gaussian()).unwrap();
            for f in &fs[r.clone()] {
                class_max[k] = class_max[k].max(ht.test(f).statistic);
                scored += 1;
            }
        }
    }
    assert_eq!(scored, 34);
    let by = usize::from(class_max[1] > class_max[0]);
    let max = class_max[by];
    let want = 1.5 * max;
    assert!(
        (t.threshold - want).abs() <= 1e-9 * want,
        "{} vs {want}",
        t.threshold
    );
    // The class that set τ, and the other's largest held-out score (what `train` reports).
    let vctx::classify::novelty::Calibration::Blocks {
        scores: 34,
        classes: 2,
        by: got_by,
        others: Some(others),
        ..
    } = t.calibration
    else {
        panic!("{:?}", t.calibration)
    };
    assert_eq!(got_by, by);
    let other = class_max[1 - by];
    assert!(
        (others - other).abs() <= 1e-9 * other,
        "{others} vs {other}"
    );
}

/// A drifting stream: each class is seen along a camera's walk, a slowly wandering offset
/// (an Ornstein-Uhlenbeck walk, correlated over ~50 frames) plus noise, so consecutive frames
/// are alike and its first frames underestimate its spread. The Gaussian quantile calls many
/// later frames novel; the held-out blocks accept them and still reject another context.
#[test]
fn held_out_blocks_accept_a_drifting_class_and_reject_an_unseen_one() {
    let d = 6;
    let walk = |mean: &[f64], frames: usize, seed: u64| -> Vec<Vec<f64>> {
        let mut rng = Rng(seed);
        let mut pos = vec![0.0; d];
        (0..frames)
            .map(|_| {
                for p in pos.iter_mut() {
                    *p = 0.98 * *p + rng.normal();
                }
                mean.iter()
                    .zip(&pos)
                    .map(|(m, p)| m + p + 0.3 * rng.normal())
                    .collect()
            })
            .collect()
    };
    let means = [vec![0.0; d], vec![40.0; d], vec![-40.0; d]];
    let walks: Vec<Vec<Vec<f64>>> = means
        .iter()
        .enumerate()
        .map(|(k, mu)| walk(mu, 300, 70 + k as u64))
        .collect();
    // Taught: the first 150 frames of the first two classes' walks; tested: their rest, and
    // the third class's whole walk.
    let mut m = model(d);
    for (k, w) in walks[..2].iter().enumerate() {
        for x in &w[..150] {
            m.train(&format!("c{k}"), x, "s").unwrap();
        }
    }
    let mut rates = |cfg: &NoveltyConfig| -> (f64, f64) {
        let known = walks[..2]
            .iter()
            .flat_map(|w| &w[150..])
            .filter(|x| !m.novelty(x, Some(cfg), "later").unwrap().novel)
            .count();
        let unseen = walks[2]
            .iter()
            .filter(|x| m.novelty(x, Some(cfg), "unseen").unwrap().novel)
            .count();
        (known as f64 / 300.0, unseen as f64 / 300.0)
    };
    let (g_known, _) = rates(&gaussian());
    // The thesis preset's margin (1): these classes are trained without band shifts.
    let blocks = Config::thesis().novelty;
    let (b_known, b_unseen) = rates(&blocks);
    let class = NoveltyConfig {
        covariance: Covariance::Class,
        ..blocks
    };
    let (c_known, c_unseen) = rates(&class);
    // Measured: gaussian 0.58, blocks 0.94, class 1.0 of the later frames; every unseen one
    // rejected.
    assert!(g_known < 0.7, "gaussian accepts {g_known}");
    assert!(b_known > 0.9, "blocks accept {b_known}");
    assert_eq!(b_unseen, 1.0);
    assert!(
        c_known > 0.9 && c_unseen == 1.0,
        "class: {c_known} {c_unseen}"
    );
}

/// The vectors kept for calibration: at most the cap, oldest first, evenly spread over the
/// class's history; in the model file; after a merge, both sides' in order.
#[test]
fn kept_vectors_are_bounded_evenly_spread_and_saved() {
    let mut cfg = Config::thesis();
    cfg.features.orders = vec![0];
    cfg.novelty.retain = 8;
    let mut m = Model::new(cfg);
    for i in 0..20 {
        m.train("a", &[i as f64], "s").unwrap();
    }
    let r = &m.stats().classes[0].retained;
    assert_eq!(r.vectors, vec![0.0, 4.0, 8.0, 12.0, 16.0]);
    assert_eq!((r.kept, r.stride), (5, 4));
    // The next kept is 20 (a multiple of the stride): 21 more samples add 20, 24, ... 40.
    for i in 20..41 {
        m.train("a", &[i as f64], "s").unwrap();
    }
    let r = &m.stats().classes[0].retained;
    assert!(
        r.kept <= 8 && r.vectors.windows(2).all(|w| w[0] < w[1]),
        "{r:?}"
    );
    assert_eq!(r.vectors.first(), Some(&0.0));
    let back = Model::from_bytes(&m.to_bytes(), std::path::Path::new("k.vctx")).unwrap();
    assert_eq!(back.stats(), m.stats());
    // A merge appends the other side's vectors, then thins to the cap.
    let mut other = Model::new(m.config.clone());
    for i in 100..103 {
        other.train("a", &[i as f64], "s").unwrap();
    }
    let mut merged = m.clone();
    merged.merge(&other).unwrap();
    let r = &merged.stats().classes[0].retained;
    assert!(r.kept <= 8, "{r:?}");
    assert!(r.vectors.windows(2).all(|w| w[0] < w[1]), "{r:?}");
}
