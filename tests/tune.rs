//! `vctx tune` (issue 34): its block cross-validation against models trained the plain way,
//! its choice against the thesis preset on held-out data, and the command line.

mod common;
use common::{data, tempdir, vctx};
use std::path::PathBuf;
use vctx::config::{ClassifierConfig, Config, FeatureConfig, Shrinkage};
use vctx::tune::{Candidate, Objective, Settings};
use vctx::{CpuExtractor, Model};

fn items(set: &str) -> Vec<(PathBuf, String)> {
    vctx::app::dataset::load_labels(&data(set), true)
        .unwrap()
        .items
}

fn candidate(name: &str, features: FeatureConfig, classifier: ClassifierConfig) -> Candidate {
    Candidate {
        name: name.into(),
        features,
        classifier,
    }
}

/// Fold f's accuracy computed without tune: per class, its frames in order cut into blocks
/// b·n/folds .. (b+1)·n/folds; a model trained on every block but f (with the band-shifted
/// views where the classifier asks for them); block f's frames classified (their views two
/// bands down under the distance objective).
fn plain_fold_accuracy(
    items: &[(PathBuf, String)],
    c: &Candidate,
    folds: usize,
    f: usize,
    objective: Objective,
) -> f64 {
    let mut classes: Vec<&str> = Vec::new();
    for (_, l) in items {
        if !classes.contains(&l.as_str()) {
            classes.push(l);
        }
    }
    let cfg = Config {
        features: c.features.clone(),
        classifier: c.classifier.clone(),
        ..Config::default()
    };
    let mut ex = CpuExtractor::with_threads(&c.features, 1).unwrap();
    let mut model = Model::new(cfg);
    let mut held = Vec::new();
    for k in &classes {
        let idx: Vec<usize> = (0..items.len()).filter(|&i| items[i].1 == *k).collect();
        let n = idx.len();
        for (j, &i) in idx.iter().enumerate() {
            let img = vctx::image::load_gray(&items[i].0).unwrap();
            if j >= f * n / folds && j < (f + 1) * n / folds {
                held.push((img, *k));
            } else {
                let views = ex
                    .extract_shifts(&img, c.classifier.scale_shifts as usize)
                    .unwrap();
                model.train_samples(k, &views, "plain").unwrap();
            }
        }
    }
    let (mut right, mut tested) = (0, 0);
    for (img, k) in &held {
        let xs: Vec<Vec<f64>> = match objective {
            Objective::Same => vec![ex.extract(img).unwrap()],
            Objective::Distance => vec![ex.extract_shifts(img, 2).unwrap().remove(2)],
            Objective::Both => {
                let mut v = ex.extract_shifts(img, 2).unwrap();
                vec![v.remove(0), v.remove(1)]
            }
        };
        for x in xs {
            let d = model.classify(&x, c.classifier.mode, "held out").unwrap();
            right += (model.class_names()[d.class] == *k) as usize;
            tested += 1;
        }
    }
    right as f64 / tested as f64
}

#[test]
fn fold_scores_equal_models_trained_on_the_other_blocks() {
    let set = items("eval/distance/train");
    let folds = 4;
    let cands = vec![
        candidate(
            "thesis",
            FeatureConfig::thesis(),
            ClassifierConfig::thesis(),
        ),
        candidate(
            "default",
            FeatureConfig::default(),
            ClassifierConfig::default(),
        ),
        candidate(
            "thesis features, shrinkage auto",
            FeatureConfig::thesis(),
            ClassifierConfig {
                shrinkage: Shrinkage::Auto,
                ..ClassifierConfig::thesis()
            },
        ),
    ];
    for objective in [Objective::Same, Objective::Distance, Objective::Both] {
        let settings = Settings {
            objective,
            folds,
            threads: 1,
            candidates: Some(cands.clone()),
            ..Settings::default()
        };
        let report = vctx::tune::run(&set, &settings, |_, _| {}).unwrap();
        assert_eq!((report.frames, report.classes), (80, 8));
        assert_eq!(report.rows.len(), 3);
        for row in &report.rows {
            assert_eq!(row.folds.len(), folds, "{}", row.candidate.name);
            for (f, &got) in row.folds.iter().enumerate() {
                let want = plain_fold_accuracy(&set, &row.candidate, folds, f, objective);
                assert!(
                    (got - want).abs() < 1e-12,
                    "{} {objective:?} fold {f}: tune {got}, plain {want}",
                    row.candidate.name
                );
            }
            let mean = row.folds.iter().sum::<f64>() / folds as f64;
            assert!((row.accuracy.unwrap() - mean).abs() < 1e-12);
        }
        // Best first, and the same every run (the scores; features/s is a timing).
        let acc: Vec<f64> = report.rows.iter().map(|r| r.accuracy.unwrap()).collect();
        assert!(acc.windows(2).all(|w| w[0] >= w[1]), "{acc:?}");
        let again = vctx::tune::run(&set, &settings, |_, _| {}).unwrap();
        let scores = |r: &vctx::tune::Report| {
            r.rows
                .iter()
                .map(|r| (r.candidate.name.clone(), r.folds.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(scores(&report), scores(&again));
    }
}

#[test]
fn tune_refuses_what_it_cannot_score() {
    let set = items("textures/train");
    let run = |folds: usize, set: &[(PathBuf, String)]| {
        let s = Settings {
            folds,
            candidates: Some(vec![candidate(
                "thesis",
                FeatureConfig::thesis(),
                ClassifierConfig::thesis(),
            )]),
            ..Settings::default()
        };
        vctx::tune::run(set, &s, |_, _| {}).map(|_| ())
    };
    let e = run(1, &set).unwrap_err().to_string();
    assert!(e.contains("folds") && e.contains("2 to 20"), "{e}");
    let one: Vec<_> = set.iter().filter(|(_, l)| l == "brick").cloned().collect();
    let e = run(3, &one).unwrap_err().to_string();
    assert!(e.contains("at least 2 classes"), "{e}");
    let mut missing = set.clone();
    missing[4].0 = PathBuf::from("no/such/frame.png");
    let e = run(3, &missing).unwrap_err().to_string();
    assert!(e.contains("no/such/frame.png"), "{e}");
}

fn accuracy(config: &str, train: &str, test: &str) -> f64 {
    let (ok, out, err) = vctx(&[
        "eval",
        "--config",
        config,
        "--train",
        data(train).to_str().unwrap(),
        "--test",
        data(test).to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    let v = common::last_json(&out);
    v["accuracy"].as_f64().unwrap()
}

#[test]
fn the_command_line_writes_the_best_configuration_and_it_beats_the_thesis_on_held_out_frames() {
    let d = tempdir("tune");
    let best = d.join("best.toml");
    let (ok, out, err) = vctx(&[
        "tune",
        "--train",
        data("eval/same/train").to_str().unwrap(),
        "-o",
        best.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    let report = common::last_json(&out);
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), vctx::tune::candidates().len());
    assert_eq!(rows.len(), 72);
    let text = std::fs::read_to_string(&best).unwrap();
    // Every candidate is in the comment table; the file is a configuration.
    for r in rows {
        let name = r["candidate"]["name"].as_str().unwrap();
        assert!(text.contains(&format!("# {name} ")), "{name}");
    }
    let cfg = Config::from_file(&best).unwrap();
    assert_eq!(
        serde_json::to_value(&cfg.features).unwrap(),
        rows[0]["candidate"]["features"]
    );
    assert!(
        err.contains("best: ") && err.contains("72 candidates"),
        "{err}"
    );
    // Held out: the test windows come from the other half of each photo, never seen by tune.
    let thesis = d.join("thesis.toml");
    std::fs::write(&thesis, "preset = \"thesis\"\n").unwrap();
    let (tuned, plain) = (
        accuracy(best.to_str().unwrap(), "eval/same/train", "eval/same/test"),
        accuracy(
            thesis.to_str().unwrap(),
            "eval/same/train",
            "eval/same/test",
        ),
    );
    assert!(tuned >= plain + 0.1, "tuned {tuned} vs thesis {plain}");

    // A budget: how far a run gets is a timing (a fast machine scores more than the first
    // feature configuration in 10 ms), so only what holds on every machine is checked here;
    // the exact cut is `budget_zero_scores_the_first_feature_configuration_only`.
    let (ok, out, err) = vctx(&[
        "tune",
        "--train",
        data("textures/train").to_str().unwrap(),
        "--budget",
        "0.01",
        "--json",
        "--folds",
        "3",
    ]);
    assert!(ok, "{err}");
    let report = common::last_json(&out);
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 72);
    let per_features = vctx::tune::classifier_candidates().len();
    let scored = rows.iter().filter(|r| !r["accuracy"].is_null()).count();
    assert!(
        scored >= per_features && scored % per_features == 0,
        "{scored}"
    );
    for r in rows.iter().filter(|r| r["accuracy"].is_null()) {
        assert!(r["note"].as_str().unwrap().contains("time budget"), "{r}");
    }
    assert!(out.contains("# 6 bands concatenated"));
    assert_eq!(scored < 72, out.contains("time budget"));
    let (ok, _, err) = vctx(&[
        "tune",
        "--train",
        data("textures/train").to_str().unwrap(),
        "--folds",
        "30",
    ]);
    assert!(!ok && err.contains("folds"), "{err}");
}

#[test]
fn budget_zero_scores_the_first_feature_configuration_only() {
    let set = items("textures/train");
    let settings = Settings {
        folds: 3,
        threads: 1,
        budget: Some(std::time::Duration::ZERO),
        ..Settings::default()
    };
    let report = vctx::tune::run(&set, &settings, |_, _| {}).unwrap();
    let all = vctx::tune::candidates();
    assert_eq!(report.rows.len(), all.len());
    let first = &all[0].features;
    for row in &report.rows {
        let in_first = row.candidate.features == *first;
        assert_eq!(row.accuracy.is_some(), in_first, "{}", row.candidate.name);
        if !in_first {
            assert_eq!(
                row.note.as_deref(),
                Some("not scored: the time budget was spent")
            );
        }
    }
    let scored = report.rows.iter().filter(|r| r.accuracy.is_some()).count();
    assert_eq!(scored, vctx::tune::classifier_candidates().len());
}
