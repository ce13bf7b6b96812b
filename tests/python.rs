//! An agent in another language: the Python example (`examples/python/hmc_agent.py`,
//! `hmc_gym.serve` on Eclipse Zenoh's Python API) takes agent 2's place on the
//! JSON wire, beside the Rust plant, agent 1 and supervisor.

mod common;

use common::{run_with_limit, scratch, Proc, Role, System, HMC};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const SCRIPT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../examples/python/hmc_agent.py"
);

/// The columns of a trace CSV (ticks.csv or `hmc simulate --trace`), by name.
fn columns(path: &Path) -> Vec<(String, Vec<String>)> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut columns: Vec<(String, Vec<String>)> =
        header.iter().map(|h| (h.to_string(), Vec::new())).collect();
    for line in lines {
        for (column, cell) in columns.iter_mut().zip(line.split(',')) {
            column.1.push(cell.to_string());
        }
    }
    columns
}

/// With `dx = 0` from the Python agent 2, the run is, bit for bit, the run in
/// process with agent 2 switched off: the same summary, and every column of the
/// trace but agent 2's net outputs (the Python agent has no net; it reports 0).
#[test]
fn a_python_agent_2_sending_dx_0_equals_agent_2_switched_off_in_process() {
    let dir = scratch("python", "agent2");
    let out = dir.path().join("run");
    let schedule = ["--duration=30"];
    let builder = System::builder("python")
        .args(Role::Plant, ["--wire=json"])
        .agent_args(1, ["--wire=json"])
        .supervisor_args(["--wire=json", "--json"])
        .supervisor_args(schedule)
        .supervisor_args([format!("--out={}", out.display())]);
    let mut plant = builder.start_role(Role::Plant);
    let mut agent1 = builder.start_role(Role::Agent(1));
    let mut python = Proc::start(
        "python agent 2",
        Command::new(common::python_with_gym()).arg(SCRIPT).args([
            "--id=2",
            "--wire=json",
            "-e",
            builder.plant_endpoint(),
            "-e",
            builder.supervisor_endpoint(),
            "--namespace",
            builder.namespace(),
        ]),
    );
    let mut supervisor = builder.start_role(Role::Supervisor);
    let output = supervisor.wait(Duration::from_secs(120));
    assert!(
        output.status.success(),
        "supervisor:\n{}\npython:\n{}",
        String::from_utf8_lossy(&output.stderr),
        python.stderr()
    );
    let distributed: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    for (name, process) in [("plant", &mut plant), ("agent 1", &mut agent1)] {
        let status = process.wait_timeout(Duration::from_secs(20));
        assert!(status.is_some_and(|s| s.success()), "{name}: {status:?}");
    }
    let status = python.wait_timeout(Duration::from_secs(20));
    assert!(
        status.is_some_and(|s| s.success()),
        "python: {status:?}\n{}",
        python.stderr()
    );
    assert!(
        python.stderr().contains("ready for run"),
        "{}",
        python.stderr()
    );

    let trace = dir.path().join("in-process.csv");
    let simulate = |set: &[&str]| {
        let output = run_with_limit(
            Command::new(HMC)
                .args(["simulate", "--json"])
                .args(schedule)
                .args(set)
                .arg(format!("--trace={}", trace.display())),
            Duration::from_secs(60),
        );
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&output.stdout).unwrap()
    };
    // Agent 2 learning in process is another run (so this test can fail).
    assert_ne!(distributed, simulate(&[]));
    let in_process = simulate(&["--set", "trial.switched_off=[2]"]);
    assert_eq!(distributed, in_process);

    let (ours, theirs) = (columns(&out.join("ticks.csv")), columns(&trace));
    assert_eq!(ours.len(), theirs.len());
    for ((name, ours), (their_name, theirs)) in ours.iter().zip(&theirs) {
        assert_eq!(name, their_name);
        assert_eq!(ours.len(), 3000, "{name}: one row per tick");
        match name.as_str() {
            // The Python agent has no nets: it reports mu = sigma = r_hat = 0.
            "mu2_mm" | "sigma2_mm" | "r_hat2" => {
                assert!(
                    ours.iter().all(|v| v.parse::<f64>().unwrap() == 0.0),
                    "{name}"
                )
            }
            _ => assert!(ours == theirs, "column {name} differs"),
        }
    }
    let dx2 = &ours.iter().find(|(name, _)| name == "dx2_mm").unwrap().1;
    assert!(dx2.iter().all(|v| v.parse::<f64>().unwrap() == 0.0));
}
