//! Process faults, with real processes: an agent frozen (SIGSTOP) in real time,
//! the plant killed (SIGKILL) in lockstep.

mod common;

use common::{free_port, scratch, AGENT, HMC, PLANT};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The four processes of one system, killed (and continued, if stopped) on drop.
struct System {
    children: Vec<Child>,
}

const PLANT_INDEX: usize = 0;
const AGENT_2: usize = 2;
const SUPERVISOR: usize = 3;

impl System {
    fn start(name: &str, supervise: &[&str]) -> Self {
        let namespace = format!("hmc-faults-{name}-{}", std::process::id());
        let plant = format!("tcp/127.0.0.1:{}", free_port());
        let supervisor = format!("tcp/127.0.0.1:{}", free_port());
        let common = [
            "--mode",
            "peer",
            "--no-multicast-scouting",
            "--namespace",
            namespace.as_str(),
        ];
        let spawn = |program: &str, head: &[&str], args: &[&str]| {
            Command::new(program)
                .args(head)
                .args(common)
                .args(args)
                .env("RUST_LOG", "warn")
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        };
        let mut children = vec![spawn(PLANT, &[], &["-l", &plant, "--wait-timeout=30"])];
        for id in ["--id=1", "--id=2"] {
            children.push(spawn(AGENT, &[], &[id, "-e", &plant, "-e", &supervisor]));
        }
        let mut args = vec!["-l", supervisor.as_str(), "-e", plant.as_str()];
        args.extend_from_slice(supervise);
        children.push(spawn(HMC, &["supervise"], &args));
        Self { children }
    }

    fn signal(&self, index: usize, signal: &str) {
        let pid = self.children[index].id().to_string();
        assert!(Command::new("kill")
            .args([signal, &pid])
            .status()
            .unwrap()
            .success());
    }

    fn wait(&mut self, index: usize, limit: Duration) -> ExitStatus {
        let started = Instant::now();
        loop {
            if let Some(status) = self.children[index].try_wait().unwrap() {
                return status;
            }
            assert!(
                started.elapsed() < limit,
                "process {index} still running after {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn stderr(&mut self, index: usize) -> String {
        use std::io::Read;
        let mut text = String::new();
        self.children[index]
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut text)
            .unwrap();
        text
    }
}

impl Drop for System {
    fn drop(&mut self) {
        for child in &mut self.children {
            Command::new("kill")
                .args(["-CONT", &child.id().to_string()])
                .stderr(Stdio::null())
                .status()
                .ok();
            child.kill().ok();
            child.wait().ok();
        }
    }
}

fn wait_for_ticks(csv: &Path, bytes: u64) {
    let started = Instant::now();
    while std::fs::metadata(csv).map_or(0, |m| m.len()) < bytes {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the run never started"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Real time: agent 2 frozen mid-run. The plant holds dx = 0 for actuator 2 from
/// the first missed deadline and finishes the run; the supervisor names the
/// silent agent and the tick; the plant's report counts the missed deadlines.
#[test]
fn a_frozen_agent_in_real_time_falls_back_to_dx_zero_and_is_reported() {
    let out = scratch("faults", "sigstop");
    let out_arg = format!("--out={}", out.display());
    let mut system = System::start(
        "sigstop",
        &[
            "--clock=realtime",
            "--duration=6",
            "--learning=on",
            &out_arg,
        ],
    );
    wait_for_ticks(&out.join("ticks.csv.partial"), 40_000);
    system.signal(AGENT_2, "-STOP");
    let status = system.wait(SUPERVISOR, Duration::from_secs(30));
    let says = system.stderr(SUPERVISOR);
    assert!(
        status.success(),
        "the run should finish on the fallback: {says}"
    );
    assert!(says.contains("agent 2 silent since tick"), "{says}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("realtime.json")).unwrap()).unwrap();
    let missed = report["missed_deadlines"][1].as_u64().unwrap();
    let first = report["first_missed_tick"][1].as_u64().unwrap();
    println!("agent 2: {missed} missed deadlines from tick {first}; {report}");
    // Frozen for the last 3 s or more of a 6-s run: at least 300 ticks without
    // an answer (a loaded machine may add a few early misses).
    assert!(missed >= 250, "{report}");
    assert!(first < 600, "{report}");
    // ticks.csv records what the plant applied: dx2 = 0 wherever it held it,
    // and its held ticks, the plant's report and the supervisor's log agree.
    let csv = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let (dx2, held2) = (column("dx2_mm"), column("held2"));
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let held: Vec<usize> = (0..rows.len())
        .filter(|&k| rows[k][held2] == "true")
        .collect();
    for &k in &held {
        assert_eq!(rows[k][dx2].parse::<f64>().unwrap(), 0.0, "tick {k}");
    }
    assert_eq!(
        held.len() as u64,
        missed,
        "held ticks in ticks.csv vs realtime.json"
    );
    assert_eq!(
        held.first().copied(),
        Some(first as usize),
        "first held tick"
    );
    assert!(
        says.contains(&format!("agent 2 silent since tick {first} ")),
        "the supervisor's log names another first tick than realtime.json ({first}): {says}"
    );
    drop(system);
    std::fs::remove_dir_all(out).ok();
}

/// Lockstep: the plant killed mid-run. Both agents and the supervisor exit with
/// an error naming the plant, and the recording made so far stays readable.
#[test]
fn a_killed_plant_stops_agents_and_supervisor_and_the_recording_survives() {
    let out = scratch("faults", "plant-kill");
    let out_arg = format!("--out={}", out.display());
    // A long run, so that the kill lands in its middle however loaded the machine.
    let mut system = System::start(
        "plant-kill",
        &["--tick-timeout-ms=1000", "--duration=1200", &out_arg],
    );
    let partial = out.join("ticks.csv.partial");
    wait_for_ticks(&partial, 100_000);
    system.signal(PLANT_INDEX, "-KILL");
    for index in [1, AGENT_2, SUPERVISOR] {
        let status = system.wait(index, Duration::from_secs(15));
        let says = system.stderr(index);
        assert!(!status.success(), "process {index} should fail");
        assert!(says.contains("plant"), "process {index}: {says}");
    }
    let text = std::fs::read_to_string(&partial).unwrap();
    let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
    let rows = reader.records().filter(|r| r.is_ok()).count();
    assert!(rows >= 300, "only {rows} rows survived");
    drop(system);
    std::fs::remove_dir_all(out).ok();
}

/// A Monte Carlo study killed (SIGKILL) in the middle loses no finished trial:
/// `--resume` runs only the others and ends with the files of an uninterrupted run.
#[test]
fn a_killed_monte_carlo_resumes_to_the_uninterrupted_result() {
    let killed = scratch("faults", "mc-killed");
    let clean = scratch("faults", "mc-clean");
    let args = [
        "experiment",
        "monte-carlo",
        "--trials=24",
        "--set=trial.duration_s=60",
    ];
    let mut run = Command::new(HMC)
        .args(args)
        .arg(format!("--out={}", killed.display()))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let journal = killed.join("trials.partial.csv");
    let started = Instant::now();
    let rows =
        || std::fs::read_to_string(&journal).map_or(0, |t| t.lines().count().saturating_sub(1));
    while rows() < 5 {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "no trial finished"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    run.kill().unwrap();
    run.wait().unwrap();
    let kept = rows();
    assert!(kept < 24, "the study had finished before the kill");
    assert!(!killed.join("summary.json").exists());

    let resumed = Command::new(HMC)
        .args(args)
        .arg("--resume")
        .arg(format!("--out={}", killed.display()))
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let log = String::from_utf8_lossy(&resumed.stderr);
    assert!(log.contains("resuming the study"), "{log}");
    let uninterrupted = Command::new(HMC)
        .args(args)
        .arg(format!("--out={}", clean.display()))
        .output()
        .unwrap();
    assert!(uninterrupted.status.success());
    for file in ["summary.json", "trials.csv"] {
        let a = std::fs::read(killed.join(file)).unwrap();
        let b = std::fs::read(clean.join(file)).unwrap();
        assert!(
            a == b,
            "{file} differs after resuming ({kept} trials were kept)"
        );
    }
    assert!(!journal.exists());
    // Another configuration is refused.
    let other = Command::new(HMC)
        .args(args)
        .args(["--resume", "--hidden=4"])
        .arg(format!("--out={}", killed.display()))
        .output()
        .unwrap();
    assert!(!other.status.success());
    let refused = String::from_utf8_lossy(&other.stderr);
    assert!(refused.contains("--hidden differs"), "{refused}");
    std::fs::remove_dir_all(killed).ok();
    std::fs::remove_dir_all(clean).ok();
}

/// `monte-carlo --distributed --restart`: the plant killed in the middle of a
/// study; the supervisor starts new processes, runs the affected trial again,
/// records which it was, and ends with the in-process result.
#[test]
fn a_distributed_study_survives_a_plant_crash_with_restart() {
    let out = scratch("faults", "restart");
    let clean = scratch("faults", "restart-clean");
    let args = [
        "experiment",
        "monte-carlo",
        "--trials=6",
        "--set=trial.duration_s=30",
    ];
    let mut study = Command::new(HMC)
        .args(args)
        .args(["--distributed", "--restart"])
        .arg(format!("--out={}", out.display()))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The study's own plant: namespace hmc-experiment-<pid>-0.
    let pattern = format!("hmc-plant.*hmc-experiment-{}-0", study.id());
    let journal = out.join("trials.partial.csv");
    let started = Instant::now();
    while std::fs::read_to_string(&journal).map_or(0, |t| t.lines().count()) < 2 {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "no trial finished"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let killed = Command::new("pkill")
        .args(["-KILL", "-f", &pattern])
        .status()
        .unwrap();
    assert!(killed.success(), "no plant matched {pattern}");
    let limit = Instant::now();
    while study.try_wait().unwrap().is_none() {
        assert!(limit.elapsed() < Duration::from_secs(90), "the study hangs");
        std::thread::sleep(Duration::from_millis(50));
    }
    let output = study.wait_with_output().unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let restarts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("restarts.json")).unwrap()).unwrap();
    assert_eq!(restarts.as_array().unwrap().len(), 1, "{restarts}");
    let in_process = Command::new(HMC)
        .args(args)
        .arg(format!("--out={}", clean.display()))
        .output()
        .unwrap();
    assert!(in_process.status.success());
    for file in ["summary.json", "trials.csv"] {
        assert!(
            std::fs::read(out.join(file)).unwrap() == std::fs::read(clean.join(file)).unwrap(),
            "{file} differs after the restart"
        );
    }
    std::fs::remove_dir_all(out).ok();
    std::fs::remove_dir_all(clean).ok();
}
