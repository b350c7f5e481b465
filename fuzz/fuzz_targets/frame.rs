//! The frame validator: a request's frame (any size, encoding, step, byte order and bytes) is
//! refused with an error or gives finite features on the CPU engine, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::Mutex;
use vctx::service::input::OwnedFrame;
use vctx::service::protocol::FrameSpec;
use vctx::{CpuExtractor, FeatureConfig};

const ENCODINGS: [&str; 9] = [
    "mono8", "mono16", "rgb8", "bgr8", "rgba8", "bgra8", "32FC1", "64FC1", "yuv422",
];

static EX: Mutex<Option<CpuExtractor>> = Mutex::new(None);

fuzz_target!(|data: &[u8]| {
    if data.len() < 8 {
        return;
    }
    let spec = FrameSpec {
        width: u64::from(u16::from_le_bytes([data[0], data[1]]) % 512),
        height: u64::from(u16::from_le_bytes([data[2], data[3]]) % 512),
        encoding: ENCODINGS[data[4] as usize % ENCODINGS.len()].to_string(),
        step: (data[5] & 1 == 1).then(|| u64::from(data[6]) * 8),
        is_bigendian: data[5] & 2 == 2,
        data: None,
        bytes: None,
    };
    let bytes = data[8..].to_vec();
    let Ok(frame) = OwnedFrame::new(&spec, bytes, 1 << 18) else {
        return;
    };
    let Ok(f) = frame.frame() else {
        return;
    };
    let mut ex = EX.lock().unwrap_or_else(|e| e.into_inner());
    let ex = ex.get_or_insert_with(|| {
        CpuExtractor::with_threads(&FeatureConfig::default(), 1).expect("default extractor")
    });
    // Integer pixels are in [0, 1]: their features are finite. (Float frames may hold values
    // whose products overflow; the classifier refuses such features, SPEC §4.3.)
    let integer = !spec.encoding.contains("FC1");
    if let (Ok(v), true) = (ex.extract(&f), integer) {
        assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
    }
});
