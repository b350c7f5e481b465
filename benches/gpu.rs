//! CPU and GPU engines side by side, swept by pyramid size, with the GPU measured end to end
//! (upload + compute + readback): one frame, one batch, and a stream of batches through the
//! submission ring (`extract_stream`: the host packs one batch and finishes another while the
//! device runs a third). Camera frames (u8) are what a robot sends. Skipped without a GPU
//! adapter. On lavapipe only the small sizes are run unless `VCTX_BENCH_LARGE=1`.
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::sync::Arc;
use vctx::config::Grid;
use vctx::{CpuExtractor, FeatureConfig, Frame, GpuContext, GpuExtractor};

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
                ..FeatureConfig::thesis()
            };
            let size = format!("{w}x{h}");
            let img = vctx::app::bench::synthetic_frame(w, h, 0);
            let cam8 = vctx::app::bench::synthetic_u8(w, h, 0);
            let img8 = Frame::mono8(w, h, w, &cam8).unwrap();
            let mut cpu = CpuExtractor::with_threads(&cfg, 0).unwrap();
            let mut out = vec![0.0; cpu.descriptor_len()];
            g.throughput(Throughput::Elements(1));
            g.bench_function(BenchmarkId::new(format!("{grid} cpu"), &size), |b| {
                b.iter(|| cpu.extract_into(&img, &mut out).unwrap())
            });
            let mut gpu = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
            g.bench_function(
                BenchmarkId::new(format!("{grid} gpu 1 frame"), &size),
                |b| b.iter(|| gpu.extract_into(&img8, &mut out).unwrap()),
            );
            let batch = if software { 4 } else { 64 };
            let bytes: Vec<Vec<u8>> = (0..batch)
                .map(|i| vctx::app::bench::synthetic_u8(w, h, i as u64))
                .collect();
            let frames: Vec<Frame> = bytes
                .iter()
                .map(|b| Frame::mono8(w, h, w, b).unwrap())
                .collect();
            let mut outs = vec![0.0; batch * out.len()];
            gpu.set_max_batch(batch);
            g.throughput(Throughput::Elements(batch as u64));
            g.bench_function(
                BenchmarkId::new(format!("{grid} gpu batch {batch} end to end"), &size),
                |b| b.iter(|| gpu.extract_batch(&frames, &mut outs).unwrap()),
            );
            let stream: Vec<Frame> = (0..4).flat_map(|_| frames.iter().cloned()).collect();
            let mut souts = vec![0.0; stream.len() * out.len()];
            g.throughput(Throughput::Elements(stream.len() as u64));
            g.bench_function(
                BenchmarkId::new(format!("{grid} gpu stream 4x{batch}"), &size),
                |b| b.iter(|| gpu.extract_stream(&stream, batch, &mut souts).unwrap()),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, engines);
criterion_main!(benches);
