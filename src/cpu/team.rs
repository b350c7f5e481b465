//! A fixed team of threads for the parallel sections of one frame: the calling thread works
//! too, and idle helpers spin for a while before they park.
//!
//! Why not rayon here: `ThreadPool::install` from a thread outside the pool parks the caller on
//! a latch and wakes a worker, and a frame of the streamed engine has one parallel section per
//! octave. On the 2-vCPU VM this project is measured on, those hand-offs cost ~0.3–0.45 ms a
//! frame (a 320x240 frame, ~1 ms on one thread, was no faster on two). Here a section starts
//! when the caller bumps an epoch counter that the helpers are already watching, and the
//! caller claims items itself, so nothing sleeps between a frame's sections.
//!
//! Idle helpers spin for [`SPIN`] and then park, so a service that extracts a frame every
//! 33 ms burns at most that much of a core per frame and helper; a parked helper is woken by
//! the next section, and the caller starts on the items meanwhile. [`Team::rest`] says that no
//! section follows soon (a service's extractor back in its pool, waiting for a request): the
//! helpers park at once instead of spinning, leaving the core to the threads that bring the
//! next frame (on a 2-core robot the DDS or TCP threads and the camera driver).

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle helper watches for the next section before it parks: longer than the gap
/// between a frame's sections and between frames extracted back to back.
pub const SPIN: Duration = Duration::from_micros(500);

/// The section every member runs: a type-erased `&(dyn Fn() + Sync)` whose lifetime
/// [`Team::broadcast`] guarantees (it returns only after every helper has finished with it).
type Job = *const (dyn Fn() + Sync + 'static);

struct Shared {
    /// Bumped once per section (and once at shutdown); helpers run the job when it changes.
    epoch: AtomicU64,
    /// The current section's job, written by the caller before it bumps `epoch`.
    job: UnsafeCell<Option<Job>>,
    /// Helpers that have finished the current section.
    done: AtomicUsize,
    /// Per helper: 0 while it runs or spins; once it parks (or is about to), 1 + the epoch it
    /// has seen, so that only a later epoch unparks it (a caller delayed between its bump and
    /// its look at the flags must not spend the wake-up of a helper that already ran that
    /// section: the helper would park again and miss the next one).
    parked: Vec<AtomicU64>,
    /// A helper's job panicked in the current section.
    panicked: AtomicBool,
    stop: AtomicBool,
    /// How long an idle helper spins before it parks ([`SPIN`]).
    spin: Duration,
    /// Set by [`Team::rest`], cleared by the next section: idle helpers park now.
    resting: AtomicBool,
    /// A section is running: [`Team::broadcast`] takes `&self`, so two threads (or a job of
    /// its own) could call it at once; that is refused, not raced.
    busy: AtomicBool,
}

// SAFETY: `job` is written only by the caller while no helper reads it (before the epoch bump
// that publishes it, after every helper has acknowledged the previous one) and read by helpers
// only between that bump and their acknowledgement.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// The calling thread plus `threads − 1` helper threads.
pub struct Team {
    shared: Arc<Shared>,
    helpers: Vec<JoinHandle<()>>,
}

impl Team {
    /// A team of `threads` members (the caller and `threads − 1` helpers, named `vctx-team-i`).
    pub fn new(threads: usize) -> std::io::Result<Team> {
        Team::with_spin(threads, SPIN)
    }

    /// [`Team::new`] with idle helpers spinning for `spin` before they park.
    fn with_spin(threads: usize, spin: Duration) -> std::io::Result<Team> {
        let helpers = threads.max(1) - 1;
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            done: AtomicUsize::new(0),
            parked: (0..helpers).map(|_| AtomicU64::new(0)).collect(),
            panicked: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            spin,
            resting: AtomicBool::new(false),
            busy: AtomicBool::new(false),
        });
        let mut team = Team {
            shared,
            helpers: Vec::with_capacity(helpers),
        };
        for i in 0..helpers {
            let shared = Arc::clone(&team.shared);
            let handle = std::thread::Builder::new()
                .name(format!("vctx-team-{i}"))
                .spawn(move || helper(&shared, i))?;
            team.helpers.push(handle);
        }
        Ok(team)
    }

    /// Members, the caller included.
    #[cfg(test)]
    pub fn size(&self) -> usize {
        self.helpers.len() + 1
    }

    /// Helpers parked now.
    #[cfg(test)]
    fn parked(&self) -> usize {
        let s = &*self.shared;
        s.parked
            .iter()
            .filter(|p| p.load(Ordering::SeqCst) != 0)
            .count()
    }

    /// No section follows soon: idle helpers park now instead of spinning (the next section
    /// wakes them, as after [`SPIN`]).
    pub fn rest(&self) {
        self.shared.resting.store(true, Ordering::Release);
    }

    /// Runs `f` once on every member, the caller included, and returns when all have finished.
    /// A panic in any member is re-raised here, after the others have finished. One section at
    /// a time: a call while another runs (from another thread, or from inside `f`) panics.
    pub fn broadcast(&self, f: &(dyn Fn() + Sync)) {
        let s = &*self.shared;
        if self.helpers.is_empty() {
            return f();
        }
        assert!(
            !s.busy.swap(true, Ordering::Acquire),
            "Team::broadcast called while a section of the same team runs"
        );
        struct Idle<'a>(&'a AtomicBool);
        impl Drop for Idle<'_> {
            fn drop(&mut self) {
                self.0.store(false, Ordering::Release);
            }
        }
        let _idle = Idle(&s.busy);
        // SAFETY: only the lifetime is erased; the pointer is not used after this call returns
        // (every helper acknowledges the section before we return, even when `f` panics).
        let job: Job = unsafe { std::mem::transmute::<&(dyn Fn() + Sync), Job>(f) };
        // SAFETY: no helper reads `job` now: all acknowledged the previous section.
        unsafe { *s.job.get() = Some(job) };
        s.done.store(0, Ordering::Relaxed);
        s.panicked.store(false, Ordering::Relaxed);
        // Published by the epoch bump: a helper that sees the new epoch runs it whatever it
        // read of `resting`, and after the section it spins again.
        s.resting.store(false, Ordering::Relaxed);
        let epoch = s.epoch.fetch_add(1, Ordering::SeqCst) + 1;
        for (p, h) in s.parked.iter().zip(&self.helpers) {
            let w = p.load(Ordering::SeqCst);
            if w != 0
                && w - 1 < epoch
                && p.compare_exchange(w, 0, Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok()
            {
                h.thread().unpark();
            }
        }
        let mine = catch_unwind(AssertUnwindSafe(f));
        let mut spins = 0u32;
        while s.done.load(Ordering::Acquire) < self.helpers.len() {
            spins = spins.saturating_add(1);
            if spins < 1 << 14 {
                std::hint::spin_loop();
            } else {
                // A helper was descheduled: let it run.
                std::thread::yield_now();
            }
        }
        if let Err(payload) = mine {
            resume_unwind(payload);
        }
        if s.panicked.load(Ordering::Relaxed) {
            panic!("a vctx-team helper panicked (see its message above)");
        }
    }

    /// Calls `f` on every item, the items spread over the members as they become free (each
    /// item exactly once, in no fixed order across members).
    pub fn for_each_mut<T: Send>(&self, items: &mut [T], f: impl Fn(&mut T) + Sync) {
        if self.helpers.is_empty() || items.len() < 2 {
            return items.iter_mut().for_each(f);
        }
        /// The slice as a pointer the members share (a method, so closures capture the whole).
        struct Items<T>(*mut T, usize);
        // SAFETY: each index is claimed by one member only (the counter below).
        unsafe impl<T: Send> Sync for Items<T> {}
        impl<T> Items<T> {
            /// Item `i`, when `i` is in bounds.
            fn get(&self, i: usize) -> Option<*mut T> {
                // SAFETY: in bounds of the slice the pointer came from.
                (i < self.1).then(|| unsafe { self.0.add(i) })
            }
        }
        let items = Items(items.as_mut_ptr(), items.len());
        let next = AtomicUsize::new(0);
        // SAFETY: each index comes from the counter once, and the slice outlives the broadcast.
        self.broadcast(&|| {
            while let Some(item) = items.get(next.fetch_add(1, Ordering::Relaxed)) {
                f(unsafe { &mut *item });
            }
        });
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        let s = &*self.shared;
        s.stop.store(true, Ordering::SeqCst);
        s.epoch.fetch_add(1, Ordering::SeqCst);
        for h in &self.helpers {
            h.thread().unpark();
        }
        for h in self.helpers.drain(..) {
            let _ = h.join();
        }
    }
}

/// A helper's life: wait for a new section, run it, acknowledge it.
fn helper(s: &Shared, i: usize) {
    let mut seen = 0;
    loop {
        seen = wait(s, i, seen);
        if s.stop.load(Ordering::SeqCst) {
            return;
        }
        // SAFETY: published before the epoch bump we saw; valid until we acknowledge.
        let job = unsafe { (*s.job.get()).expect("a section has a job") };
        if catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() })).is_err() {
            s.panicked.store(true, Ordering::Relaxed);
        }
        s.done.fetch_add(1, Ordering::Release);
    }
}

/// Waits until the epoch differs from `seen` and returns it: spins for the team's spin time
/// (or until [`Team::rest`]), then parks.
fn wait(s: &Shared, i: usize, seen: u64) -> u64 {
    let start = Instant::now();
    let mut spins = 0u32;
    loop {
        let e = s.epoch.load(Ordering::Acquire);
        if e != seen {
            return e;
        }
        std::hint::spin_loop();
        spins += 1;
        if spins.is_multiple_of(256)
            && (s.resting.load(Ordering::Acquire) || start.elapsed() > s.spin)
        {
            break;
        }
    }
    // Announce the park, then look again: either we see the new epoch, or the caller (which
    // bumps the epoch before it reads `parked`) sees the flag and unparks us. A wake-up can be
    // stale (an unpark whose epoch we already saw): then we look and park again.
    s.parked[i].store(seen + 1, Ordering::SeqCst);
    loop {
        let e = s.epoch.load(Ordering::SeqCst);
        if e != seen {
            s.parked[i].store(0, Ordering::SeqCst);
            return e;
        }
        std::thread::park();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ends the test binary with a failure if `done` is not signalled in time: a lost wake-up
    /// hangs a section, and a hang should fail, not stall CI.
    fn watchdog(what: &'static str) -> std::sync::mpsc::Sender<()> {
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        std::thread::spawn(move || {
            if rx.recv_timeout(Duration::from_secs(120)).is_err() {
                eprintln!("{what}: a section did not finish in 120 s (lost wake-up?)");
                std::process::exit(101);
            }
        });
        tx
    }

    #[test]
    fn every_item_is_visited_once_and_sections_follow_each_other() {
        // More members than cores (5 on CI's 2) delays the caller between its epoch bump and
        // its look at the parked flags: that is how a stale wake-up once lost a helper.
        let done = watchdog("every_item_is_visited_once");
        for threads in [1, 2, 3, 5] {
            let team = Team::new(threads).unwrap();
            assert_eq!(team.size(), threads);
            let mut items: Vec<u64> = (0..37).collect();
            for round in 0..1000u64 {
                team.for_each_mut(&mut items, |v| *v += round);
                // Idle long enough now and then for the helpers to park.
                if round % 50 == 0 {
                    std::thread::sleep(SPIN * 3);
                }
            }
            let added: u64 = (0..1000).sum();
            for (i, v) in items.iter().enumerate() {
                assert_eq!(*v, i as u64 + added, "item {i} with {threads} threads");
            }
        }
        done.send(()).unwrap();
    }

    #[test]
    fn resting_helpers_park_at_once_and_the_next_sections_wake_them() {
        // An hour's spin: only `rest` parks the helpers before the watchdog fires.
        let done = watchdog("resting_helpers_park_at_once");
        let team = Team::with_spin(3, Duration::from_secs(3600)).unwrap();
        let mut items = vec![0u64; 16];
        for round in 1..=50u64 {
            team.for_each_mut(&mut items, |v| *v += round);
            if round % 10 == 0 {
                team.rest();
                while team.parked() < 2 {
                    std::thread::yield_now();
                }
            }
        }
        assert_eq!(items, vec![(1..=50).sum::<u64>(); 16]);
        // After a section the helpers spin again (`rest` was cleared): none parks.
        team.for_each_mut(&mut items, |v| *v += 1);
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(team.parked(), 0);
        done.send(()).unwrap();
    }

    #[test]
    fn a_section_started_inside_a_section_is_refused() {
        let team = Team::new(2).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.broadcast(&|| team.broadcast(&|| ()))
        }));
        assert!(r.is_err());
        // The team is idle again afterwards.
        let mut items = vec![2u32; 4];
        team.for_each_mut(&mut items, |v| *v += 1);
        assert_eq!(items, vec![3; 4]);
    }

    #[test]
    fn a_panic_in_a_member_reaches_the_caller_and_the_team_still_works() {
        let team = Team::new(2).unwrap();
        let mut items = vec![0u32; 8];
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.for_each_mut(&mut items, |v| {
                if *v == 0 {
                    panic!("item failed");
                }
            })
        }));
        assert!(r.is_err());
        let mut items = vec![1u32; 8];
        team.for_each_mut(&mut items, |v| *v *= 3);
        assert_eq!(items, vec![3; 8]);
    }
}
