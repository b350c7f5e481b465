//! A built extractor allocates nothing per frame (the library contract for a robot service):
//! every plan, ring, plane and scratch buffer is made when a size is first seen.
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use vctx::config::Grid;
use vctx::{CpuExtractor, FeatureConfig, Plane};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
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
        FeatureConfig::default(),
        FeatureConfig {
            border: vctx::config::Border::Zero,
            ..FeatureConfig::default()
        },
        FeatureConfig {
            features: vctx::config::FeatureKind::Acv,
            ..FeatureConfig::default()
        },
        FeatureConfig {
            grid: Grid::G5x5,
            scale_dist: vctx::config::ScaleDist::Octave,
            scales: 3,
            ..FeatureConfig::default()
        },
    ] {
        let frame = Plane::from_u8(160, 200, &vec![7u8; 160 * 200]).unwrap();
        let mut ex = CpuExtractor::with_threads(&cfg, 1).unwrap();
        let mut out = vec![0.0; ex.descriptor_len()];
        ex.extract_into(&frame, &mut out).unwrap();
        let before = ALLOCS.load(Ordering::Relaxed);
        for _ in 0..3 {
            ex.extract_into(&frame, &mut out).unwrap();
        }
        assert_eq!(ALLOCS.load(Ordering::Relaxed) - before, 0, "{cfg:?}");
    }
}
