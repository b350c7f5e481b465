//! On-line unsupervised learning (SPEC §5) and temporal stabilisation (SPEC §6).

mod common;
use common::Rng;
use vctx::config::{ClusterBorder, ClusterConfig, Config, FeatureConfig, Update};
use vctx::{Model, Stabilizer};

/// A model over 6 features (3x3 orders 0 and 1).
fn model6() -> Model {
    Model::new(Config {
        features: FeatureConfig {
            orders: vec![0, 1],
            ..FeatureConfig::thesis()
        },
        ..Config::thesis()
    })
}

/// Five well-separated Gaussian contexts in 6-D (unit noise, a large common offset): 0..2
/// close together, 3 and 4 far from them.
fn means() -> Vec<Vec<f64>> {
    let at = |a: f64, b: f64| {
        let mut v = vec![1e3; 6];
        v[0] += a;
        v[1] += b;
        v
    };
    vec![
        at(0.0, 0.0),
        at(10.0, 0.0),
        at(0.0, 10.0),
        at(40.0, 40.0),
        at(-40.0, 0.0),
    ]
}

fn sample(r: &mut Rng, mean: &[f64]) -> Vec<f64> {
    mean.iter().map(|m| m + r.normal()).collect()
}

/// The pretrained model: 20 samples of each of contexts 0..2, named "p0".."p2".
fn pretrained(seed: u64) -> Model {
    let mut m = model6();
    let mut r = Rng(seed);
    let mu = means();
    for i in 0..60 {
        let k = i % 3;
        m.train(&format!("p{k}"), &sample(&mut r, &mu[k]), "pretrain")
            .unwrap();
    }
    m
}

/// A stream of blocks: `per` consecutive samples of each context in `order`.
fn stream(order: &[usize], per: usize, seed: u64) -> Vec<(usize, Vec<f64>)> {
    let mut r = Rng(seed);
    let mu = means();
    let mut out = Vec::new();
    for &k in order {
        for _ in 0..per {
            out.push((k, sample(&mut r, &mu[k])));
        }
    }
    out
}

fn cfg(border: ClusterBorder, sigmas: f64, update: Update) -> ClusterConfig {
    ClusterConfig {
        border,
        within_sigmas: sigmas,
        update,
    }
}

/// Clusters a stream; returns (true context, assigned class name, new) per sample.
fn run(m: &mut Model, s: &[(usize, Vec<f64>)], c: &ClusterConfig) -> Vec<(usize, String, bool)> {
    s.iter()
        .enumerate()
        .map(|(i, (k, x))| {
            let r = m.cluster(x, c, &format!("sample {i}")).unwrap();
            assert_eq!(
                r.distances.len(),
                if r.new {
                    m.class_names().len() - 1
                } else {
                    m.class_names().len()
                }
            );
            (*k, m.class_names()[r.class].clone(), r.new)
        })
        .collect()
}

#[test]
fn between_border_finds_exactly_the_two_unseen_contexts() {
    let mut m = pretrained(1);
    let s = stream(&[0, 3, 1, 4, 2, 3, 0, 4], 10, 2);
    let out = run(&mut m, &s, &cfg(ClusterBorder::Between, 2.0, Update::All));
    assert_eq!(m.class_names(), ["p0", "p1", "p2", "3", "4"]);
    // Every sample lands in its own context's class, and only the first of 3 and 4 are new.
    let expect = ["p0", "p1", "p2", "3", "4"];
    for (i, (k, class, new)) in out.iter().enumerate() {
        assert_eq!(class, expect[*k], "sample {i} of context {k}");
        assert_eq!(*new, i == 10 || i == 30, "sample {i} new flag");
    }
    // update = all trained every sample into its class.
    let counts: Vec<u64> = m.stats().classes.iter().map(|c| c.count).collect();
    assert_eq!(counts, [40, 30, 30, 20, 20]);
}

#[test]
fn within_border_with_small_sigmas_creates_many_more_classes() {
    let order = [0, 3, 1, 4, 2, 3, 0, 4];
    let count = |border, sigmas| {
        let mut m = pretrained(1);
        m.config.classifier.max_classes = 200;
        run(
            &mut m,
            &stream(&order, 10, 2),
            &cfg(border, sigmas, Update::All),
        );
        m.class_names().len()
    };
    let between = count(ClusterBorder::Between, 2.0);
    let within_small = count(ClusterBorder::Within, 0.0);
    let within_wide = count(ClusterBorder::Within, 8.0);
    assert_eq!(between, 5);
    assert!(
        within_small >= 3 * between,
        "within, 0 sigmas: {within_small} classes vs between {between}"
    );
    assert!(
        within_wide < within_small,
        "wider borders give fewer classes: {within_wide} vs {within_small}"
    );
}

#[test]
fn none_border_never_creates_a_class() {
    let mut m = pretrained(3);
    let out = run(
        &mut m,
        &stream(&[3, 4], 5, 4),
        &cfg(ClusterBorder::None, 2.0, Update::All),
    );
    assert!(out.iter().all(|(_, _, new)| !new));
    assert_eq!(m.class_names().len(), 3);
}

#[test]
fn update_new_leaves_explicitly_trained_classes_unchanged() {
    let mut m = pretrained(5);
    let before = m.stats().classes.clone();
    let s = stream(&[0, 3, 1, 3, 2], 8, 6);
    let out = run(&mut m, &s, &cfg(ClusterBorder::Between, 2.0, Update::New));
    assert_eq!(m.class_names().len(), 4);
    for (k, b) in before.iter().enumerate() {
        // Bit for bit: counts, sums, scatters.
        assert_eq!(&m.stats().classes[k], b, "explicit class {k} changed");
    }
    // The clustered class took all 16 of its samples.
    assert!(m.stats().classes[3].clustered);
    assert_eq!(m.stats().classes[3].count, 16);
    // Samples of the explicit classes were still assigned to them.
    assert!(out
        .iter()
        .filter(|(k, _, _)| *k < 3)
        .all(|(k, c, _)| *c == format!("p{k}")));
    // update = all, same stream: the explicit classes grow.
    let mut m2 = pretrained(5);
    run(&mut m2, &s, &cfg(ClusterBorder::Between, 2.0, Update::All));
    assert_eq!(m2.stats().classes[0].count, 28);
}

#[test]
fn bootstrap_from_an_empty_model() {
    let mut m = model6();
    let s = stream(&[0, 3], 40, 7);
    let c = cfg(ClusterBorder::Between, 2.0, Update::All);
    // The first sample founds class "0"; nothing to compare with.
    let r = m.cluster(&s[0].1, &c, "first").unwrap();
    assert!(r.new && r.class == 0 && r.distances.is_empty() && r.distance.is_infinite());
    assert_eq!(m.class_names(), ["0"]);
    // A one-sample class has zero spread: a different sample founds the next class.
    let r = m.cluster(&s[1].1, &c, "second").unwrap();
    assert!(r.new && r.border == 0.0, "{r:?}");
    assert_eq!(m.class_names(), ["0", "1"]);

    // The thesis's way: extra views into each new class, then one class clusters by the
    // Mahalanobis within rule under α = max(α, 0.1). The covariance of one class must be
    // estimated from many more samples than features (here 30 for 6), or new samples of the
    // same context look far (the estimate overfits its own samples).
    let mut m = model6();
    m.cluster(&s[0].1, &c, "first").unwrap();
    for (i, (_, x)) in s[1..30].iter().enumerate() {
        m.train_index(0, x, &format!("extra {i}")).unwrap();
    }
    let r = m.cluster(&s[30].1, &c, "same context").unwrap();
    assert!(!r.new, "{r:?}");
    assert_eq!(r.space, vctx::Space::Whitened);
    assert!(r.border > 0.0 && r.distance < r.border);
    // The bootstrap metric is the Mahalanobis distance under the shrunk class covariance.
    let lda = vctx::Lda::fit(
        m.stats(),
        &m.config.classifier,
        vctx::classify::cluster::BOOTSTRAP_SHRINKAGE,
    )
    .unwrap();
    let d = lda.whitened_distances(&s[31].1, "probe").unwrap().unwrap();
    let probe = m.cluster_distances(&s[31].1, "probe").unwrap();
    assert!(
        (probe[0] - d[0]).abs() < 1e-9 * d[0],
        "{} vs {}",
        probe[0],
        d[0]
    );
    // A far context founds class "1"; from then on the LDA space is used.
    let r = m.cluster(&s[40].1, &c, "far").unwrap();
    assert!(r.new && r.class == 1, "{r:?}");
    for (i, (_, x)) in s[41..45].iter().enumerate() {
        m.train_index(1, x, &format!("extra {i}")).unwrap();
    }
    let r = m.cluster(&s[50].1, &c, "far again").unwrap();
    assert_eq!(
        (r.class, r.new, r.space),
        (1, false, vctx::Space::Discriminant)
    );
}

#[test]
fn within_border_is_the_chi_approximation_of_the_class_spread() {
    // With the LDA space of 3 classes (q = 2), the within border of a class is
    // ρ (1 + σ / sqrt(2q)), ρ² the mean squared distance of its own samples to its prototype.
    let mut m = model6();
    let mut r = Rng(9);
    let mu = means();
    let mut samples: Vec<Vec<Vec<f64>>> = vec![Vec::new(); 3];
    for i in 0..90 {
        let k = i % 3;
        let x = sample(&mut r, &mu[k]);
        m.train(&format!("p{k}"), &x, "t").unwrap();
        samples[k].push(x);
    }
    let lda = m.lda().unwrap().clone();
    for (k, own) in samples.iter().enumerate() {
        let msq: f64 = own
            .iter()
            .map(|x| {
                lda.space_distances(x, vctx::Space::Discriminant, "s")
                    .unwrap()[k]
                    .powi(2)
            })
            .sum::<f64>()
            / own.len() as f64;
        let rho = lda
            .class_rms(m.stats(), k, vctx::Space::Discriminant)
            .unwrap();
        assert!(
            (rho * rho - msq).abs() < 1e-9 * msq,
            "class {k}: {rho}² vs {msq}"
        );
        let b = lda
            .within_border(m.stats(), k, vctx::Space::Discriminant, 2.0)
            .unwrap();
        assert!((b - rho * (1.0 + 2.0 / 2.0)).abs() < 1e-12 * b);
        // Raw and whitened spaces too.
        for space in [vctx::Space::Raw, vctx::Space::Whitened] {
            let msq: f64 = own
                .iter()
                .map(|x| lda.space_distances(x, space, "s").unwrap()[k].powi(2))
                .sum::<f64>()
                / own.len() as f64;
            let rho = lda.class_rms(m.stats(), k, space).unwrap();
            assert!((rho * rho - msq).abs() < 1e-8 * msq, "{space:?} class {k}");
        }
    }
    // The between border: mean distance from a prototype to the others.
    let p = lda.prototypes();
    let dist = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let want = (dist(&p[0], &p[1]) + dist(&p[0], &p[2])) / 2.0;
    assert!((lda.between_border(0, vctx::Space::Discriminant) - want).abs() < 1e-12 * want);
}

#[test]
fn max_classes_caps_clustering_without_failing() {
    let mut m = pretrained(1);
    m.config.classifier.max_classes = 3;
    let s = stream(&[3], 1, 2);
    let before = m.stats().clone();
    // A sample beyond the border, with no room for a class: assigned to its nearest class,
    // flagged capped, not trained.
    let c = m
        .cluster(
            &s[0].1,
            &cfg(ClusterBorder::Between, 2.0, Update::All),
            "far.png",
        )
        .unwrap();
    assert!(c.capped && !c.new && !c.trained, "{c:?}");
    assert!(c.distance > c.border);
    assert_eq!(c.class, vctx::classify::lda::argmin(&c.distances));
    assert_eq!(m.stats(), &before);
    // The streaming clusterer counts them, with the novelty border too.
    let mut cl = vctx::Clusterer::new(
        cfg(ClusterBorder::Novelty, 2.0, Update::All),
        vctx::config::NoveltyConfig {
            persist: 2,
            ..gaussian()
        },
        0,
    )
    .unwrap();
    let far = stream(&[3], 4, 3);
    let mut statuses = Vec::new();
    for (i, (_, x)) in far.iter().enumerate() {
        for d in cl.push(&mut m, i, x.clone(), "far").unwrap() {
            statuses.push((d.id, d.status));
        }
    }
    use vctx::Status::{Capped, Pending};
    assert_eq!(
        statuses,
        [
            (0, Pending),
            (0, Capped),
            (1, Capped),
            (2, Pending),
            (2, Capped),
            (3, Capped)
        ]
    );
    assert_eq!(cl.capped, 4);
    assert_eq!(m.stats(), &before);
}

#[test]
fn one_outlier_frame_does_not_flip_the_stable_class() {
    let mut st = Stabilizer::new(0.2).unwrap();
    for _ in 0..10 {
        assert_eq!(st.update(&[1.0, 3.0]), Some(0));
    }
    // One frame nearer class 1, then back.
    assert_eq!(st.update(&[3.0, 1.0]), Some(0));
    for _ in 0..5 {
        assert_eq!(st.update(&[1.0, 3.0]), Some(0));
    }
}

#[test]
fn a_sustained_change_flips_after_the_delay_beta_gives() {
    for (beta, delay) in [(0.2, 4), (0.1, 7), (0.05, 14), (0.5, 2), (0.6, 1), (1.0, 1)] {
        assert_eq!(Stabilizer::flip_delay(beta), delay, "beta {beta}");
        let mut st = Stabilizer::new(beta).unwrap();
        for _ in 0..200 {
            st.update(&[1.0, 3.0]);
        }
        let mut flipped_at = None;
        for n in 1..=40 {
            if st.update(&[3.0, 1.0]) == Some(1) && flipped_at.is_none() {
                flipped_at = Some(n);
            }
        }
        assert_eq!(flipped_at, Some(delay), "beta {beta}");
    }
}

#[test]
fn stabiliser_classes_appearing_mid_stream_and_bad_beta() {
    let mut st = Stabilizer::new(0.2).unwrap();
    st.update(&[2.0]);
    st.update(&[2.0, f64::INFINITY]);
    // Class 1 gets its first finite distance: it starts there, unfiltered.
    st.update(&[2.0, 0.5]);
    assert_eq!(st.filtered(), &[2.0, 0.5]);
    assert_eq!(st.stable(), Some(1));
    st.update(&[2.0, 0.5, 0.1]);
    assert_eq!(st.filtered()[2], 0.1);
    // β = Δt / τ, clamped to 1.
    assert!((Stabilizer::from_time(0.04, 0.2).unwrap().beta() - 0.2).abs() < 1e-15);
    assert_eq!(Stabilizer::from_time(1.0, 0.2).unwrap().beta(), 1.0);
    for bad in [0.0, -0.1, 1.5, f64::NAN] {
        let e = Stabilizer::new(bad).unwrap_err().to_string();
        assert!(e.contains("0 < beta <= 1"), "{e}");
    }
    assert!(Stabilizer::from_time(0.0, 1.0).is_err());
    assert_eq!(Stabilizer::new(0.3).unwrap().stable(), None);
}

#[test]
fn novelty_border_founds_one_class_per_persistent_run() {
    let mut m = pretrained(1);
    let mut s = stream(&[0, 1, 3, 2], 12, 7);
    // One odd frame inside context 0's block: novel alone, never a class.
    let odd: Vec<f64> = s[4].1.iter().map(|v| v + 40.0).collect();
    s[4].1 = odd;
    let c = cfg(ClusterBorder::Novelty, 2.0, Update::All);
    let mut cl = vctx::Clusterer::new(c, gaussian(), 0).unwrap();
    let mut out = vec![None; s.len()];
    for (i, (_, x)) in s.iter().enumerate() {
        for d in cl.push(&mut m, i, x.clone(), "s").unwrap() {
            let id = d.id;
            out[id] = Some(d);
        }
    }
    for d in cl.finish() {
        let id = d.id;
        out[id] = Some(d);
    }
    let out: Vec<_> = out.into_iter().map(Option::unwrap).collect();
    use vctx::Status::*;
    assert_eq!(m.class_names().len(), 4, "one class founded");
    assert_eq!(out[4].status, Novel);
    assert!(!out[4].trained);
    // Context 3 (frames 24..36): its first `persist` frames found class 3 together.
    assert_eq!(
        out[24..27]
            .iter()
            .map(|d| (d.status, d.new, d.class))
            .collect::<Vec<_>>(),
        [
            (Founded, true, Some(3)),
            (Founded, false, Some(3)),
            (Founded, false, Some(3))
        ]
    );
    for (i, d) in out.iter().enumerate() {
        // Contexts 0-2 are classes p0-p2 (indices 0-2); context 3 founded class 3.
        let want = s[i].0;
        if i != 4 {
            assert_eq!(d.class, Some(want), "frame {i}: {d:?}");
            assert!(matches!(d.status, Known | Founded), "frame {i}: {d:?}");
        }
    }
    // The founding frames were trained, and every known frame within train_within (0.5) x
    // the threshold; the others, and the odd one, were not.
    for (i, d) in out.iter().enumerate() {
        let inside = d.novelty.is_some_and(|(s, t)| s <= 0.5 * t);
        let want = d.status == Founded || (d.status == Known && inside);
        assert_eq!(d.trained, want, "frame {i}: {d:?}");
    }
    let trained = out.iter().filter(|d| d.trained).count() as u64;
    assert!(trained > 30 && trained < 47, "{trained}");
    assert_eq!(m.stats().total(), 60 + trained);
}

/// Clusters `xs` as one stream, applying merges to the earlier decisions as a caller does.
fn decide(
    m: &mut Model,
    nov: vctx::config::NoveltyConfig,
    xs: &[Vec<f64>],
) -> Vec<vctx::Decided<usize>> {
    decide_as(m, nov, xs, Update::New)
}

/// [`decide`] under another update mode.
fn decide_as(
    m: &mut Model,
    nov: vctx::config::NoveltyConfig,
    xs: &[Vec<f64>],
    update: Update,
) -> Vec<vctx::Decided<usize>> {
    let c = cfg(ClusterBorder::Novelty, 2.0, update);
    let mut cl = vctx::Clusterer::new(c, nov, 0).unwrap();
    let mut out: Vec<Option<vctx::Decided<usize>>> = vec![None; xs.len()];
    let take = |d: vctx::Decided<usize>, out: &mut Vec<Option<vctx::Decided<usize>>>| {
        vctx::classify::record(out, d)
    };
    for (i, x) in xs.iter().enumerate() {
        for d in cl.push(m, i, x.clone(), "s").unwrap() {
            take(d, &mut out);
        }
    }
    for d in cl.finish() {
        take(d, &mut out);
    }
    out.into_iter().map(Option::unwrap).collect()
}

/// Context 0's mean moved by `a` along feature 2 (no other context lies that way).
fn along(a: f64) -> Vec<f64> {
    let mut x = means()[0].clone();
    x[2] += a;
    x
}

/// Context 0's mean stepping out along feature 2 by 0.25 a frame, up to (not including) `b`.
fn steps_to(b: f64) -> Vec<Vec<f64>> {
    (0..)
        .map(|i| 0.25 * i as f64)
        .take_while(|&v| v < b)
        .map(along)
        .collect()
}

#[test]
fn hold_keeps_a_drifting_stream_in_its_class_and_a_jump_does_not() {
    use vctx::Status::*;
    // No cap on the hold's length here (hold_frames_ends_a_hold_that_lasts checks it).
    let nov = vctx::config::NoveltyConfig {
        hold_frames: 1000,
        ..gaussian()
    };
    let mut m = pretrained(1);
    let t = m.novelty_test(&nov).unwrap().clone();
    let t2 = |x: &[f64]| t.statistics(x)[0].1;
    // A camera drifting slowly out of context 0 (steps far below the threshold).
    let drift: Vec<Vec<f64>> = (0..80).map(|i| along(0.25 * i as f64)).collect();
    // update = "new": the taught classes are not trained, so the test stays the same.
    let out = decide(&mut m, nov.clone(), &drift);
    let first_out = drift
        .iter()
        .position(|x| t2(x) > nov.hold * t.threshold)
        .unwrap();
    for (i, (d, x)) in out.iter().zip(&drift).enumerate().take(first_out) {
        let want = if t2(x) <= t.threshold { Known } else { Held };
        assert_eq!((d.status, d.class), (want, Some(0)), "frame {i}: {d:?}");
    }
    assert!(out[..first_out].iter().any(|d| d.status == Held));
    // Beyond hold x threshold the drift is novel: its first `persist` frames found a class.
    for d in &out[first_out..first_out + 3] {
        assert_eq!((d.status, d.class), (Founded, Some(3)), "{d:?}");
    }
    assert_eq!(m.class_names().len(), 4);

    // Without the hold, the first three frames past the threshold found it.
    let mut m = pretrained(1);
    let off = vctx::config::NoveltyConfig {
        hold: 1.0,
        ..nov.clone()
    };
    let out = decide(&mut m, off, &drift);
    let past = drift.iter().position(|x| t2(x) > t.threshold).unwrap();
    assert!(past < first_out);
    assert_eq!(out[past].status, Founded, "{:?}", out[past]);
    assert!(out.iter().all(|d| d.status != Held));

    // A jump to a point the drift would hold is novel: a frame known on one side, then
    // one at 1.5 thresholds on the other (the pair statistic exceeds the threshold).
    let mut m = pretrained(1);
    let a = -(0.5 * t.threshold).sqrt();
    let b = (1.5 * t.threshold).sqrt();
    let out = decide(&mut m, nov.clone(), &[along(a), along(b)]);
    assert_eq!(out[0].status, Known);
    assert!(t2(&along(b)) > t.threshold && t2(&along(b)) <= 2.0 * t.threshold);
    assert!(t.pair(&along(a), &along(b)) > t.threshold);
    assert_eq!(out[1].status, Novel, "{:?}", out[1]);
    // The same point reached in small steps from a known frame is held.
    let mut steps = steps_to(b);
    steps.push(along(b));
    let out = decide(&mut m, nov, &steps);
    assert_eq!(out.last().unwrap().status, Held, "{:?}", out.last());
}

#[test]
fn a_class_founded_in_an_unseen_part_of_a_context_merges_into_it() {
    use vctx::Status::*;
    let nov = vctx::config::NoveltyConfig {
        merge: true,
        ..gaussian()
    };
    // The camera enters context 0 at a part the teaching never saw (8 sigmas away along
    // feature 2), stays there, then drifts back to where the teaching was.
    let mut xs: Vec<Vec<f64>> = (0..4).map(|i| along(8.0 + 0.1 * i as f64)).collect();
    xs.extend((0..=32).map(|i| along(8.0 - 0.25 * i as f64)));
    let mut m = pretrained(1);
    let t = m.novelty_test(&nov).unwrap().clone();
    let out = decide(&mut m, nov.clone(), &xs);
    // The first three frames founded class 3 (named "3"), merged into p0 later.
    let at = out
        .iter()
        .position(|d| d.merged.is_some())
        .expect("a merge");
    let mg = out[at].merged.clone().unwrap();
    assert_eq!((mg.class, mg.name.as_str(), mg.into), (3, "3", 0), "{mg:?}");
    assert_eq!(m.class_names(), ["p0", "p1", "p2"]);
    for d in &out[..3] {
        assert_eq!(
            (d.status, d.class, d.new),
            (Merged, Some(0), false),
            "{d:?}"
        );
    }
    // The merge came with the `persist`-th consecutive known frame back within p0's
    // threshold (the frames near the founding were far outside it; the threshold moves a
    // little as the founded class trains).
    for (i, d) in out.iter().enumerate().take(at + 1).skip(at - 2) {
        assert_eq!(d.status, Known, "frame {i}: {d:?}");
        assert!(t.statistics(&xs[i])[0].1 <= 1.1 * t.threshold, "frame {i}");
    }
    assert!(xs[..8]
        .iter()
        .all(|x| t.statistics(x)[0].1 > 2.0 * t.threshold));
    // Every frame now names p0; p0 holds its 20 samples and the founded class's.
    assert!(out.iter().all(|d| d.class == Some(0)), "{out:?}");
    let trained_new = out[..=at].iter().filter(|d| d.trained).count() as u64;
    assert_eq!(m.stats().classes[0].count, 20 + trained_new);
    assert_eq!(m.stats().total(), 60 + trained_new);

    // With merge = false the class stays.
    let mut m = pretrained(1);
    let keep = vctx::config::NoveltyConfig {
        merge: false,
        ..nov
    };
    let out = decide(&mut m, keep, &xs);
    assert!(out.iter().all(|d| d.merged.is_none()));
    assert_eq!(m.class_names().len(), 4);
    assert_eq!(out[0].status, Founded);
}

#[test]
fn hold_frames_ends_a_hold_that_lasts() {
    use vctx::Status::*;
    let nov = gaussian();
    let mut m = pretrained(1);
    let t = m.novelty_test(&nov).unwrap().clone();
    // Known frames stepping out to 1.5 thresholds, then 20 frames staying there (a context
    // beyond the class, not a drift through it).
    let b = (1.5 * t.threshold).sqrt();
    let mut xs = steps_to(b);
    let first_held = xs.iter().position(|x| t.statistics(x)[0].1 > t.threshold);
    let first_held = first_held.unwrap_or(xs.len());
    xs.extend((0..20).map(|i| along(b + 1e-3 * i as f64)));
    let held = |out: &[vctx::Decided<usize>]| out.iter().filter(|d| d.status == Held).count();
    // Uncapped, all of them are held in class 0.
    let open = vctx::config::NoveltyConfig {
        hold_frames: 1000,
        ..nov.clone()
    };
    let out = decide(&mut pretrained(1), open, &xs);
    assert_eq!(held(&out), xs.len() - first_held, "{out:?}");
    assert_eq!(out.last().unwrap().class, Some(0));
    // Capped at 5: five held, then the next `persist` frames found class 3.
    let capped = vctx::config::NoveltyConfig {
        hold_frames: 5,
        ..nov.clone()
    };
    let out = decide(&mut m, capped, &xs);
    assert_eq!(held(&out), 5, "{out:?}");
    let founded: Vec<usize> = (0..out.len())
        .filter(|&i| out[i].status == Founded)
        .collect();
    assert_eq!(founded, [first_held + 5, first_held + 6, first_held + 7]);
    assert_eq!(out.last().unwrap().class, Some(3));
    assert_eq!(nov.hold_frames, 12, "the default");
}

#[test]
fn a_frame_near_the_threshold_is_assigned_but_not_trained() {
    use vctx::Status::*;
    let nov = gaussian();
    assert_eq!(nov.train_within, 0.5, "the default");
    let mut m = pretrained(1);
    let t = m.novelty_test(&nov).unwrap().clone();
    let at = |r: f64| {
        along(
            (r * t.threshold - t.statistics(&means()[0])[0].1)
                .max(0.0)
                .sqrt(),
        )
    };
    let (inside, border) = (at(0.3), at(0.8));
    let r = |x: &[f64]| t.statistics(x)[0].1 / t.threshold;
    assert!(r(&inside) < 0.5 && r(&border) > 0.5 && r(&border) <= 1.0);
    // update = "all": a known frame inside train_within x threshold trains class 0, one
    // between it and the threshold is assigned to class 0 and not trained.
    let out = decide_as(
        &mut m,
        nov.clone(),
        &[inside.clone(), border.clone()],
        Update::All,
    );
    assert_eq!(
        (out[0].status, out[0].class, out[0].trained),
        (Known, Some(0), true)
    );
    assert_eq!(
        (out[1].status, out[1].class, out[1].trained),
        (Known, Some(0), false)
    );
    assert_eq!(m.stats().classes[0].count, 20 + 1);
    // At train_within = hold every known and held frame trains (the earlier rule).
    let mut m = pretrained(1);
    let all = vctx::config::NoveltyConfig {
        train_within: nov.hold,
        ..nov
    };
    let out = decide_as(&mut m, all, &[inside, border], Update::All);
    assert!(out.iter().all(|d| d.trained), "{out:?}");
    assert_eq!(m.stats().classes[0].count, 20 + 2);
}

/// The novelty settings these tests of the clustering rules use: the Gaussian calibration,
/// whose threshold follows from the statistics alone (the rules do not depend on how the
/// threshold is set; tests/novelty.rs checks the held-out calibration).
fn gaussian() -> vctx::config::NoveltyConfig {
    vctx::config::NoveltyConfig {
        calibrate: vctx::config::Calibrate::Gaussian,
        ..Default::default()
    }
}
