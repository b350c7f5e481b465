//! A built extractor allocates nothing per frame (the library contract for a robot service):
//! every plan, ring, plane and scratch buffer is made when a size is first seen.
//!
//! Allocations are counted on the calling thread only: the test harness's own threads (its
//! main thread waits on the test with timeouts, and prints) allocate at moments of their own,
//! which made a process-wide count fail about one run in ten. With one thread the extractor
//! does all its work on the calling thread, so nothing it does escapes the count.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use vctx::config::Grid;
use vctx::{CpuExtractor, FeatureConfig, Plane};

struct Counting;

thread_local! {
    // `const` initialisation: reading it never allocates (no lazy init inside `alloc`).
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn allocs() -> usize {
    ALLOCS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // `try_with`: a thread being torn down has no slot left; its allocations are not ours.
        let _ = ALLOCS.try_with(|n| n.set(n.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn extract_into_allocates_nothing_after_the_first_frame() {
    // Both engines: the streamed default (several octaves and stripes at 200 rows) and with the
    // zero border, and the planar one (octave spacing; acv, whose bands are centred first).
    for cfg in [
        FeatureConfig::thesis(),
        FeatureConfig {
            border: vctx::config::Border::Zero,
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            features: vctx::config::FeatureKind::Acv,
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            grid: Grid::G5x5,
            scale_dist: vctx::config::ScaleDist::Octave,
            scales: 3,
            ..FeatureConfig::thesis()
        },
    ] {
        let frame = Plane::from_u8(160, 200, &vec![7u8; 160 * 200]).unwrap();
        let mut ex = CpuExtractor::with_threads(&cfg, 1).unwrap();
        let mut out = vec![0.0; ex.descriptor_len()];
        ex.extract_into(&frame, &mut out).unwrap();
        let before = allocs();
        for _ in 0..3 {
            ex.extract_into(&frame, &mut out).unwrap();
        }
        assert_eq!(allocs() - before, 0, "{cfg:?}");
    }
}
