//! CPU and GPU engines side by side, swept by pyramid size, with the GPU measured end to end
//! (upload + compute + readback, one frame and batches) and as resident compute alone
//! (`compute_resident`: frames already on the device, no readback). Skipped without a GPU adapter. On lavapipe only the small
//! sizes are run unless `VCTX_BENCH_LARGE=1`.
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::sync::Arc;
use vctx::config::Grid;
use vctx::{CpuExtractor, FeatureConfig, GpuContext, GpuExtractor};

fn engines(c: &mut Criterion) {
    let ctx = match GpuContext::new() {
        Ok(ctx) => Arc::new(ctx),
        Err(e) => {
            eprintln!("skipping the GPU benches: {e}");
            return;
        }
    };
    let software = ctx.adapter.contains("llvmpipe");
    let large = std::env::var("VCTX_BENCH_LARGE").as_deref() == Ok("1");
    let sizes: &[(usize, usize)] = if software && !large {
        &[(160, 120), (320, 240)]
    } else {
        &[(160, 120), (320, 240), (640, 480), (1280, 960)]
    };
    let mut g = c.benchmark_group(format!("engines ({})", ctx.adapter));
    g.sample_size(10);
    for &(w, h) in sizes {
        for grid in [Grid::G3x3, Grid::G5x5] {
            let cfg = FeatureConfig {
                grid,
                ..FeatureConfig::default()
            };
            let size = format!("{w}x{h}");
            let img = vctx::app::bench::synthetic_frame(w, h, 0);
            let mut cpu = CpuExtractor::with_threads(&cfg, 0).unwrap();
            let mut out = vec![0.0; cpu.descriptor_len()];
            g.throughput(Throughput::Elements(1));
            g.bench_function(BenchmarkId::new(format!("{grid} cpu"), &size), |b| {
                b.iter(|| cpu.extract_into(&img, &mut out).unwrap())
            });
            let mut gpu = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
            g.bench_function(
                BenchmarkId::new(format!("{grid} gpu 1 frame"), &size),
                |b| b.iter(|| gpu.extract_into(&img, &mut out).unwrap()),
            );
            let batch = if software { 4 } else { 64 };
            let frames: Vec<_> = (0..batch)
                .map(|i| vctx::app::bench::synthetic_frame(w, h, i as u64))
                .collect();
            let mut outs = vec![0.0; batch * out.len()];
            gpu.set_max_batch(batch);
            g.throughput(Throughput::Elements(batch as u64));
            g.bench_function(
                BenchmarkId::new(format!("{grid} gpu batch {batch} end to end"), &size),
                |b| b.iter(|| gpu.extract_batch(&frames, &mut outs).unwrap()),
            );
            g.bench_function(
                BenchmarkId::new(format!("{grid} gpu batch {batch} resident compute"), &size),
                |b| {
                    gpu.compute_resident(&frames, true).unwrap();
                    b.iter(|| gpu.compute_resident(&frames, false).unwrap())
                },
            );
        }
    }
    g.finish();
}

criterion_group!(benches, engines);
criterion_main!(benches);
