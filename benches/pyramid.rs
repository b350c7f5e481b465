//! Pyramid construction, swept by image size and scale count.
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use vctx::config::{Filter, ScaleDist};
use vctx::pyramid::Pyramid;

fn pyramid(c: &mut Criterion) {
    let mut g = c.benchmark_group("pyramid");
    for (w, h) in [(160, 120), (320, 240), (640, 480), (1280, 960)] {
        let img = vctx::app::bench::synthetic_frame(w, h, 0);
        for (dist, scales) in [
            (ScaleDist::HalfOctave, 1),
            (ScaleDist::HalfOctave, 3),
            (ScaleDist::HalfOctave, 6),
            (ScaleDist::Octave, 3),
        ] {
            let mut p = Pyramid::new(dist, Filter::Laplace, scales, w, h);
            g.throughput(Throughput::Elements(1));
            g.bench_with_input(
                BenchmarkId::new(format!("{dist}-{scales}"), format!("{w}x{h}")),
                &img,
                |b, img| b.iter(|| p.build(img)),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, pyramid);
criterion_main!(benches);
