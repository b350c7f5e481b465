//! A fixed pool of extraction workers, each owning a feature extractor: requests' files are
//! read and decoded, and their features extracted, here, outside the model's lock; the number
//! of frames in work at once is the number of workers, whatever the number of clients.

use crate::config::FeatureConfig;
use crate::engine::{Backend, Extractor};
use crate::error::{Error, Result};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

type Job = Box<dyn FnOnce(&mut Extractor) + Send>;

/// The workers (module docs).
pub struct Pool {
    tx: Option<SyncSender<Job>>,
    handles: Vec<JoinHandle<()>>,
    /// Workers, and threads per worker's extractor.
    pub workers: usize,
    /// See [`Pool::workers`].
    pub threads: usize,
}

impl Pool {
    /// `workers` workers (0: one per two cores) whose extractors use `threads` threads each
    /// (0: the cores shared out among the workers, at most two each: a 640x480 frame is cut
    /// into two stripes, so more threads per frame would idle).
    pub fn new(features: &FeatureConfig, workers: usize, threads: usize) -> Result<Pool> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let (workers, threads) = match (workers, threads) {
            (0, 0) => {
                let t = cores.min(2);
                ((cores / t).max(1), t)
            }
            (0, t) => ((cores / t).max(1), t),
            (w, 0) => (w, (cores / w).clamp(1, 2)),
            (w, t) => (w, t),
        };
        let (tx, rx) = sync_channel::<Job>(workers);
        let rx = Arc::new(Mutex::new(rx));
        let mut handles = Vec::with_capacity(workers);
        for i in 0..workers {
            let mut ex = Extractor::new(features, Backend::Cpu, threads)?;
            let rx: Arc<Mutex<Receiver<Job>>> = Arc::clone(&rx);
            let h = std::thread::Builder::new()
                .name(format!("vctx-worker-{i}"))
                .spawn(move || loop {
                    let job = match rx.lock().unwrap_or_else(|e| e.into_inner()).recv() {
                        Ok(j) => j,
                        Err(_) => return,
                    };
                    // A panic in one request's work must not take the worker down.
                    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(&mut ex)));
                })
                .map_err(|e| {
                    Error::invalid(
                        "service.workers",
                        workers,
                        format!("a count the OS can start ({e})"),
                    )
                })?;
            handles.push(h);
        }
        Ok(Pool {
            tx: Some(tx),
            handles,
            workers,
            threads,
        })
    }

    /// Runs `work` on a worker and waits for its result (callers queue while all are busy).
    pub fn run<T: Send + 'static>(
        &self,
        work: impl FnOnce(&mut Extractor) -> Result<T> + Send + 'static,
    ) -> Result<T> {
        let (tx, rx) = std::sync::mpsc::channel();
        let job: Job = Box::new(move |ex| {
            let _ = tx.send(work(ex));
        });
        self.tx
            .as_ref()
            .ok_or_else(|| Error::invalid("service", "shut down", "a running service"))?
            .send(job)
            .map_err(|_| Error::invalid("service", "workers stopped", "running workers"))?;
        rx.recv().unwrap_or_else(|_| {
            Err(Error::invalid(
                "request",
                "failed in its worker",
                "a request the workers can process (this is a bug: please report it)",
            ))
        })
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.tx = None;
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}
