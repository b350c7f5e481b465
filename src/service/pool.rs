//! A fixed pool of feature extractors, lent to the threads that serve requests: a request's
//! file is read and decoded, and its features extracted, while its thread holds an extractor,
//! outside the model's lock. The number of frames in work at once is the number of
//! extractors, whatever the number of clients; a request that finds none free waits for one.
//!
//! Lending, not handing work to worker threads: the request's own thread does the work, so a
//! request costs no thread hand-off and wake-up each way (on a VM, ~0.1 ms of a 1 ms frame).

use crate::config::FeatureConfig;
use crate::engine::{Backend, Extractor};
use crate::error::Result;
use std::sync::{Condvar, Mutex};

/// The extractors (module docs).
pub struct Pool {
    free: Mutex<Vec<Extractor>>,
    returned: Condvar,
    /// Extractors, and threads per extractor.
    pub workers: usize,
    /// See [`Pool::workers`].
    pub threads: usize,
}

/// Gives an extractor back to the pool when dropped (also when the work panicked).
struct Lent<'a> {
    pool: &'a Pool,
    ex: Option<Extractor>,
}

impl Drop for Lent<'_> {
    fn drop(&mut self) {
        if let Some(ex) = self.ex.take() {
            // Back in the pool it waits for a request: its threads park rather than spin,
            // so the threads reading the next frame (TCP, DDS) get the cores.
            ex.rest();
            self.pool
                .free
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(ex);
            self.pool.returned.notify_one();
        }
    }
}

impl Pool {
    /// `workers` extractors (0: one per two cores) of `threads` threads each (0: the cores
    /// shared out among them, at most two each: a 640x480 frame is cut into two stripes, so
    /// more threads per frame would idle).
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
        let free = (0..workers)
            .map(|_| Extractor::new(features, Backend::Cpu, threads))
            .collect::<Result<Vec<_>>>()?;
        Ok(Pool {
            free: Mutex::new(free),
            returned: Condvar::new(),
            workers,
            threads,
        })
    }

    /// Runs `work` with an extractor of the pool, on the calling thread (waiting while all
    /// are lent).
    pub fn run<T>(&self, work: impl FnOnce(&mut Extractor) -> Result<T>) -> Result<T> {
        let mut free = self.free.lock().unwrap_or_else(|e| e.into_inner());
        let ex = loop {
            match free.pop() {
                Some(ex) => break ex,
                None => free = self.returned.wait(free).unwrap_or_else(|e| e.into_inner()),
            }
        };
        drop(free);
        let mut lent = Lent {
            pool: self,
            ex: Some(ex),
        };
        work(lent.ex.as_mut().expect("lent until dropped"))
    }
}
