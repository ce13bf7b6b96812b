//! Threads that take a share of each vector step. A step of 64 environments
//! lasts tens of microseconds, about what waking a sleeping thread costs on a
//! virtual machine; so a helper spins briefly between steps (up to [`SPIN`])
//! before it parks. A share no helper has started when the caller is done
//! with its own is run by the caller: a helper that is descheduled (the
//! machine busy with other work) or still waking delays no step. And
//! [`Helpers::shares`] times its steps: every [`PERIOD`] steps it tries the
//! other way (alone, or shared) for [`PROBE`] steps and keeps the faster, so
//! that on a busy machine, where a preempted helper would stall the caller,
//! the caller steps alone and the helpers park.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::MutexGuard;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a helper spins for its next job before it parks.
const SPIN: Duration = Duration::from_micros(100);

/// How often the caller polls, spinning, for a share a helper runs before it
/// yields its core between polls (to a descheduled helper, maybe).
const POLLS: u32 = 1 << 12;

/// Steps between two tries of the way not taken.
const PERIOD: u32 = 2048;

/// Steps of each try.
const PROBE: u32 = 16;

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

/// Which way of stepping is faster, shared or alone, by the steps' times.
#[derive(Debug, Default)]
struct Tuner {
    /// Steps taken.
    steps: u32,
    /// Whether stepping alone was the faster at the last try.
    alone: bool,
    /// Smoothed time of a step (s), alone and shared.
    seconds: [Option<f64>; 2],
}

impl Tuner {
    /// Whether the next step goes alone: the faster way, but the other for
    /// the first [`PROBE`] steps of each [`PERIOD`]; chosen again after
    /// them, and after as many steps of the way chosen (the first choice, as
    /// soon as both ways have been timed).
    fn next_alone(&mut self) -> bool {
        let phase = self.steps % PERIOD;
        self.steps = self.steps.wrapping_add(1);
        if phase == PROBE || phase == 2 * PROBE {
            if let [Some(alone), Some(shared)] = self.seconds {
                self.alone = alone < shared;
            }
        }
        if phase < PROBE {
            !self.alone
        } else {
            self.alone
        }
    }

    /// Counts a step's time.
    fn record(&mut self, alone: bool, seconds: f64) {
        let smoothed = &mut self.seconds[usize::from(!alone)];
        *smoothed = Some(smoothed.map_or(seconds, |s| s + (seconds - s) / 8.0));
    }
}

/// `threads - 1` helper threads: with the calling thread, `threads` share
/// each step.
pub struct Helpers {
    helpers: Vec<Helper>,
    tuner: Mutex<Tuner>,
}

impl std::fmt::Debug for Helpers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Helpers({})", self.helpers.len())
    }
}

impl Helpers {
    /// Helpers for `threads` threads in all (none for 1).
    pub fn new(threads: usize) -> std::io::Result<Self> {
        Ok(Self {
            helpers: (1..threads.max(1))
                .map(Helper::spawn)
                .collect::<Result<_, _>>()?,
            tuner: Mutex::default(),
        })
    }

    /// How many threads share a step (the caller's included).
    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    fn tuner(&self) -> MutexGuard<'_, Tuner> {
        self.tuner
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// `work` on consecutive shares of `items`, one a thread, or on all of
    /// them on the calling thread when that has been the faster (see the
    /// module's note); the results share by share, in order.
    pub fn shares<T: Send, R: Send>(
        &self,
        items: &mut [T],
        work: &(impl Fn(&mut [T]) -> R + Sync),
    ) -> Vec<R> {
        if self.helpers.is_empty() {
            return vec![work(items)];
        }
        let alone = self.tuner().next_alone();
        let started = Instant::now();
        let results = if alone {
            vec![work(items)]
        } else {
            let size = items.len().div_ceil(self.threads()).max(1);
            self.map(items.chunks_mut(size).collect(), work)
        };
        self.tuner().record(alone, started.elapsed().as_secs_f64());
        results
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
        for ((part, slot), helper) in parts.zip(slots.iter_mut()).zip(&self.helpers) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tuner_tries_the_other_way_and_keeps_the_faster() {
        let mut tuner = Tuner::default();
        let mut alone_steps = 0;
        for _ in 0..4 * PERIOD {
            let alone = tuner.next_alone();
            alone_steps += u32::from(alone);
            // Alone takes 1 s, shared 2 s: alone wins after the first try.
            tuner.record(alone, if alone { 1.0 } else { 2.0 });
        }
        // The first period tries alone, goes on shared (not timed yet) for
        // PROBE steps, then keeps alone; the later ones try shared only.
        assert_eq!(
            alone_steps,
            PROBE + (PERIOD - 2 * PROBE) + 3 * (PERIOD - PROBE)
        );
    }
}
