//! `vctx ros2`: the service as a ROS 2 node (`vctx::ros2`, feature `ros2`); the model is
//! saved on SIGINT/SIGTERM if it changed, as `vctx serve` does.

use std::path::PathBuf;
use vctx::config::Config;
use vctx::error::{Error, Result};

#[cfg(not(feature = "ros2"))]
pub fn run(_model: Option<PathBuf>, _create: bool, _cfg: Config, _given: bool) -> Result<()> {
    Err(Error::Unsupported {
        what: "vctx ros2".into(),
        why: "this vctx was built without the ROS 2 node: build it with `cargo build --release --features ros2`".into(),
    })
}

#[cfg(feature = "ros2")]
pub fn run(model: Option<PathBuf>, create: bool, cfg: Config, given: bool) -> Result<()> {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let service = crate::serve::open(model, create, &cfg, given, "ros2")?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).map_err(|e| {
            Error::invalid(
                "signal handler",
                e,
                "a process that may handle SIGINT/SIGTERM",
            )
        })?;
    }
    let r = &cfg.ros2;
    eprintln!(
        "vctx ros2: node {}/{} on {} ({}, {})",
        r.namespace.trim_end_matches('/'),
        r.node_name,
        r.image_topic,
        if r.reliable {
            "reliable"
        } else {
            "best effort"
        },
        r.mode
    );
    let run = vctx::ros2::run(Arc::clone(&service), r, stop);
    if let Ok(c) = &run {
        eprintln!(
            "vctx ros2: {} frames received, {} answered, {} dropped",
            c.received, c.answered, c.dropped
        );
    }
    let saved = crate::serve::save_on_exit(&service, "ros2", "exit");
    run?;
    match saved {
        true => Ok(()),
        false => Err(Error::invalid(
            "final save",
            "failed",
            "a writable model path (the error is above)",
        )),
    }
}
