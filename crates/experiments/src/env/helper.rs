//! Threads that take a share of each vector step. A step of 64 environments
//! lasts tens of microseconds, about what waking a sleeping thread costs on a
//! virtual machine; so a helper spins briefly between steps (up to [`SPIN`])
//! before it parks. A share no helper has started when the caller is done
//! with its own is run by the caller: a helper that is descheduled (the
//! machine busy with other work) or still waking delays no step, so more
//! threads are never much slower than one.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a helper spins for its next job before it parks.
const SPIN: Duration = Duration::from_micros(100);

/// How often the caller polls, spinning, for a share a helper runs before it
/// yields its core between polls (to a descheduled helper, maybe).
const POLLS: u32 = 1 << 12;

const IDLE: u8 = 0;
const POSTED: u8 = 1;
/// Taken by the helper or by the caller.
const RUNNING: u8 = 2;
const DONE: u8 = 3;
const QUIT: u8 = 4;

type Job = Box<dyn FnOnce() + Send + 'static>;

struct Shared {
    state: AtomicU8,
    job: Mutex<Option<Job>>,
}

/// One helper thread.
struct Helper {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Helper {
    fn spawn(index: usize) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            job: Mutex::new(None),
        });
        let theirs = shared.clone();
        let thread = std::thread::Builder::new()
            .name(format!("hmc-env-{index}"))
            .spawn(move || serve(&theirs))?;
        Ok(Self {
            shared,
            thread: Some(thread),
        })
    }

    fn unpark(&self) {
        if let Some(thread) = &self.thread {
            thread.thread().unpark();
        }
    }
}

impl Shared {
    /// Takes the posted job, if nobody has, and runs it; whether it did.
    fn take_and_run(&self) -> bool {
        if self
            .state
            .compare_exchange(POSTED, RUNNING, Ordering::AcqRel, Ordering::Acquire)
            .is_err()
        {
            return false;
        }
        let job = self
            .job
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .take();
        if let Some(job) = job {
            job();
        }
        true
    }
}

/// The helper's loop: run each job posted, spinning, then parked, between.
fn serve(shared: &Shared) {
    loop {
        let idle_since = Instant::now();
        let mut spins = 0u32;
        loop {
            match shared.state.load(Ordering::Acquire) {
                POSTED => break,
                QUIT => return,
                _ => {}
            }
            spins = spins.wrapping_add(1);
            if !spins.is_multiple_of(64) || idle_since.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::park_timeout(Duration::from_millis(10));
            }
        }
        if shared.take_and_run() {
            shared.state.store(DONE, Ordering::Release);
        }
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.shared.state.store(QUIT, Ordering::Release);
        self.unpark();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// On drop, runs a posted job no helper has taken, or waits until the
/// helper's run of it is done: also when the caller's own share unwinds, so
/// that no job outlives what it borrows.
struct Finish<'a>(&'a Shared);

impl Drop for Finish<'_> {
    fn drop(&mut self) {
        if !self.0.take_and_run() {
            let mut polls = 0u32;
            while self.0.state.load(Ordering::Acquire) != DONE {
                polls = polls.saturating_add(1);
                if polls < POLLS {
                    std::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
        }
        self.0.state.store(IDLE, Ordering::Release);
    }
}

/// A raw pointer that may cross to the helper (it points at a slot the
/// caller keeps alive until the helper is done).
struct Slot<T>(*mut T);
// SAFETY: the slot is written by the helper alone, and read by the caller
// only after the helper has marked its job done.
unsafe impl<T: Send> Send for Slot<T> {}

/// `threads - 1` helper threads: with the calling thread, `threads` share
/// each step.
pub struct Helpers(Vec<Helper>);

impl std::fmt::Debug for Helpers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Helpers({})", self.0.len())
    }
}

impl Helpers {
    /// Helpers for `threads` threads in all (none for 1).
    pub fn new(threads: usize) -> std::io::Result<Self> {
        (1..threads.max(1))
            .map(Helper::spawn)
            .collect::<Result<_, _>>()
            .map(Self)
    }

    /// How many threads share a step (the caller's included).
    pub fn threads(&self) -> usize {
        self.0.len() + 1
    }

    /// `work` on each of `parts`, the first on the calling thread and one on
    /// each helper; the results in order. A panic in any part is resumed here,
    /// after every part has ended.
    pub fn map<T: Send, R: Send>(&self, parts: Vec<T>, work: &(impl Fn(T) -> R + Sync)) -> Vec<R> {
        assert!(parts.len() <= self.threads(), "more parts than threads");
        let mut parts = parts.into_iter();
        let own = parts.next();
        let mut slots: Vec<Option<std::thread::Result<R>>> = Vec::new();
        slots.resize_with(parts.len(), || None);
        let mut finishes = Vec::with_capacity(slots.len());
        for ((part, slot), helper) in parts.zip(slots.iter_mut()).zip(&self.0) {
            let slot = Slot(slot as *mut Option<std::thread::Result<R>>);
            let job: Box<dyn FnOnce() + Send + '_> = Box::new(move || {
                let slot = slot;
                let result = catch_unwind(AssertUnwindSafe(|| work(part)));
                // SAFETY: the caller reads the slot only after this job is done.
                unsafe { *slot.0 = Some(result) };
            });
            // SAFETY: the job borrows `work`, `part` and its slot, all of
            // which outlive it: `Finish` waits for it before this call returns
            // or unwinds.
            let job: Job =
                unsafe { std::mem::transmute::<Box<dyn FnOnce() + Send + '_>, Job>(job) };
            *helper
                .shared
                .job
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner()) = Some(job);
            helper.shared.state.store(POSTED, Ordering::Release);
            helper.unpark();
            finishes.push(Finish(&helper.shared));
        }
        let own = own.map(|part| catch_unwind(AssertUnwindSafe(|| work(part))));
        drop(finishes);
        own.into_iter()
            .chain(
                slots
                    .into_iter()
                    .map(|s| s.expect("a finished job fills its slot")),
            )
            .map(|result| result.unwrap_or_else(|panic| resume_unwind(panic)))
            .collect()
    }
}
