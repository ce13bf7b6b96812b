//! The three process kinds of a run (plant, agent, supervisor) as thin I/O loops
//! over the protocol's state machines. Their Zenoh plumbing is [`crate::link`],
//! the settings they start with [`crate::settings`].

pub mod agent;
pub mod plant;
pub mod supervisor;

/// The longest a loop sleeps before it looks at the stop signals again.
pub const SIGNAL_POLL: std::time::Duration = std::time::Duration::from_millis(100);

/// How long a node's loop may wait for its next input: until its machine's
/// `timeout` (now if that has passed), and at most [`SIGNAL_POLL`].
fn wait_for(timeout: Option<std::time::Instant>) -> std::time::Duration {
    timeout.map_or(SIGNAL_POLL, |t| {
        t.saturating_duration_since(std::time::Instant::now())
            .min(SIGNAL_POLL)
    })
}

/// The next message of `inputs`: looked for without sleeping for up to `spin`
/// first (in lockstep the plant's next correction comes within tens of
/// microseconds, and a sleep on the channel costs a wake-up of the same order),
/// then waited for up to `wait`.
fn recv_spinning<T>(
    inputs: &std::sync::mpsc::Receiver<T>,
    spin: std::time::Duration,
    wait: std::time::Duration,
) -> Result<T, std::sync::mpsc::RecvTimeoutError> {
    use std::sync::mpsc::{RecvTimeoutError, TryRecvError};
    let started = std::time::Instant::now();
    while started.elapsed() < spin.min(wait) {
        match inputs.try_recv() {
            Ok(input) => return Ok(input),
            Err(TryRecvError::Disconnected) => return Err(RecvTimeoutError::Disconnected),
            Err(TryRecvError::Empty) => std::hint::spin_loop(),
        }
    }
    inputs.recv_timeout(wait.saturating_sub(started.elapsed()))
}
