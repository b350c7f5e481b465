//! Classifier costs at D = 219 (5x5 features): training one sample, the refit (both
//! eigendecompositions) and classifying one vector with M = 50 classes.
use criterion::{criterion_group, criterion_main, Criterion};
use vctx::config::{Config, Grid, Mode};
use vctx::Model;

fn model(m: usize, per: usize) -> (Model, Vec<Vec<f64>>) {
    let mut cfg = Config::thesis();
    cfg.features.grid = Grid::G5x5;
    cfg.classifier.max_classes = 200;
    let mut model = Model::new(cfg);
    let d = model.dim();
    let mut s: u64 = 1;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut xs = Vec::new();
    for i in 0..m * per {
        let k = i % m;
        let x: Vec<f64> = (0..d)
            .map(|j| ((k * 31 + j * 7) % 17) as f64 + next())
            .collect();
        model.train(&format!("c{k}"), &x, "bench").unwrap();
        xs.push(x);
    }
    (model, xs)
}

fn classify(c: &mut Criterion) {
    let (mut m, xs) = model(50, 6);
    m.lda().unwrap();
    c.bench_function("classify one vector D=219 M=50", |b| {
        b.iter(|| m.classify(&xs[7], Mode::Transformed, "x").unwrap().class)
    });
    c.bench_function("train one sample D=219", |b| {
        b.iter(|| m.train("c3", &xs[3], "x").unwrap())
    });
    let mut g = c.benchmark_group("refit");
    g.sample_size(10);
    let (m2, _) = model(50, 6);
    g.bench_function("refit D=219 M=50", |b| {
        b.iter(|| {
            let mut mm = m2.clone();
            mm.lda().unwrap().rank
        })
    });
    g.finish();
}

criterion_group!(benches, classify);
criterion_main!(benches);
