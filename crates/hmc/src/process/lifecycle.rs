//! How an hmc process ends when asked to: SIGINT and SIGTERM request an orderly
//! stop, which the process's loops see through [`interrupted`] (they wake at
//! least every 100 ms); a second signal ends the process at once with the
//! conventional code (130 for SIGINT, 143 for SIGTERM).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

static RECEIVED: OnceLock<Arc<AtomicUsize>> = OnceLock::new();

/// A stop signal that reached this process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interrupt {
    /// The signal number (SIGINT or SIGTERM).
    pub signal: i32,
}

impl Interrupt {
    /// The conventional exit code: 128 + the signal number.
    pub fn exit_code(self) -> u8 {
        u8::try_from(128 + self.signal).unwrap_or(1)
    }

    /// The signal's name.
    pub fn name(self) -> &'static str {
        match self.signal {
            signal_hook::consts::SIGINT => "SIGINT",
            signal_hook::consts::SIGTERM => "SIGTERM",
            _ => "a signal",
        }
    }
}

impl std::fmt::Display for Interrupt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by {}", self.name())
    }
}

impl std::error::Error for Interrupt {}

/// Installs the handlers of SIGINT and SIGTERM (once per process).
pub fn install() -> std::io::Result<()> {
    if RECEIVED.get().is_some() {
        return Ok(());
    }
    let received = RECEIVED
        .get_or_init(|| Arc::new(AtomicUsize::new(0)))
        .clone();
    let armed = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Order matters: the first signal arms the shutdown, the second fires it.
        signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, armed.clone())?;
        signal_hook::flag::register(signal, armed.clone())?;
        signal_hook::flag::register_usize(signal, received.clone(), signal as usize)?;
    }
    Ok(())
}

/// The stop signal received so far, if any.
pub fn interrupted() -> Option<Interrupt> {
    let signal = RECEIVED.get()?.load(Ordering::SeqCst);
    (signal != 0).then(|| Interrupt {
        signal: i32::try_from(signal).unwrap_or(signal_hook::consts::SIGTERM),
    })
}

/// `Err(Interrupt)` once a stop signal was received.
pub fn check() -> Result<(), Interrupt> {
    interrupted().map_or(Ok(()), Err)
}

/// The interrupt that caused `error`, if one did.
pub fn interrupt_of(error: &anyhow::Error) -> Option<Interrupt> {
    error
        .chain()
        .find_map(|e| e.downcast_ref::<Interrupt>().copied())
}

/// How long a process may take to end after a stop signal (the bound is
/// 2 s; children get [`crate::process::children::STOP_GRACE`] of it).
pub const EXIT_DEADLINE: Duration = Duration::from_millis(1900);

/// Starts (once) a thread that ends the process with the conventional code if
/// it still runs [`EXIT_DEADLINE`] after a stop signal: a safety net for
/// commands whose loops do not all look at [`interrupted`]. Output files are
/// written atomically, so nothing half-written is left; children die with the
/// process (see [`crate::process::children`]).
pub fn exit_when_stuck() {
    static STARTED: AtomicBool = AtomicBool::new(false);
    if STARTED.swap(true, Ordering::SeqCst) {
        return;
    }
    let watch = || loop {
        if let Some(interrupt) = interrupted() {
            std::thread::sleep(EXIT_DEADLINE);
            tracing::error!("{interrupt}: not stopped after {EXIT_DEADLINE:?}, exiting");
            std::process::exit(i32::from(interrupt.exit_code()));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if let Err(error) = std::thread::Builder::new()
        .name("hmc-exit-deadline".to_string())
        .spawn(watch)
    {
        tracing::warn!("cannot start the exit-deadline thread: {error}");
    }
}

/// Ends the process (exit code 1, the cause logged) unless the guard is dropped
/// within `limit`: a bound on a call that has none of its own, such as a Zenoh
/// declaration that its runtime never completes.
#[must_use = "the bound lasts as long as the guard"]
pub fn exit_unless_done(limit: Duration, what: &'static str) -> Bound {
    let (done, finished) = std::sync::mpsc::channel::<()>();
    let watch = move || {
        if let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = finished.recv_timeout(limit) {
            tracing::error!(
                "{what}: not done after {:.1} s; Zenoh did not return, exiting",
                limit.as_secs_f64()
            );
            std::process::exit(1);
        }
    };
    if let Err(error) = std::thread::Builder::new()
        .name("hmc-bound".to_string())
        .spawn(watch)
    {
        tracing::warn!("cannot start the thread that bounds {what}: {error}");
    }
    Bound { _done: done }
}

/// The guard of [`exit_unless_done`]: dropping it lifts the bound.
pub struct Bound {
    _done: std::sync::mpsc::Sender<()>,
}
