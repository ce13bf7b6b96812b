//! What every hmc process does the same way: children that never outlive it,
//! an orderly stop on SIGINT/SIGTERM, and the real-time scheduling flags.

pub mod children;
pub mod lifecycle;
pub mod rt;

/// An id no other run or job of this host or another is likely to have: the
/// wall clock in ns mixed with this process's id (run ids, Monte Carlo job ids).
pub fn fresh_id() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    nanos ^ u64::from(std::process::id()).rotate_left(32)
}
