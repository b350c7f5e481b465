//! Behaviour dynamics (SPEC §7): fixed points, competition, refractory and memory effects, the
//! door scenario, configuration errors and `vctx scenario`.

mod common;
use common::{tempdir, texture, vctx};
use vctx::behavior::{simulate, BehaviorSystem, DynamicsConfig, ScenarioConfig, Scripted};

fn params(sigma: f64, seed: u64) -> DynamicsConfig {
    DynamicsConfig {
        sigma,
        seed,
        ..DynamicsConfig::default()
    }
}

/// B behaviours with competition γ and presuppositions A, contexts C.
fn system(gamma: Vec<Vec<f64>>, a: Vec<Vec<u8>>, c: Vec<f64>, p: DynamicsConfig) -> BehaviorSystem {
    let names = (0..c.len()).map(|i| format!("b{i}")).collect();
    BehaviorSystem::new(names, gamma, a, c, p).unwrap()
}

fn run_for(sys: &mut BehaviorSystem, seconds: f64) {
    let steps = (seconds / sys.params().dt).round() as usize;
    for _ in 0..steps {
        sys.step();
    }
}

#[test]
fn fixed_points_of_a_single_behaviour() {
    // Input 1, no competition: n → ±1 (activity 1).
    let mut on = system(vec![vec![0.0]], vec![vec![0]], vec![1.0], params(0.01, 1));
    run_for(&mut on, 10.0);
    let mut mean = 0.0;
    for _ in 0..100 {
        on.step();
        mean += on.activity(0) / 100.0;
    }
    assert!((mean - 1.0).abs() < 0.01, "activity {mean}");
    // Input 0: n → 0 (a = −1), up to the noise.
    let mut off = system(vec![vec![0.0]], vec![vec![0]], vec![0.0], params(0.01, 1));
    off.n[0] = 0.9;
    run_for(&mut off, 5.0);
    assert!(off.activity(0) < 0.02, "activity {}", off.activity(0));
    // Without noise, from n = 0.5, exactly onto the attractor.
    let mut det = system(vec![vec![0.0]], vec![vec![0]], vec![1.0], params(0.0, 1));
    det.n[0] = -0.5;
    run_for(&mut det, 10.0);
    assert!((det.n[0] + 1.0).abs() < 1e-9, "n {}", det.n[0]);
}

#[test]
fn competition_gamma_two_leaves_one_winner() {
    for seed in 1..=8 {
        let g = vec![vec![0.0, 2.0], vec![2.0, 0.0]];
        let mut sys = system(g, vec![vec![0; 2]; 2], vec![1.0, 1.0], params(0.01, seed));
        run_for(&mut sys, 18.0);
        // Mean activities over the last 2 s (the loser's noise floor is ~0.016 rms).
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..200 {
            sys.step();
            a += sys.activity(0) / 200.0;
            b += sys.activity(1) / 200.0;
        }
        assert!(
            a.max(b) > 0.95 && a.min(b) < 0.05,
            "seed {seed}: activities {a} and {b}"
        );
    }
    // A competitor that is active suppresses exponentially with γ = 2 ...
    let mut sys = system(
        vec![vec![0.0, 0.0], vec![2.0, 0.0]],
        vec![vec![0; 2]; 2],
        vec![1.0, 1.0],
        params(0.0, 1),
    );
    sys.n = vec![1.0, 1.0];
    run_for(&mut sys, 25.0 * 0.2);
    assert!(sys.activity(1) < 1e-6, "γ = 2: {}", sys.activity(1));
}

#[test]
fn competition_gamma_one_is_the_degenerate_case_of_the_spec() {
    // Suppressed by an active competitor at γ = 1, a driven behaviour decays only as t^(−1/2):
    // ṅ = −n³/τ, n(t) = 1/sqrt(2t/τ + 1/n0²), 0.14 after 25 τ from n0 = 1.
    let mut sys = system(
        vec![vec![0.0, 0.0], vec![1.0, 0.0]],
        vec![vec![0; 2]; 2],
        vec![1.0, 1.0],
        params(0.0, 1),
    );
    sys.n = vec![1.0, 1.0];
    run_for(&mut sys, 25.0 * 0.2);
    let want = 1.0 / 51f64.sqrt();
    assert!(
        (sys.activity(1) - want).abs() < 0.005,
        "{} vs {want}",
        sys.activity(1)
    );
    // Mutual γ = 1, both driven: no winner, they settle on n1² + n2² = 1 keeping their ratio.
    let mut sys = system(
        vec![vec![0.0, 1.0], vec![1.0, 0.0]],
        vec![vec![0; 2]; 2],
        vec![1.0, 1.0],
        params(0.0, 1),
    );
    sys.n = vec![0.1, 0.05];
    run_for(&mut sys, 20.0);
    let (a, b) = (sys.activity(0), sys.activity(1));
    assert!((a * a + b * b - 1.0).abs() < 1e-6, "{a}² + {b}²");
    assert!((a / b - 2.0).abs() < 1e-6 && b > 0.4, "{a} {b}");
}

#[test]
fn refractory_period_after_the_input_flickers_off() {
    let p = params(0.01, 3);
    let (tau_r2, dt) = (p.tau_r2, p.dt);
    let mut sys = system(vec![vec![0.0]], vec![vec![0]], vec![1.0], p);
    run_for(&mut sys, 5.0);
    assert!(sys.activity(0) > 0.95);
    // Input off for 0.5 s: r falls to ~0 within τ_r1, the behaviour switches off.
    sys.set_context(0, 0.0).unwrap();
    run_for(&mut sys, 0.5);
    assert!(
        sys.r[0] < 1e-3 && sys.activity(0) < 0.2,
        "r {} n {}",
        sys.r[0],
        sys.activity(0)
    );
    // Input back: a = 2r − 1 stays negative for τ_r2 ln 2, and the behaviour stays off.
    sys.set_context(0, 1.0).unwrap();
    let t_on = sys.t;
    let mut a_positive = None;
    let mut reactivated = None;
    for _ in 0..(10.0 / dt) as usize {
        sys.step();
        let a = 2.0 * sys.r[0] * sys.input(0) - 1.0;
        if a > 0.0 && a_positive.is_none() {
            a_positive = Some(sys.t - t_on);
        }
        if sys.activity(0) > 0.5 && reactivated.is_none() {
            reactivated = Some(sys.t - t_on);
        }
    }
    let a_pos = a_positive.unwrap();
    assert!(
        (a_pos - tau_r2 * 2f64.ln()).abs() < 0.05,
        "a turned positive after {a_pos} s, want {}",
        tau_r2 * 2f64.ln()
    );
    let re = reactivated.expect("reactivates after the refractory period");
    assert!(re > a_pos && re < 4.0 * tau_r2, "reactivated after {re} s");
}

#[test]
fn memory_enables_a_successor_for_about_tau_m2_ln2() {
    // b1 presupposes b0; b0 runs 5 s, then its input goes; b1's input comes `delay` later.
    let run = |delay: f64| {
        let p = params(0.01, 4);
        let tau_m2 = p.tau_m2;
        let mut sys = system(
            vec![vec![0.0; 2]; 2],
            vec![vec![0, 0], vec![1, 0]],
            vec![1.0, 0.0],
            p,
        );
        run_for(&mut sys, 5.0);
        assert!(
            sys.m[0] > 0.99,
            "memory of an active behaviour: {}",
            sys.m[0]
        );
        sys.set_context(0, 0.0).unwrap();
        run_for(&mut sys, 1.0);
        assert!(sys.activity(0) < 0.05 && sys.m[0] > 0.85, "m {}", sys.m[0]);
        run_for(&mut sys, delay - 1.0);
        // m = 2 exp(−t/τ_m2) − 1 while b0 is off (the noise floor of n² lifts it slightly).
        let want = 2.0 * (-delay / tau_m2).exp() - 1.0;
        assert!((sys.m[0] - want).abs() < 0.05, "m {} vs {want}", sys.m[0]);
        sys.set_context(1, 1.0).unwrap();
        run_for(&mut sys, 5.0);
        sys.activity(1)
    };
    // τ_m2 ln 2 = 13.9 s: 8 s after b0 stopped, b1 may start; 20 s after, it may not.
    assert!(run(8.0) > 0.95);
    assert!(run(20.0) < 0.05);
}

#[test]
fn door_scenario_right_and_wrong_door() {
    let cfg = ScenarioConfig::door();
    let script = |c: &ScenarioConfig| {
        Scripted::new(
            c.scenario
                .classes
                .iter()
                .map(|x| (x.t, x.class.clone()))
                .collect(),
            &c.recognition.as_ref().unwrap().target,
        )
        .unwrap()
    };
    let right = simulate(&cfg, &mut script(&cfg)).unwrap();
    let at = |tr: &vctx::behavior::Trace, b: &str| tr.first_active(b, 0.5, 0.0);
    // The SPEC's reference timeline (≈): Tracking 6 s, ArmSafe 11 s, Recognition 13 s,
    // TargetRecognized 16 s, LocalNavigation 20 s.
    for (b, want, tol) in [
        ("Tracking", 6.0, 1.5),
        ("ArmSafe", 11.0, 1.5),
        ("Recognition", 13.0, 1.5),
        ("TargetRecognized", 16.0, 2.0),
        ("LocalNavigation", 20.0, 3.5),
    ] {
        let t = at(&right, b).unwrap_or_else(|| panic!("{b} never active"));
        assert!(
            (t - want).abs() < tol,
            "{b} active at {t} s, reference {want} s"
        );
    }
    assert_eq!(at(&right, "TargetNotRecognized"), None);
    let last = right.rows.last().unwrap();
    assert_eq!(last.class.as_deref(), Some("door1"));

    // The wrong door: the frames show door1, the target is door2.
    let mut wrong_cfg = cfg.clone();
    wrong_cfg.recognition.as_mut().unwrap().target = "door2".into();
    let wrong = simulate(&wrong_cfg, &mut script(&wrong_cfg)).unwrap();
    let tnr = at(&wrong, "TargetNotRecognized").expect("TargetNotRecognized active");
    assert!((tnr - 16.0).abs() < 2.0, "TargetNotRecognized at {tnr}");
    assert_eq!(at(&wrong, "LocalNavigation"), None);
    assert_eq!(at(&wrong, "TargetRecognized"), None);
    let tracking = wrong.index("Tracking").unwrap();
    let off = wrong
        .rows
        .iter()
        .find(|r| r.t > tnr && r.n[tracking] < 0.1)
        .expect("Tracking switched off")
        .t;
    let search_again = wrong.first_active("VisualSearch", 0.5, off);
    assert!(
        search_again.is_some(),
        "VisualSearch active again after {off} s"
    );

    // Reproducible: the same seed gives the same trace; another seed another one.
    assert_eq!(simulate(&cfg, &mut script(&cfg)).unwrap(), right);
    let mut other = cfg.clone();
    other.dynamics.seed = 2;
    let t2 = simulate(&other, &mut script(&other)).unwrap();
    assert_ne!(t2, right);
    assert!(at(&t2, "LocalNavigation").is_some());
}

#[test]
fn configuration_errors_say_what_is_wrong() {
    let base = vctx::behavior::scenario::DOOR_SCENARIO;
    let cases = [
        // A competition row too short.
        (
            base.replacen(
                "[0,  0,  0,  2,  0,  0,  0,  0,  0],",
                "[0,  0,  0,  2,  0,  0,  0,  0],",
                1,
            ),
            "competition row 2",
        ),
        // One activation row missing.
        (
            base.replacen(
                "[0,  0,  0,  0,  0,  0,  0,  0,  0],\n               [1,",
                "[1,",
                1,
            ),
            "activation",
        ),
        (base.replacen("tau_r1 = 0.05", "tau_r1 = 2.0", 1), "tau_r1"),
        (base.replacen("dt = 0.01", "dt = 0.05", 1), "dynamics.dt"),
        (
            base.replacen(
                "contexts = [1, 0, 0, 0, 1, 0, 0, 1, 1]",
                "contexts = [1, 0]",
                1,
            ),
            "contexts",
        ),
        (
            base.replacen("behavior = \"ArmSafe\"", "behavior = \"ArmSave\"", 1),
            "ArmSave",
        ),
        (base.replacen("seed = 1", "seed = 1\nspeed = 2", 1), "speed"),
        (
            base.replacen(
                "[0,  2,  0,  0,  0,  0,  0,  0,  2]",
                "[1,  2,  0,  0,  0,  0,  0,  0,  2]",
                1,
            ),
            "diagonal",
        ),
    ];
    let d = tempdir("scenario-errors");
    for (i, (text, needle)) in cases.iter().enumerate() {
        assert_ne!(text, base, "case {i} edits the scenario");
        let e = ScenarioConfig::from_toml(text, "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "case {i}: {e}");
        let p = d.join(format!("bad{i}.toml"));
        std::fs::write(&p, text).unwrap();
        let out = d.join("out");
        let (ok, _, err) = vctx(&[
            "scenario",
            "--config",
            p.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
        ]);
        assert!(
            !ok && err.contains(needle) && err.contains(&format!("bad{i}.toml")),
            "case {i}: {err}"
        );
    }
    // The step limit names both bounds.
    let e = ScenarioConfig::from_toml(&base.replacen("dt = 0.01", "dt = 0.05", 1), "s")
        .unwrap_err()
        .to_string();
    assert!(e.contains("tau/10 = 0.02"), "{e}");
}

#[test]
fn scenario_command_writes_the_trace_and_the_plot() {
    let d = tempdir("scenario");
    let out = d.join("run");
    let (ok, _, err) = vctx(&["scenario", "--output", out.to_str().unwrap()]);
    assert!(ok, "{err}");
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(header[0], "t");
    assert_eq!(header[1], "n_VisualSearch");
    assert_eq!(header.len(), 1 + 4 * 9 + 1);
    for k in ["n_", "r_", "m_", "C_"] {
        assert!(
            header.contains(&format!("{k}LocalNavigation").as_str()),
            "{k}"
        );
    }
    assert_eq!(*header.last().unwrap(), "class");
    assert_eq!(csv.lines().count(), 1 + 3001);
    let png = image::open(out.join("activations.png")).unwrap();
    assert!(png.width() >= 800 && png.height() >= 9 * 40);

    // Real frames: a model trained on the bundled textures, frames of brick.
    let model = d.join("m.vctx");
    common::train_textures(&model);
    let list = d.join("frames.txt");
    std::fs::write(
        &list,
        (0..3)
            .map(|n| texture("test", "brick", n) + "\n")
            .collect::<String>(),
    )
    .unwrap();
    let run = |target: &str, dir: &str| {
        let o = d.join(dir);
        let (ok, _, err) = vctx(&[
            "scenario",
            "--model",
            model.to_str().unwrap(),
            "--list",
            list.to_str().unwrap(),
            "--target",
            target,
            "--output",
            o.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        (std::fs::read_to_string(o.join("trace.csv")).unwrap(), err)
    };
    let (csv, err) = run("brick", "brick");
    assert!(
        csv.lines().last().unwrap().ends_with(",brick"),
        "{}",
        csv.lines().last().unwrap()
    );
    assert!(err.contains("LocalNavigation      active"), "{err}");
    let (_, err) = run("grass", "grass");
    assert!(err.contains("LocalNavigation      never active"), "{err}");
    assert!(err.contains("TargetNotRecognized  active"), "{err}");
    // Option errors.
    let o = d.join("x");
    let (ok, _, err) = vctx(&[
        "scenario",
        "--model",
        model.to_str().unwrap(),
        "--output",
        o.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("--frames DIR or --list FILE"), "{err}");
}
