//! Process faults, with real processes: an agent frozen (SIGSTOP) in real time,
//! the plant, the supervisor or the router of client-mode processes killed
//! (SIGKILL).

mod common;

use common::{
    assert_same_files, children_of, free_port, run_study, run_with_limit, scratch, send_signal,
    start_router, wait_for_bytes, Proc, Role, System, HMC,
};
use hmc_protocol::AgentId;
use nix::sys::signal::Signal;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// The longest a study of these tests may take.
const STUDY_LIMIT: Duration = Duration::from_secs(120);

/// The four processes of one system in namespace hmc-faults-NAME-PID, the
/// supervisor with `supervise` arguments.
fn start(name: &str, supervise: &[&str]) -> System {
    System::builder(&format!("faults-{name}"))
        .plant_args(["--wait-timeout=30"])
        .supervisor_args(supervise.iter().copied())
        .start()
}

/// Real time: agent 2 frozen mid-run. The plant holds dx = 0 for actuator 2 from
/// the first missed deadline and finishes the run; the supervisor names the
/// silent agent and the tick; the plant's report counts the missed deadlines.
#[test]
fn a_frozen_agent_in_real_time_falls_back_to_dx_zero_and_is_reported() {
    let out_dir = scratch("faults", "sigstop");
    let out = out_dir.path();
    let out_arg = format!("--out={}", out.display());
    // The supervisor at info: its `run done` line repeats the plant's counts.
    let mut system = System::builder("faults-sigstop")
        .plant_args(["--wait-timeout=30"])
        .supervisor_args([
            "--clock=realtime",
            "--duration=6",
            "--learning=on",
            &out_arg,
        ])
        .log(Role::Supervisor, "info")
        .start();
    let partial = out.join("ticks.csv.partial");
    wait_for_bytes(
        &partial,
        40_000,
        &mut system.supervisor,
        Duration::from_secs(30),
    );
    system.agent2.signal(Signal::SIGSTOP);
    let supervisor = system.supervisor.wait(Duration::from_secs(30));
    let says = String::from_utf8_lossy(&supervisor.stderr);
    assert!(
        supervisor.status.success(),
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
    // One meaning per counter: the log's missing_corrections is realtime.json's.
    let missing = report["missing_corrections"].as_u64().unwrap();
    assert!(
        says.contains(&format!("missing_corrections={missing} ")),
        "the supervisor's log disagrees with realtime.json ({missing}): {says}"
    );
    assert!(missing <= 2 * 600, "{report}");
    // Frozen, agent 2 cannot answer the supervisor's report command: after its
    // bounded wait the supervisor names it, and refusals.json has it unknown.
    let refusals: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("refusals.json")).unwrap()).unwrap();
    assert!(refusals["agent_2"].is_null(), "{refusals}");
    assert_eq!(refusals["agent_1"], serde_json::json!({}), "{refusals}");
    assert!(
        says.contains("agent 2 did not report its refusals"),
        "{says}"
    );
    assert!(!says.contains("agent 1 did not report"), "{says}");
}

/// Lockstep: the plant killed mid-run. Both agents and the supervisor exit with
/// an error naming the plant, and the recording made so far stays readable.
#[test]
fn a_killed_plant_stops_agents_and_supervisor_and_the_recording_survives() {
    let out_dir = scratch("faults", "plant-kill");
    let out = out_dir.path();
    let out_arg = format!("--out={}", out.display());
    // A long run, so that the kill lands in its middle however loaded the machine.
    let mut system = start(
        "plant-kill",
        &["--tick-timeout-ms=1000", "--duration=1200", &out_arg],
    );
    let partial = out.join("ticks.csv.partial");
    wait_for_bytes(
        &partial,
        100_000,
        &mut system.supervisor,
        Duration::from_secs(30),
    );
    system.plant.signal(Signal::SIGKILL);
    for role in [
        Role::Agent(AgentId::One),
        Role::Agent(AgentId::Two),
        Role::Supervisor,
    ] {
        let output = system.get(role).wait(Duration::from_secs(15));
        let says = String::from_utf8_lossy(&output.stderr);
        let name = role.name();
        assert!(!output.status.success(), "{name} should fail");
        assert!(says.contains("plant"), "{name}: {says}");
    }
    let text = std::fs::read_to_string(&partial).unwrap();
    let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
    let rows = reader.records().filter(|r| r.is_ok()).count();
    assert!(rows >= 300, "only {rows} rows survived");
}

/// Every process of a system fails within `limit` of `since`, its stderr
/// containing `cause`.
fn expect_all_fail(
    system: &mut System,
    roles: &[Role],
    since: Instant,
    limit: Duration,
    cause: &str,
) {
    for &role in roles {
        let left = limit.saturating_sub(since.elapsed());
        let name = role.name();
        let Some(output) = system.get(role).output(left) else {
            panic!(
                "{name} still running {limit:?} after the kill\n{}",
                system.logs()
            );
        };
        let says = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{name} should fail: {says}");
        assert!(
            says.contains(cause),
            "{name} does not say {cause:?}: {says}"
        );
    }
}

/// Client mode, lockstep: the router killed mid-run. The plant, both agents
/// and the supervisor are all gone within 5 s, each naming the router.
#[test]
fn a_killed_router_ends_every_client_within_5_s_naming_it() {
    let out_dir = scratch("faults", "router-kill");
    let out = out_dir.path();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (router, _) = start_router(
        Command::new(HMC)
            .args(["router", "-l", &endpoint, "--no-multicast-scouting"])
            .arg("--duration=300")
            .env("RUST_LOG", "warn"),
    );
    let mut system = System::builder("faults-router-kill")
        .clients_of(&endpoint)
        .plant_args(["--wait-timeout=60"])
        .agents_args(["--wait-timeout=60"])
        .supervisor_args([
            "--tick-timeout-ms=2000".to_string(),
            "--duration=1200".to_string(),
            format!("--out={}", out.display()),
        ])
        .start();
    wait_for_bytes(
        &out.join("ticks.csv.partial"),
        50_000,
        &mut system.supervisor,
        Duration::from_secs(30),
    );
    router.signal(Signal::SIGKILL);
    let killed = Instant::now();
    let roles = [
        Role::Plant,
        Role::Agent(AgentId::One),
        Role::Agent(AgentId::Two),
        Role::Supervisor,
    ];
    let cause = format!("lost the router at {endpoint}");
    expect_all_fail(&mut system, &roles, killed, Duration::from_secs(5), &cause);
    println!("every process gone {:?} after the router", killed.elapsed());
}

/// Lockstep: the supervisor killed mid-run. The plant stops at once, naming
/// it, and the agents follow (the plant went away).
#[test]
fn a_killed_supervisor_stops_the_plant_and_the_agents() {
    let out_dir = scratch("faults", "supervisor-kill");
    let out = out_dir.path();
    let out_arg = format!("--out={}", out.display());
    let mut system = start(
        "supervisor-kill",
        &["--tick-timeout-ms=1000", "--duration=1200", &out_arg],
    );
    wait_for_bytes(
        &out.join("ticks.csv.partial"),
        50_000,
        &mut system.supervisor,
        Duration::from_secs(30),
    );
    system.supervisor.signal(Signal::SIGKILL);
    let killed = Instant::now();
    let limit = Duration::from_secs(5);
    expect_all_fail(&mut system, &[Role::Plant], killed, limit, "the supervisor");
    expect_all_fail(
        &mut system,
        &[Role::Agent(AgentId::One), Role::Agent(AgentId::Two)],
        killed,
        limit,
        "plant",
    );
}

/// A Monte Carlo study killed (SIGKILL) in the middle loses no finished trial:
/// `--resume` runs only the others and ends with the files of an uninterrupted run.
#[test]
fn a_killed_monte_carlo_resumes_to_the_uninterrupted_result() {
    let killed_dir = scratch("faults", "mc-killed");
    let killed = killed_dir.path();
    let clean_dir = scratch("faults", "mc-clean");
    let clean = clean_dir.path();
    let args = [
        "experiment",
        "monte-carlo",
        "--trials=24",
        "--set=trial.duration_s=60",
    ];
    let mut run = Proc::start(
        "the study to kill",
        Command::new(HMC)
            .args(args)
            .arg(format!("--out={}", killed.display()))
            .env("RUST_LOG", "warn"),
    );
    let journal = killed.join("trials.partial.csv");
    let rows =
        || std::fs::read_to_string(&journal).map_or(0, |t| t.lines().count().saturating_sub(1));
    run.wait_until(Duration::from_secs(30), "5 trials finished", |_| {
        rows() >= 5
    });
    run.signal(Signal::SIGKILL);
    run.wait(Duration::from_secs(10));
    let kept = rows();
    assert!(kept < 24, "the study had finished before the kill");
    assert!(!killed.join("summary.json").exists());

    let resumed = run_with_limit(
        Command::new(HMC)
            .args(args)
            .arg("--resume")
            .arg(format!("--out={}", killed.display()))
            .env("RUST_LOG", "info"),
        STUDY_LIMIT,
    );
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let log = String::from_utf8_lossy(&resumed.stderr);
    assert!(log.contains("resuming the study"), "{log}");
    run_study(&args, clean);
    assert_same_files(
        killed,
        clean,
        &["summary.json", "trials.csv"],
        &format!("after resuming ({kept} trials were kept)"),
    );
    assert!(!journal.exists());
    // Another configuration is refused.
    let other = run_with_limit(
        Command::new(HMC)
            .args(args)
            .args(["--resume", "--hidden=4"])
            .arg(format!("--out={}", killed.display())),
        STUDY_LIMIT,
    );
    assert!(!other.status.success());
    let refused = String::from_utf8_lossy(&other.stderr);
    assert!(refused.contains("--hidden differs"), "{refused}");
}

/// `monte-carlo --distributed --restart`: the plant killed in the middle of a
/// study; the supervisor starts new processes, runs the affected trial again,
/// records which it was, and ends with the in-process result.
#[test]
fn a_distributed_study_survives_a_plant_crash_with_restart() {
    let out_dir = scratch("faults", "restart");
    let out = out_dir.path();
    let clean_dir = scratch("faults", "restart-clean");
    let clean = clean_dir.path();
    let args = [
        "experiment",
        "monte-carlo",
        "--trials=6",
        "--set=trial.duration_s=30",
    ];
    let mut study = Proc::start(
        "the study",
        Command::new(HMC)
            .args(args)
            .args(["--distributed", "--restart"])
            .arg(format!("--out={}", out.display()))
            .env("RUST_LOG", "warn"),
    );
    let journal = out.join("trials.partial.csv");
    study.wait_until(Duration::from_secs(60), "a trial finished", |_| {
        std::fs::read_to_string(&journal).map_or(0, |t| t.lines().count()) >= 2
    });
    // The study's own plant: namespace hmc-experiment-<pid>-0.
    let namespace = format!("hmc-experiment-{}-0", study.pid());
    let children = children_of(study.pid());
    let (plant, _) = children
        .iter()
        .find(|(_, cmdline)| cmdline.contains("hmc-plant") && cmdline.contains(&namespace))
        .unwrap_or_else(|| panic!("no plant in namespace {namespace}: {children:?}"));
    send_signal(*plant, Signal::SIGKILL);
    let output = study.wait(Duration::from_secs(90));
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let restarts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("restarts.json")).unwrap()).unwrap();
    assert_eq!(restarts.as_array().unwrap().len(), 1, "{restarts}");
    run_study(&args, clean);
    assert_same_files(
        out,
        clean,
        &["summary.json", "trials.csv"],
        "after the restart",
    );
}

/// The harness: a wait for a line or a file from a child fails as soon as the
/// child exits, with its stderr, not at the end of its limit.
#[test]
fn a_wait_on_a_child_fails_as_soon_as_it_exits() {
    let limit = Duration::from_secs(600);
    type Wait = fn(&mut Proc, Duration);
    let waits: [(&str, Wait); 3] = [
        ("a stderr line", |child, limit| {
            child.wait_line(limit, |line| line.contains("never"));
        }),
        ("a stdout line", |child, limit| {
            child.wait_stdout_line(limit, |line| line.contains("never"));
        }),
        ("a file", |child, limit| {
            wait_for_bytes(Path::new("/nonexistent/hmc"), 1, child, limit);
        }),
    ];
    for (what, wait) in waits {
        let mut child = Proc::start(
            "the short-lived child",
            Command::new("sh").args(["-c", "echo out; echo its last words >&2; exit 3"]),
        );
        let started = std::time::Instant::now();
        let panic =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| wait(&mut child, limit)))
                .expect_err("the wait returned");
        let message = panic.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(message.contains("its last words"), "{what}: {message}");
        assert!(message.contains("exit status: 3"), "{what}: {message}");
        // A tenth of the limit: the wait noticed the exit, it did not time out.
        assert!(
            started.elapsed() < limit / 10,
            "{what}: {:?}",
            started.elapsed()
        );
    }
}
