//! The Python package of the environments (crates/gym), built into the tests'
//! virtual environment: its own tests (tests/python/, pytest: the trial equals
//! `hmc simulate` bit for bit, PettingZoo's and Gymnasium's conformance tests,
//! the vector env against Gymnasium's SyncVectorEnv), and a policy served from
//! Python as agent 2 of the real distributed system.

mod common;

use common::{python_with_gym, run_with_limit, scratch, Proc, Role, System, HMC};
use std::process::Command;
use std::time::Duration;

const PYTHON_TESTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/python");

#[test]
fn the_environments_pass_their_python_tests() {
    let python = python_with_gym();
    let output = run_with_limit(
        Command::new(python)
            .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", PYTHON_TESTS])
            .env("HMC", HMC),
        Duration::from_secs(900),
    );
    let says = String::from_utf8_lossy(&output.stdout);
    println!("{says}");
    assert!(
        output.status.success(),
        "pytest failed:\n{says}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // pytest's closing line: at least the tests of test_gym.py ran, none failed.
    let summary = says.lines().last().unwrap_or_default();
    let passed: u32 = summary
        .split_whitespace()
        .zip(summary.split_whitespace().skip(1))
        .find(|(_, word)| word.starts_with("passed"))
        .and_then(|(count, _)| count.parse().ok())
        .unwrap_or(0);
    assert!((10..100).contains(&passed), "{summary}");
}

/// Trained in process, deployed over Zenoh: `hmc_gym.Rlnn(agent=2)` served by
/// `hmc_gym.serve` on `wire` beside hmc-plant, hmc-agent --id 1 and the
/// supervisor (all on `wire`) is, bit for bit, `hmc simulate --learning on`.
fn served_rlnn_is_the_trial_in_process(wire: &str) {
    let python = python_with_gym();
    let dir = scratch("gym", wire);
    let out = dir.path().join("run");
    let schedule = ["--learning=on", "--duration=20", "--seed=4"];
    let wire_flag = format!("--wire={wire}");
    let builder = System::builder(&format!("gym-{wire}"))
        .args(Role::Plant, [wire_flag.as_str()])
        .agent_args(1, [wire_flag.as_str()])
        .supervisor_args([wire_flag.as_str(), "--json"])
        .supervisor_args(schedule)
        .supervisor_args([format!("--out={}", out.display())]);
    let mut plant = builder.start_role(Role::Plant);
    let mut agent1 = builder.start_role(Role::Agent(1));
    let script = format!(
        "import sys, hmc_gym\n\
         learner = hmc_gym.Rlnn(agent=2, seed=4, set={{'trial.duration_s': 20.0, \
         'trial.phases': [{{'start_s': 0.0, 'mode': 'learning'}}]}})\n\
         code = hmc_gym.serve(learner, agent=2, connect=['{}', '{}'], namespace='{}', wire='{wire}')\n\
         print('ticks', learner.tick, file=sys.stderr)\n\
         sys.exit(code)\n",
        builder.plant_endpoint(),
        builder.supervisor_endpoint(),
        builder.namespace()
    );
    let mut served = Proc::start("python agent 2", Command::new(python).args(["-c", &script]));
    let mut supervisor = builder.start_role(Role::Supervisor);
    let output = supervisor.wait(Duration::from_secs(120));
    assert!(
        output.status.success(),
        "supervisor:\n{}\npython:\n{}",
        String::from_utf8_lossy(&output.stderr),
        served.stderr()
    );
    let distributed: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    for (name, process) in [
        ("plant", &mut plant),
        ("agent 1", &mut agent1),
        ("python", &mut served),
    ] {
        let status = process.wait_timeout(Duration::from_secs(20));
        assert!(status.is_some_and(|s| s.success()), "{name}: {status:?}");
    }
    assert!(
        served.stderr().contains("ticks 2000"),
        "{}",
        served.stderr()
    );
    assert!(!served.stderr().contains("refused"), "{}", served.stderr());
    let simulate = run_with_limit(
        Command::new(HMC)
            .args(["simulate", "--json"])
            .args(schedule),
        Duration::from_secs(60),
    );
    assert!(simulate.status.success());
    let in_process: serde_json::Value = serde_json::from_slice(&simulate.stdout).unwrap();
    assert_eq!(distributed, in_process);
    assert!(distributed["rms_interaction_n"].as_f64().unwrap() < 5.0);
}

#[test]
fn an_rlnn_served_from_python_on_postcard_is_the_trial_in_process_bit_for_bit() {
    served_rlnn_is_the_trial_in_process("postcard");
}

#[test]
fn an_rlnn_served_from_python_on_json_is_the_trial_in_process_bit_for_bit() {
    served_rlnn_is_the_trial_in_process("json");
}
