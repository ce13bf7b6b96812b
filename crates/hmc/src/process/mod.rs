//! What every hmc process does the same way: children that never outlive it,
//! an orderly stop on SIGINT/SIGTERM, and the real-time scheduling flags.

pub mod children;
pub mod lifecycle;
pub mod rt;

/// An id no other run or job of this host or another is likely to have: the
/// wall clock in ns mixed with this process's id (run ids, Monte Carlo job ids).
pub fn fresh_id() -> u64 {
    unix_time().as_nanos() as u64 ^ u64::from(std::process::id()).rotate_left(32)
}

/// The wall clock as time since the Unix epoch (zero for a clock set before it).
pub fn unix_time() -> std::time::Duration {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
}
