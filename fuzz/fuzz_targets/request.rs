//! The service's request stream: any bytes a client sends (request lines, raw frames that
//! follow them, lies about their size) get one JSON answer per request and never a panic, and
//! the model left behind saves and loads.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::{Arc, OnceLock};
use vctx::service::{logs::Logs, Service};
use vctx::{Config, Model};

/// One service for the whole run (its model learns from the inputs, as a real one would),
/// saving into a scratch folder under the temporary folder (`TMPDIR`: scripts/fuzz.sh gives
/// each run its own and removes it; libFuzzer exits without running destructors).
fn service() -> &'static Arc<Service> {
    static SVC: OnceLock<Arc<Service>> = OnceLock::new();
    SVC.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("vctx-fuzz-request-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("scratch folder");
        let mut m = Model::new(Config::default());
        for (k, name) in ["a", "b"].iter().enumerate() {
            for s in 0..4 {
                let x: Vec<f64> = (0..m.dim())
                    .map(|i| ((i * 7 + s * 13 + k * 29) % 11) as f64 * 0.01 + k as f64)
                    .collect();
                m.train(name, &x, "seed").expect("seed samples train");
            }
        }
        let mut settings = Config::default();
        settings.service.workers = 1;
        // Small caps: the fuzzer explores the limits, not the memory.
        settings.input.max_pixels = 1 << 16;
        settings.input.max_image_bytes = 1 << 20;
        settings.service.max_line_bytes = 1 << 20;
        let logs = Logs::open(&settings.files).expect("no logs");
        Arc::new(Service::new(m, dir.join("m.vctx"), &settings, logs).expect("service"))
    })
}

fuzz_target!(|data: &[u8]| {
    let svc = service();
    let mut out = Vec::new();
    let _ = vctx::service::serve_stream(svc, std::io::Cursor::new(data), &mut out);
    for line in out.split(|&b| b == b'\n').filter(|l| !l.is_empty()) {
        let v: serde_json::Value = serde_json::from_slice(line).expect("every answer is JSON");
        assert!(v.get("ok").is_some_and(|o| o.is_boolean()), "{v}");
    }
    let bytes = svc.state().model().to_bytes();
    vctx::Model::from_bytes(&bytes, std::path::Path::new("fuzzed.vctx"))
        .expect("the model any requests leave loads");
});
