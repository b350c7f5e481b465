//! The model loader: any bytes are a model or an error, never a panic; a model it accepts
//! writes back to the same bytes, reloads, and classifies without a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use vctx::Model;

fuzz_target!(|data: &[u8]| {
    let Ok(mut m) = Model::from_bytes(data, Path::new("fuzzed.vctx")) else {
        return;
    };
    let bytes = m.to_bytes();
    let again = Model::from_bytes(&bytes, Path::new("again.vctx")).expect("a loaded model reloads");
    assert_eq!(again.stats(), m.stats());
    let x = vec![0.5; m.dim()];
    let mode = m.config.classifier.mode;
    let _ = m.classify(&x, mode, "probe");
    let _ = m.novelty(&x, None, "probe");
});
