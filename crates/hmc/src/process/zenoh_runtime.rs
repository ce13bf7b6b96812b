//! The threads of Zenoh's runtime in an hmc process. Zenoh 1.x runs its work on
//! five tokio runtimes: `app`, `acc` (accepting links), `net` (opening them),
//! `rx` (reading the links and running the subscribers' callbacks, 2 workers)
//! and `tx`. A sample then crosses threads on its way in: the reactor of the
//! runtime that opened its socket wakes a worker of another runtime, which runs
//! the callback. hmc's processes have a handful of links and small messages:
//! one worker for `acc`, `net` and `rx` together spares those hand-overs
//! (the README's speed figures). Real-time runs keep Zenoh's own runtimes
//! (docs/realtime.md).

/// What hmc's processes give Zenoh's runtime, in the syntax of the
/// `ZENOH_RUNTIME` variable (RON): `rx` and `net` handed over to `acc`, which
/// keeps its one worker. Their threads are then all named `acc-*`.
pub const ZENOH_RUNTIME: &str = "(rx: (handover: acc), net: (handover: acc))";

/// The environment variable Zenoh reads its runtime's settings from, once,
/// when it first starts a runtime.
pub const ZENOH_RUNTIME_VAR: &str = "ZENOH_RUNTIME";

/// Gives Zenoh [`ZENOH_RUNTIME`] unless the user set `ZENOH_RUNTIME`, or
/// unless `real_time` (the process runs under `--rt-priority`): real-time runs
/// keep Zenoh's own runtimes, whose threads each take the priority
/// (docs/realtime.md: beside two CPU hogs they missed no deadline in 5 runs
/// of 60 s; the one runtime missed some in 4 of 8). Call it before any thread
/// starts (it sets this process's environment, which its children inherit).
pub fn choose(real_time: bool) {
    if !real_time && std::env::var_os(ZENOH_RUNTIME_VAR).is_none() {
        std::env::set_var(ZENOH_RUNTIME_VAR, ZENOH_RUNTIME);
    }
}
