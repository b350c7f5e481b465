//! Whole-frame feature extraction (pyramid + autocorrelation sums), swept by image size (up to
//! 1920x1080, where octaves are cut into column strips), scale count, grid and precision (f64;
//! f32 at 6 scales), one thread and all threads; throughput is pixels, so sizes compare per
//! pixel (`scripts/bench_sizes.py` gives the same sweep from `vctx bench`, paired across
//! binaries).
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use vctx::config::{Grid, Precision};
use vctx::{CpuExtractor, FeatureConfig};

fn autocorr(c: &mut Criterion) {
    let mut g = c.benchmark_group("features");
    g.sample_size(20);
    for (w, h) in [
        (160, 120),
        (320, 240),
        (640, 480),
        (1280, 720),
        (1280, 960),
        (1920, 1080),
    ] {
        let img = vctx::app::bench::synthetic_frame(w, h, 0);
        for grid in [Grid::G3x3, Grid::G5x5] {
            let runs = [1, 3, 6]
                .map(|s| (s, Precision::F64))
                .into_iter()
                .chain([(6, Precision::F32)]);
            for (scales, precision) in runs {
                for threads in [1, 0] {
                    let cfg = FeatureConfig {
                        grid,
                        scales,
                        precision,
                        ..FeatureConfig::thesis()
                    };
                    let mut ex = CpuExtractor::with_threads(&cfg, threads).unwrap();
                    let mut out = vec![0.0; ex.descriptor_len()];
                    g.throughput(Throughput::Elements((w * h) as u64));
                    let id = BenchmarkId::new(
                        format!("{grid}-{scales}s-{precision}-{}t", ex.threads()),
                        format!("{w}x{h}"),
                    );
                    g.bench_with_input(id, &img, |b, img| {
                        b.iter(|| ex.extract_into(img, &mut out).unwrap())
                    });
                }
            }
        }
    }
    g.finish();
}

criterion_group!(benches, autocorr);
criterion_main!(benches);
