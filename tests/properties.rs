//! Properties over random inputs (proptest): a model file read back is the model written;
//! merging statistics is commutative and associative (SPEC §4.1); whatever sequence of
//! requests a client sends, valid or not, the model left behind saves and loads; and raw-frame
//! framing never loses step: one answer per request, in order, whatever the bytes claim.

mod common;
use proptest::prelude::*;
use serde_json::{json, Value};
use std::sync::Arc;
use vctx::{Config, Model};

const DIM: usize = 35;

/// A model of the default configuration trained on `samples` (class, seed, scale).
fn model_of(samples: &[(u8, u64, f64)]) -> Model {
    let mut m = Model::new(Config::thesis());
    for &(class, seed, scale) in samples {
        // A generator per sample: the same seed gives the same sample in any model.
        let mut rng = common::Rng(seed);
        let x: Vec<f64> = (0..DIM)
            .map(|i| scale * (rng.normal() + class as f64 * (i % 3) as f64))
            .collect();
        m.train(&format!("c{class}"), &x, "sample").unwrap();
    }
    m
}

/// Samples of one magnitude (a feature configuration's features share theirs), drawn from
/// 1e-6 to 1e4: the shift keeps their precision whatever the magnitude (SPEC §4.1).
fn samples_at(scale: f64) -> impl Strategy<Value = Vec<(u8, u64, f64)>> {
    prop::collection::vec((0u8..4, any::<u64>(), Just(scale)), 0..24)
}

fn scale() -> impl Strategy<Value = f64> {
    prop_oneof![Just(1.0), Just(1e-6), Just(1e4), 1e-3..1e3f64]
}

/// Samples of mixed magnitudes: classes 1e10 apart in one model.
fn mixed() -> impl Strategy<Value = Vec<(u8, u64, f64)>> {
    prop::collection::vec(
        (
            0u8..4,
            any::<u64>(),
            prop_oneof![Just(1.0), Just(1e-6), Just(1e4), 1e-3..1e3f64],
        ),
        0..24,
    )
}

/// Per class name: count, mean, centred scatter (independent of the shift).
fn moments(m: &Model) -> Vec<(String, u64, Vec<f64>, Vec<f64>)> {
    let s = m.stats();
    let d = s.dim();
    let mut out: Vec<_> = s
        .classes
        .iter()
        .map(|c| {
            let n = c.count.max(1) as f64;
            let mean = c.mean();
            let mut cov = Vec::new();
            for i in 0..d {
                for j in i..d {
                    let r = c.scatter[vctx::classify::stats::packed_index(d, i, j)];
                    cov.push(r - c.sum[i] * c.sum[j] / n);
                }
            }
            (c.name.clone(), c.count, mean, cov)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// |a − b| within 1e-9 of `scale` everywhere.
fn close(a: &[f64], b: &[f64], scale: f64) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= 1e-9 * scale + 1e-300)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

/// Equal counts, and means and centred scatters equal to rounding: a centred scatter is a
/// difference of raw moments, so its rounding is relative to them (N·mean² + scatter), not
/// to the (possibly zero) scatter itself.
fn same_moments(a: &Model, b: &Model) -> bool {
    let (ma, mb) = (moments(a), moments(b));
    ma.len() == mb.len()
        && ma.iter().zip(&mb).all(|(x, y)| {
            let mean = max_abs(&x.2).max(max_abs(&y.2));
            let raw = x.1 as f64 * mean * mean + max_abs(&x.3).max(max_abs(&y.3));
            x.0 == y.0 && x.1 == y.1 && close(&x.2, &y.2, mean) && close(&x.3, &y.3, raw)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn a_model_file_read_back_is_the_model_written(s in mixed()) {
        let m = model_of(&s);
        let bytes = m.to_bytes();
        let back = Model::from_bytes(&bytes, std::path::Path::new("p.vctx")).unwrap();
        prop_assert_eq!(back.stats(), m.stats());
        prop_assert_eq!(back.to_bytes(), bytes);
    }

    /// Classes of magnitudes 1e10 apart stored about one shift lose their covariance's
    /// precision (the shift is the model's first sample); a merge that would then leave
    /// statistics the loader refuses is refused, and the model stays as it was.
    #[test]
    fn a_merge_is_exact_or_refused_and_never_leaves_an_unloadable_model(a in mixed(), b in mixed()) {
        let (ma, mb) = (model_of(&a), model_of(&b));
        let mut m = ma.clone();
        match m.merge(&mb) {
            Ok(()) => {
                let bytes = m.to_bytes();
                prop_assert!(Model::from_bytes(&bytes, std::path::Path::new("m")).is_ok());
            }
            Err(e) => {
                prop_assert!(e.to_string().contains("would not load"), "{}", e);
                prop_assert_eq!(m.stats(), ma.stats());
            }
        }
    }

    #[test]
    fn merging_is_commutative_and_associative(
        (a, b, c) in scale().prop_flat_map(|s| (samples_at(s), samples_at(s), samples_at(s)))
    ) {
        let (ma, mb, mc) = (model_of(&a), model_of(&b), model_of(&c));
        let merged = |x: &Model, y: &Model| {
            let mut m = x.clone();
            m.merge(y).unwrap();
            m
        };
        prop_assert!(same_moments(&merged(&ma, &mb), &merged(&mb, &ma)));
        prop_assert!(same_moments(
            &merged(&merged(&ma, &mb), &mc),
            &merged(&ma, &merged(&mb, &mc))
        ));
        // And equal to training on the union (SPEC §4.1).
        let all: Vec<_> = a.iter().chain(&b).chain(&c).copied().collect();
        prop_assert!(same_moments(&merged(&merged(&ma, &mb), &mc), &model_of(&all)));
    }
}

/// One request of a random client: a mode and a frame of random size, encoding and values
/// (huge ones among them), sent inline, as raw bytes, or with a byte count that lies.
#[derive(Debug, Clone)]
struct Req {
    mode: u8,
    width: u64,
    height: u64,
    encoding: u8,
    scale: f64,
    framing: u8,
    class: u8,
}

fn reqs() -> impl Strategy<Value = Vec<Req>> {
    let one = (
        0u8..6,
        1u64..40,
        1u64..40,
        0u8..4,
        prop_oneof![
            Just(1.0),
            Just(1e100),
            Just(1e-300),
            Just(1e300),
            -1e3..1e3f64
        ],
        0u8..5,
        0u8..3,
    )
        .prop_map(
            |(mode, width, height, encoding, scale, framing, class)| Req {
                mode,
                width,
                height,
                encoding,
                scale,
                framing,
                class,
            },
        );
    prop::collection::vec(one, 1..10)
}

/// The request's line and the raw bytes that follow it.
fn encode(i: usize, r: &Req) -> Vec<u8> {
    use base64::Engine as _;
    let (enc, vb) = [("mono8", 1), ("mono16", 2), ("32FC1", 4), ("64FC1", 8)][r.encoding as usize];
    let n = (r.width * r.height) as usize;
    let mut rng = common::Rng(i as u64 + 7);
    let mut px = Vec::with_capacity(n * vb);
    for _ in 0..n {
        let v = rng.uniform();
        match vb {
            1 => px.push((v * 255.0) as u8),
            2 => px.extend(((v * 65535.0) as u16).to_le_bytes()),
            4 => px.extend(((v * r.scale) as f32).to_le_bytes()),
            _ => px.extend((v * r.scale).to_le_bytes()),
        }
    }
    let mode = ["classify", "cluster", "train", "train_new", "stats", "save"][r.mode as usize];
    let mut frame = json!({"width": r.width, "height": r.height, "encoding": enc});
    let raw: Vec<u8> = match r.framing {
        0 => {
            frame["data"] = json!(base64::engine::general_purpose::STANDARD.encode(&px));
            Vec::new()
        }
        1 => {
            frame["bytes"] = json!(px.len());
            px
        }
        // A count that does not match the frame: the bytes sent are the count's.
        2 => {
            frame["bytes"] = json!(px.len() + 3);
            px.iter().copied().chain([1, 2, 3]).collect()
        }
        3 => {
            frame["bytes"] = json!(px.len() / 2);
            px[..px.len() / 2].to_vec()
        }
        // Both data and bytes.
        _ => {
            frame["data"] = json!("AAAA");
            frame["bytes"] = json!(px.len());
            px
        }
    };
    let mut req = json!({"id": i, "mode": mode});
    if !matches!(mode, "stats" | "save") {
        req["frame"] = frame;
    } else if !raw.is_empty() {
        // No frame: no raw bytes either.
        return format!("{req}\n").into_bytes();
    }
    if mode == "train" {
        req["class"] = json!(["a", "b", "zz"][r.class as usize]);
    }
    let mut out = format!("{req}\n").into_bytes();
    out.extend(raw);
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn any_requests_leave_a_model_that_saves_and_loads_and_framing_keeps_step(rs in reqs()) {
        let d = common::tempdir("prop-service");
        let path = d.join("m.vctx");
        let mut m = Model::new(Config::thesis());
        // Two classes to begin with, so that every mode has something to work on.
        for (k, name) in ["a", "b"].iter().enumerate() {
            for s in 0..4u64 {
                let mut rng = common::Rng(s + 10 * k as u64);
                let x: Vec<f64> = (0..DIM).map(|_| rng.normal() + k as f64).collect();
                m.train(name, &x, "seed").unwrap();
            }
        }
        let settings = Config::thesis();
        let logs = vctx::service::logs::Logs::open(&settings.files).unwrap();
        let svc = Arc::new(vctx::service::Service::new(m, path.clone(), &settings, logs).unwrap());
        let mut input = Vec::new();
        for (i, r) in rs.iter().enumerate() {
            input.extend(encode(i, r));
        }
        let mut out = Vec::new();
        vctx::service::serve_stream(&svc, std::io::Cursor::new(input), &mut out).unwrap();
        let answers: Vec<Value> = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let ids: Vec<u64> = answers.iter().map(|a| a["id"].as_u64().unwrap()).collect();
        prop_assert_eq!(ids, (0..rs.len() as u64).collect::<Vec<_>>());
        for (a, r) in answers.iter().zip(&rs) {
            if r.framing >= 2 && !matches!(r.mode, 4 | 5) {
                prop_assert_eq!(&a["ok"], &json!(false), "{}", a);
            }
        }
        let mut st = svc.state();
        st.save().unwrap();
        let back = Model::load(&path).unwrap();
        prop_assert_eq!(back.stats(), st.model().stats());
    }
}
