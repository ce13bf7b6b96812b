//! Zenoh's runtimes (`ZENOH_RUNTIME`): the settings under which Zenoh 1.10.2
//! can deadlock are refused by name, and the attacks and faults of
//! tests/rogue.rs and tests/faults.rs hold under a setting that is taken.

use crate::common;

use common::{run_with_limit, PLANT};
use std::process::Command;
use std::time::Duration;

/// Zenoh's receive tasks and its socket work on one runtime thread: the
/// setting that hung the supervisor of tests/rogue.rs (docs/realtime.md).
const DEADLOCKS: &str = "(rx: (handover: acc), net: (handover: acc))";

/// Another setting under which the supervisor hung (bounded by
/// `--wait-timeout` by then): one receive worker, the links' work handed to
/// the acceptor's runtime.
const ONE_WORKER: &str = "(rx: (worker_threads: 1), net: (handover: acc))";

/// A setting that is taken: other worker counts everywhere, `app` and `tx`
/// with a single worker, nothing handed over.
const OTHER_WORKERS: &str =
    "(rx: (worker_threads: 3), net: (worker_threads: 2), app: (worker_threads: 1), tx: (worker_threads: 1, max_blocking_threads: 2))";

#[test]
fn a_runtime_that_can_deadlock_is_refused_by_name() {
    for (runtime, named) in [
        (DEADLOCKS, "hands rx over to acc"),
        (ONE_WORKER, "hands net over to acc"),
        ("(rx: (worker_threads: 1))", "gives rx 1 worker thread(s)"),
        ("(acc: (handover: app))", "hands acc over to app"),
    ] {
        let output = run_with_limit(
            Command::new(PLANT)
                .args(["--no-multicast-scouting", "--wait-timeout=2"])
                .env("ZENOH_RUNTIME", runtime),
            Duration::from_secs(20),
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{runtime} was taken");
        assert!(
            stderr.contains(&format!("ZENOH_RUNTIME {named}")),
            "{runtime}: {stderr}"
        );
    }
}

/// Set in the environment of the modules re-run under [`OTHER_WORKERS`].
const RERUN: &str = "HMC_RUNTIMES_RERUN";

#[test]
fn rogue_and_faults_hold_with_other_runtime_workers() {
    assert!(std::env::var_os(RERUN).is_none(), "re-run inside a re-run");
    let output = run_with_limit(
        Command::new(std::env::current_exe().unwrap())
            .args(["rogue::", "faults::", "--test-threads=1"])
            .env("ZENOH_RUNTIME", OTHER_WORKERS)
            .env(RERUN, "1"),
        Duration::from_secs(600),
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    let log = format!("{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(
        output.status.success(),
        "with ZENOH_RUNTIME={OTHER_WORKERS}: {log}"
    );
    let passed: u32 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("test result: ok. "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(passed >= 17, "only {passed} tests ran: {log}");
}
