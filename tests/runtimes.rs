//! Zenoh's runtimes (`ZENOH_RUNTIME`): the one setting under which Zenoh
//! 1.10.2 deadlocks is refused by name, and the attacks and faults of
//! tests/rogue.rs and tests/faults.rs hold under another setting that gives
//! every runtime a single worker thread.

use crate::common;

use common::{run_with_limit, PLANT};
use std::process::Command;
use std::time::Duration;

/// Zenoh's receive tasks and its socket work on one runtime thread: the
/// setting that hung the supervisor of tests/rogue.rs (docs/realtime.md).
const DEADLOCKS: &str = "(rx: (handover: acc), net: (handover: acc))";

/// One worker for every runtime, the links' work handed to the acceptor's.
const ONE_WORKER_EACH: &str = "(rx: (worker_threads: 1), net: (handover: acc))";

#[test]
fn a_runtime_that_can_deadlock_is_refused_by_name() {
    for runtime in [DEADLOCKS, "(rx: (handover: acc))", "(rx: (handover: net))"] {
        let output = run_with_limit(
            Command::new(PLANT)
                .args(["--no-multicast-scouting", "--wait-timeout=2"])
                .env("ZENOH_RUNTIME", runtime),
            Duration::from_secs(20),
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{runtime} was taken");
        assert!(
            stderr.contains("ZENOH_RUNTIME runs Zenoh's receive tasks (rx) on the runtime that drives its sockets"),
            "{runtime}: {stderr}"
        );
    }
}

/// Set in the environment of the modules re-run under [`ONE_WORKER_EACH`].
const RERUN: &str = "HMC_RUNTIMES_RERUN";

#[test]
fn rogue_and_faults_hold_with_one_worker_per_runtime() {
    assert!(std::env::var_os(RERUN).is_none(), "re-run inside a re-run");
    let output = run_with_limit(
        Command::new(std::env::current_exe().unwrap())
            .args(["rogue::", "faults::", "--test-threads=1"])
            .env("ZENOH_RUNTIME", ONE_WORKER_EACH)
            .env(RERUN, "1"),
        Duration::from_secs(600),
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    let log = format!("{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(
        output.status.success(),
        "with ZENOH_RUNTIME={ONE_WORKER_EACH}: {log}"
    );
    let passed: u32 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("test result: ok. "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(passed >= 17, "only {passed} tests ran: {log}");
}
