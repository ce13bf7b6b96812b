//! Real-time conventions of control frameworks for the tick-critical threads:
//! `--rt-priority N` runs them under `SCHED_FIFO` at priority N (the plant's
//! tick loop, the threads that deliver its corrections and the agents' force
//! callbacks), `--lock-memory` locks the process's pages (`mlockall`) so that
//! no page fault stalls a tick. Logging, recording and everything else keep the
//! normal scheduler. Without the privilege (`CAP_SYS_NICE`, an `rtprio` limit,
//! `CAP_IPC_LOCK` or a `memlock` limit) the process warns once and runs as
//! usual. See docs/realtime.md.

use crate::process::children::ToArgs;
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};

/// The real-time settings of the plant and the agents (and `hmc launch`,
/// which passes them on).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RtSettings {
    /// The `SCHED_FIFO` priority of the tick-critical threads (1-99), if any.
    pub rt_priority: Option<u8>,
    /// Lock all of the process's memory in RAM (mlockall).
    pub lock_memory: bool,
}

/// The priority asked for (0: none).
static PRIORITY: AtomicU8 = AtomicU8::new(0);
/// Whether the missing privilege was reported already.
static WARNED: AtomicBool = AtomicBool::new(false);

thread_local! {
    static ENTERED: Cell<bool> = const { Cell::new(false) };
}

impl RtSettings {
    /// Applies the process-wide part (locked memory) and remembers the priority
    /// for [`enter_tick_thread`].
    pub fn apply(&self) {
        PRIORITY.store(self.rt_priority.unwrap_or(0), Ordering::SeqCst);
        if self.lock_memory {
            // SAFETY: mlockall(2) with valid flags; it only changes paging.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
                let error = std::io::Error::last_os_error();
                tracing::warn!(
                    "--lock-memory: cannot lock the process's memory ({error}): it needs CAP_IPC_LOCK \
                     or a memlock limit above the process's size (docs/realtime.md); running unlocked"
                );
            } else {
                tracing::info!("memory locked (mlockall)");
            }
        }
    }
}

impl ToArgs for RtSettings {
    fn to_args(&self) -> Vec<String> {
        let mut words = Vec::new();
        if let Some(priority) = self.rt_priority {
            words.push(format!("--rt-priority={priority}"));
        }
        if self.lock_memory {
            words.push("--lock-memory".to_string());
        }
        words
    }
}

/// Puts the calling thread under `SCHED_FIFO` at the `--rt-priority` asked
/// for (once per thread; nothing without the flag). Call it on a tick-critical
/// thread; a missing privilege is logged once per process.
pub fn enter_tick_thread() {
    let priority = PRIORITY.load(Ordering::Relaxed);
    if priority == 0 || ENTERED.with(|entered| entered.replace(true)) {
        return;
    }
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pthread_setschedparam on the calling thread with a valid policy
    // and parameter.
    let error =
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    let thread = std::thread::current();
    let name = thread.name().unwrap_or("unnamed");
    if error == 0 {
        tracing::debug!(thread = name, priority, "SCHED_FIFO");
    } else if !WARNED.swap(true, Ordering::SeqCst) {
        tracing::warn!(
            "--rt-priority {priority}: cannot use SCHED_FIFO ({}): it needs CAP_SYS_NICE \
             (e.g. `setcap cap_sys_nice+ep`) or an rtprio limit in /etc/security/limits.conf \
             (docs/realtime.md); the tick threads run at normal priority",
            std::io::Error::from_raw_os_error(error)
        );
    }
}

/// How many nice steps the supervisor takes below the tick-critical processes:
/// it hears and records every tick, but none waits for it.
pub const SUPERVISOR_NICE: i32 = 10;

/// Lowers the calling thread, and the threads it starts from now on, by
/// [`SUPERVISOR_NICE`] steps (at most to 19; Linux applies nice per thread and
/// new threads inherit it). On a machine that the plant, the agents and the
/// supervisor share, the tick's critical path then wins every contest for a core.
pub fn yield_to_tick_threads() {
    let nice = (current_nice() + SUPERVISOR_NICE).min(19);
    // SAFETY: setpriority(2) on the calling thread (who 0) with a valid nice value.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } != 0 {
        let error = std::io::Error::last_os_error();
        tracing::warn!("cannot lower the supervisor's priority to nice {nice}: {error}");
    }
}

/// The nice value of the calling thread.
pub fn current_nice() -> i32 {
    // SAFETY: getpriority(2) on the calling thread; -1 is a valid result, so
    // errno is what tells failure apart (it cannot fail for who 0).
    unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }
}

/// The scheduling policy of the calling thread (`SCHED_FIFO`, `SCHED_OTHER`, ...).
pub fn current_policy() -> i32 {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pthread_getschedparam on the calling thread into valid pointers.
    unsafe {
        libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param);
    }
    policy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yielding_lowers_the_thread_and_what_it_starts_by_ten_nice_steps() {
        let (before, after, child) = std::thread::spawn(|| {
            let before = current_nice();
            yield_to_tick_threads();
            let child = std::thread::spawn(current_nice).join().unwrap();
            (before, current_nice(), child)
        })
        .join()
        .unwrap();
        assert_eq!(after, (before + SUPERVISOR_NICE).min(19));
        assert_eq!(child, after, "a thread started after inherits it");
        assert!(after > before || before == 19);
    }

    #[test]
    fn only_the_thread_that_enters_changes_policy() {
        // Nothing without the flag.
        let before = current_policy();
        enter_tick_thread();
        assert_eq!(current_policy(), before);

        RtSettings {
            rt_priority: Some(10),
            lock_memory: false,
        }
        .apply();
        let entered = std::thread::spawn(|| {
            enter_tick_thread();
            current_policy()
        })
        .join()
        .unwrap();
        PRIORITY.store(0, Ordering::SeqCst);
        // With the privilege (root with CAP_SYS_NICE, as here and in CI) the
        // thread runs under SCHED_FIFO; without it, it stays and the warning is out.
        assert!(
            entered == libc::SCHED_FIFO || (entered == before && WARNED.load(Ordering::SeqCst)),
            "policy {entered}"
        );
        // The test's own thread was not touched.
        assert_eq!(current_policy(), before);
    }
}
