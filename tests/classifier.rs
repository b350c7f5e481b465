//! The linear Bayesian classifier: scikit-learn golden values, seeded Gaussian classes,
//! incremental training, merging, persistence and its errors (SPEC §4).

mod common;
use common::Rng;
use vctx::config::{Config, FeatureConfig, Mode, Priors};
use vctx::{Error, Model};

/// A configuration whose descriptor has `d` features (orders [0, 1] of 3x3 give 6, 5x5 14...).
fn model_with_dim(d: usize) -> Model {
    let features = match d {
        6 => FeatureConfig {
            orders: vec![0, 1],
            ..FeatureConfig::thesis()
        },
        35 => FeatureConfig::thesis(),
        _ => panic!("no configuration with {d} features in these tests"),
    };
    Model::new(Config {
        features,
        ..Config::thesis()
    })
}

/// Seeded Gaussian classes: means `spread` apart, unit noise, a large common offset.
fn blobs(d: usize, m: usize, per: usize, spread: f64, seed: u64) -> Vec<(usize, Vec<f64>)> {
    let mut r = Rng(seed);
    let means: Vec<Vec<f64>> = (0..m)
        .map(|_| (0..d).map(|_| 1e3 + spread * r.normal()).collect())
        .collect();
    let mut out = Vec::new();
    for i in 0..per * m {
        let k = i % m;
        out.push((k, means[k].iter().map(|mu| mu + r.normal()).collect()));
    }
    out
}

fn train_all(model: &mut Model, data: &[(usize, Vec<f64>)]) {
    for (i, (k, x)) in data.iter().enumerate() {
        model
            .train(&format!("c{k}"), x, &format!("sample {i}"))
            .unwrap();
    }
}

#[test]
fn projected_distances_equal_scikit_learns_times_the_dof_factor() {
    let g = common::json("lda_golden.json");
    let xs: Vec<Vec<f64>> = g["X"]
        .as_array()
        .unwrap()
        .iter()
        .map(common::floats)
        .collect();
    let ys: Vec<u64> = g["y"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let zs: Vec<Vec<f64>> = g["transform"]
        .as_array()
        .unwrap()
        .iter()
        .map(common::floats)
        .collect();
    let mut m = model_with_dim(6);
    for (i, (x, y)) in xs.iter().zip(&ys).enumerate() {
        m.train(&format!("k{y}"), x, &format!("row {i}")).unwrap();
    }
    let (n, classes) = (xs.len() as f64, 4.0);
    let factor = ((n - classes) / n).sqrt();
    let lda = m.lda().unwrap();
    let ours: Vec<Vec<f64>> = xs.iter().map(|x| lda.transform(x).unwrap()).collect();
    assert_eq!(ours[0].len(), 3, "q = M - 1 axes");
    let dist = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(u, v)| (u - v).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut worst: f64 = 0.0;
    for i in 0..xs.len() {
        for j in (i + 1..xs.len()).step_by(7) {
            let want = dist(&zs[i], &zs[j]) * factor;
            worst = worst.max((dist(&ours[i], &ours[j]) - want).abs() / want);
        }
    }
    assert!(worst < 1e-9, "relative distance error {worst}");
    // Each axis matches up to its sign (differences remove the different centring).
    for axis in 0..3 {
        let sign = ((ours[1][axis] - ours[0][axis]) / (zs[1][axis] - zs[0][axis])).signum();
        for i in 1..xs.len() {
            let want = sign * factor * (zs[i][axis] - zs[0][axis]);
            let got = ours[i][axis] - ours[0][axis];
            assert!(
                (got - want).abs() < 1e-9 * (1.0 + want.abs()),
                "axis {axis} sample {i}: {got} vs {want}"
            );
        }
    }
    // scikit-learn's predictions agree with ours in the transformed mode (empirical priors are
    // in the posterior, not the argmin, so compare where sklearn is confident: all of them here).
    let pred: Vec<u64> = g["predict"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let agree = xs
        .iter()
        .zip(&pred)
        .filter(|(x, p)| m.classify(x, Mode::Transformed, "x").unwrap().class as u64 == **p)
        .count();
    assert!(
        agree as f64 >= 0.95 * xs.len() as f64,
        "agreement {agree}/{}",
        xs.len()
    );
}

#[test]
fn separable_gaussian_classes_are_recognised_and_whitened() {
    let mut m = model_with_dim(35);
    let train = blobs(35, 5, 60, 4.0, 11);
    train_all(&mut m, &train);
    let test = blobs(35, 5, 40, 4.0, 11); // same means (same seed prefix), fresh noise below
    let test: Vec<(usize, Vec<f64>)> = {
        let mut r = Rng(999);
        test.into_iter()
            .map(|(k, x)| (k, x.iter().map(|v| v + 0.2 * r.normal()).collect()))
            .collect()
    };
    for mode in [Mode::Transformed, Mode::Complete, Mode::Euclidean] {
        let correct = test
            .iter()
            .filter(|(k, x)| m.classify(x, mode, "t").unwrap().class == *k)
            .count();
        assert!(
            correct as f64 >= 0.98 * test.len() as f64,
            "{mode}: {correct}/{}",
            test.len()
        );
    }
    // Tᵀ W T = I with W the pooled covariance S_w / (N − M), computed here from the samples.
    let d = 35;
    let mut means = vec![vec![0.0; d]; 5];
    let mut counts = [0.0; 5];
    for (k, x) in &train {
        counts[*k] += 1.0;
        for i in 0..d {
            means[*k][i] += x[i];
        }
    }
    for k in 0..5 {
        for v in means[k].iter_mut() {
            *v /= counts[k];
        }
    }
    let lda = m.lda().unwrap();
    let t = lda.axes().unwrap();
    let q = t.ncols();
    assert_eq!(q, 4);
    let proj: Vec<Vec<f64>> = train
        .iter()
        .map(|(k, x)| {
            (0..q)
                .map(|a| (0..d).map(|i| t[(i, a)] * (x[i] - means[*k][i])).sum())
                .collect()
        })
        .collect();
    let dof = train.len() as f64 - 5.0;
    for a in 0..q {
        for b in 0..q {
            let c: f64 = proj.iter().map(|p| p[a] * p[b]).sum::<f64>() / dof;
            let want = if a == b { 1.0 } else { 0.0 };
            assert!((c - want).abs() < 1e-8, "TᵀWT[{a}][{b}] = {c}");
        }
    }
    // Posteriors sum to one and favour the chosen class.
    let dec = m.classify(&test[0].1, Mode::Transformed, "t").unwrap();
    assert!((dec.posteriors.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert_eq!(vctx::classify::lda::argmin(&dec.distances), dec.class);
    let best = dec.posteriors.iter().cloned().fold(0.0, f64::max);
    assert_eq!(dec.posteriors[dec.class], best);
}

#[test]
fn uniform_priors_change_posteriors_not_distances() {
    let data = blobs(6, 3, 30, 0.7, 5);
    let mut a = model_with_dim(6);
    // unbalanced: drop most of class 2
    let unbalanced: Vec<_> = data
        .iter()
        .enumerate()
        .filter(|(i, (k, _))| *k != 2 || i % 5 == 0)
        .map(|(_, s)| s.clone())
        .collect();
    train_all(&mut a, &unbalanced);
    let mut b = a.clone();
    b.config.classifier.priors = Priors::Uniform;
    let mut b = Model::from_bytes(&b.to_bytes(), std::path::Path::new("b")).unwrap();
    let x = &data[2].1;
    let (da, db) = (
        a.classify(x, Mode::Transformed, "x").unwrap(),
        b.classify(x, Mode::Transformed, "x").unwrap(),
    );
    assert_eq!(da.distances, db.distances);
    assert!(
        (da.posteriors[2] - db.posteriors[2]).abs() > 1e-6,
        "{:?} vs {:?}",
        da.posteriors,
        db.posteriors
    );
}

fn assert_same_classifier(a: &mut Model, b: &mut Model, probes: &[(usize, Vec<f64>)]) {
    for (_, x) in probes.iter().take(20) {
        for mode in [Mode::Transformed, Mode::Complete, Mode::Euclidean] {
            let (da, db) = (
                a.classify(x, mode, "p").unwrap(),
                b.classify(x, mode, "p").unwrap(),
            );
            assert_eq!(da.class, db.class);
            for (u, v) in da.distances.iter().zip(&db.distances) {
                assert!(
                    (u - v).abs() <= 1e-8 * v.abs().max(1.0),
                    "{mode}: {u} vs {v}"
                );
            }
        }
    }
}

#[test]
fn continued_training_and_merging_equal_one_shot_training() {
    let data = blobs(6, 3, 40, 2.0, 21);
    let mut once = model_with_dim(6);
    train_all(&mut once, &data);
    // continue: half, save, load, the other half
    let dir = std::env::temp_dir().join(format!("vctx-cont-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.vctx");
    let mut first = model_with_dim(6);
    train_all(&mut first, &data[..50]);
    first.save(&path).unwrap();
    let mut cont = Model::load(&path).unwrap();
    train_all(&mut cont, &data[50..]);
    assert_same_classifier(&mut once, &mut cont, &data);
    // merge two shards trained separately (different shifts: their first samples)
    let mut a = model_with_dim(6);
    train_all(&mut a, &data[..70]);
    let mut b = model_with_dim(6);
    train_all(&mut b, &data[70..]);
    a.merge(&b).unwrap();
    assert_eq!(a.stats().total(), 120);
    assert_same_classifier(&mut once, &mut a, &data);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn model_files_round_trip_and_reject_damage() {
    let dir = std::env::temp_dir().join(format!("vctx-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let data = blobs(6, 3, 20, 2.0, 31);
    let mut m = model_with_dim(6);
    train_all(&mut m, &data);
    let path = dir.join("m.vctx");
    m.save(&path).unwrap();
    let mut back = Model::load(&path).unwrap();
    assert_eq!(back.to_bytes(), m.to_bytes());
    assert_eq!(back.config, m.config);
    assert_same_classifier(&mut m, &mut back, &data);

    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 7, 20, bytes.len() / 2, bytes.len() - 1] {
        let e = Model::from_bytes(&bytes[..cut], &path).unwrap_err();
        assert!(matches!(e, Error::Model { .. }), "cut at {cut}: {e}");
    }
    for pos in [9, 30, bytes.len() / 2, bytes.len() - 20] {
        let mut flipped = bytes.clone();
        flipped[pos] ^= 0x10;
        assert!(
            Model::from_bytes(&flipped, &path).is_err(),
            "bit flip at {pos} accepted"
        );
    }
    // A failed save leaves the previous model intact (a save over a folder cannot rename; the
    // full-disk case is in tests/faults.rs).
    let mut other = model_with_dim(6);
    train_all(&mut other, &data[..10]);
    let blocked = dir.join("blocked.vctx");
    std::fs::create_dir_all(blocked.join("x")).unwrap();
    assert!(other.save(&blocked).is_err());
    assert!(blocked.join("x").is_dir(), "the folder is untouched");
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
    assert_eq!(std::fs::read(&path).unwrap(), bytes, "old model untouched");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn classifier_errors() {
    let data = blobs(6, 2, 10, 2.0, 41);
    let mut one = model_with_dim(6);
    for (i, (_, x)) in data.iter().enumerate().take(5) {
        one.train("only", x, &format!("s{i}")).unwrap();
    }
    let e = one
        .classify(&data[0].1, Mode::Transformed, "x")
        .unwrap_err();
    assert_eq!(
        e.to_string().split(" (").next().unwrap(),
        "need at least 2 trained classes, have 1"
    );
    assert!(one.classify(&data[0].1, Mode::Complete, "x").is_err());
    // the euclidean mode works with one class
    assert_eq!(
        one.classify(&data[0].1, Mode::Euclidean, "x")
            .unwrap()
            .class,
        0
    );
    // N <= M
    let mut tiny = model_with_dim(6);
    tiny.train("a", &data[0].1, "s0").unwrap();
    tiny.train("b", &data[1].1, "s1").unwrap();
    let e = tiny
        .classify(&data[0].1, Mode::Transformed, "x")
        .unwrap_err();
    assert!(e.to_string().contains("more samples than classes"), "{e}");
    // NaN / inf features and wrong lengths are rejected, naming the source
    let mut bad = data[0].1.clone();
    bad[3] = f64::NAN;
    let e = one.train("only", &bad, "frame7.png").unwrap_err();
    assert!(
        e.to_string().contains("frame7.png") && e.to_string().contains("NaN"),
        "{e}"
    );
    bad[3] = f64::INFINITY;
    assert!(one
        .classify(&bad, Mode::Euclidean, "frame8.png")
        .unwrap_err()
        .to_string()
        .contains("frame8.png"));
    assert!(matches!(
        one.train("only", &[1.0, 2.0], "short"),
        Err(Error::Length { .. })
    ));
    // models with other feature configurations do not merge
    let mut other = model_with_dim(35);
    assert!(other.merge(&one).is_err());
}

/// SPEC §4.2 on ill-conditioned features: vctx's own features of the eval images under a Gauss
/// octave pyramid (raw within-class eigenvalues spread over more than 12 decades) and the
/// default configuration, with enough samples and with N − M < D. scikit-learn's svd solver
/// (its rank tolerance set to numpy's) is the reference: same rank, the same decisions, and
/// distances in a constant ratio (sqrt((N − M) / N) for the eigen solver; 1 for the svd
/// solver, which whitens with S_w / (N − M) as SPEC §4.2 does). shrinkage = "auto" gives
/// sklearn's OAS of the standardised class-centred samples.
#[test]
fn lda_matches_sklearn_on_ill_conditioned_features() {
    use vctx::config::Shrinkage;
    let golden = common::json("lda_ill_golden.json");
    for case in golden["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        // The golden values were computed for the thesis preset's classifier (the defaults then).
        let text = format!("preset = \"thesis\"\n{}", case["config"].as_str().unwrap());
        let mut cfg = Config::from_toml(&text, name).unwrap();
        let mut ex = vctx::CpuExtractor::with_threads(&cfg.features, 1).unwrap();
        let mut feat = |p: &serde_json::Value| {
            let img = vctx::image::load_gray(&common::data(p.as_str().unwrap())).unwrap();
            ex.extract(&img).unwrap()
        };
        let train: Vec<Vec<f64>> = case["train"]
            .as_array()
            .unwrap()
            .iter()
            .map(&mut feat)
            .collect();
        let test: Vec<Vec<f64>> = case["test"]
            .as_array()
            .unwrap()
            .iter()
            .map(&mut feat)
            .collect();
        let labels = case["train_labels"].as_array().unwrap();
        let mut m = Model::new(cfg.clone());
        for (x, l) in train.iter().zip(labels) {
            m.train(l.as_str().unwrap(), x, "train").unwrap();
        }
        let lda = m.lda().unwrap();
        assert_eq!(
            lda.rank as u64,
            case["rank"].as_u64().unwrap(),
            "{name}: rank"
        );
        let names = m.class_names();
        let classes: Vec<&str> = case["classes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let mut ratios = Vec::new();
        for (i, x) in test.iter().enumerate() {
            let d = m.classify(x, Mode::Transformed, "test").unwrap();
            let want = case["predict"][i].as_str().unwrap();
            assert_eq!(names[d.class], want, "{name}: test sample {i}");
            for (k, c) in classes.iter().enumerate() {
                let j = names.iter().position(|n| n == c).unwrap();
                ratios.push(d.distances[j] / case["distances"][i][k].as_f64().unwrap());
            }
        }
        // sqrt((N − M) / N); to rounding, which grows with the eigenvalue spread.
        let (n, mm) = (train.len() as f64, classes.len() as f64);
        let c = ((n - mm) / n).sqrt();
        let worst = ratios
            .iter()
            .map(|r| (r / c - 1.0).abs())
            .fold(0.0, f64::max);
        eprintln!("{name}: distance ratio / sqrt((N-M)/N) - 1 up to {worst:e}");
        // Measured: 1e-4 on the Gauss features with all samples (eigenvalues over 13 decades),
        // 5e-8 and below on the others.
        let tol = match name {
            "gauss_3_16_per_class" => 5e-4,
            _ => 1e-6,
        };
        assert!(worst < tol, "{name}: distances off sklearn's by {worst}");
        assert!(
            case["raw_eigen_spread"].as_f64().unwrap() > 1e12
                || !name.ends_with("_16_per_class")
                || name.starts_with("default"),
            "{name}"
        );
        // shrinkage = "auto": OAS of the correlations, as sklearn on the standardised data.
        cfg.classifier.shrinkage = Shrinkage::Auto;
        let mut auto = Model::new(cfg);
        for (x, l) in train.iter().zip(labels) {
            auto.train(l.as_str().unwrap(), x, "train").unwrap();
        }
        let a = auto.lda().unwrap().shrinkage;
        let want = case["oas"].as_f64().unwrap();
        assert!(
            (a - want).abs() < 1e-9 * want.max(1e-3),
            "{name}: OAS {a} vs {want}"
        );
    }
}

/// A model file of format 2 (one shift for all classes, stored before them) loads into the
/// per-class form of format 3 with the same statistics, and classifies the same.
#[test]
fn a_format_2_model_file_loads_with_the_same_statistics() {
    let mut m = model_with_dim(6);
    train_all(&mut m, &blobs(6, 3, 12, 1.0, 21));
    let s = m.stats();
    let d = s.dim();
    let r = s.reference().unwrap().to_vec();
    // The version-2 layout: header with has_shift, data = shift, then per class sum and
    // scatter about that shift.
    let v3 = m.to_bytes();
    let u64_at = |o: usize| u64::from_le_bytes(v3[o..o + 8].try_into().unwrap()) as usize;
    let hlen = u64_at(12);
    let mut header: serde_json::Value = serde_json::from_slice(&v3[20..20 + hlen]).unwrap();
    header["has_shift"] = serde_json::json!(true);
    for c in header["classes"].as_array_mut().unwrap() {
        c.as_object_mut().unwrap().remove("retained");
    }
    let mut data: Vec<f64> = r.clone();
    for c in &s.classes {
        let mut about_r = c.clone();
        about_r.reshift(&r);
        data.extend(&about_r.sum);
        data.extend(&about_r.scatter);
    }
    let h = serde_json::to_vec(&header).unwrap();
    let mut v2 = b"VCTXMDL\0".to_vec();
    v2.extend_from_slice(&2u32.to_le_bytes());
    v2.extend_from_slice(&(h.len() as u64).to_le_bytes());
    v2.extend_from_slice(&h);
    v2.extend_from_slice(&((data.len() * 8) as u64).to_le_bytes());
    for v in &data {
        v2.extend_from_slice(&v.to_le_bytes());
    }
    let mut f: u64 = 0xcbf2_9ce4_8422_2325;
    for b in &v2 {
        f ^= *b as u64;
        f = f.wrapping_mul(0x0100_0000_01b3);
    }
    v2.extend_from_slice(&f.to_le_bytes());
    let mut old = Model::from_bytes(&v2, std::path::Path::new("v2.vctx")).unwrap();
    assert_eq!(old.class_names(), m.class_names());
    for (a, b) in old.stats().classes.iter().zip(&s.classes) {
        assert_eq!(a.count, b.count);
        let (ma, mb) = (a.mean(), b.mean());
        let (e, i) = common::max_rel_err(&ma, &mb, 1e-12);
        assert!(e < 1e-12, "{}: mean {i} off by {e}", a.name);
        assert_eq!(a.shift, r, "format 2 classes keep the one shift");
        assert_eq!(a.scatter.len(), d * (d + 1) / 2);
    }
    let probes = blobs(6, 3, 4, 1.0, 99);
    assert_same_classifier(&mut old, &mut m, &probes);
}
