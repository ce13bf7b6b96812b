//! What every hmc process does the same way: children that never outlive it,
//! an orderly stop on SIGINT/SIGTERM, and the real-time scheduling flags.

pub mod children;
pub mod lifecycle;
pub mod rt;
