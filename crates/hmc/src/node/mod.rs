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
