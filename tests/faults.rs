//! Process faults, with real processes: an agent frozen (SIGSTOP) in real time,
//! the plant, the supervisor or the router of client-mode processes killed
//! (SIGKILL).

use crate::common;

use common::{
    assert_same_files, assert_verifies, children_of, free_port, run_study, run_with_limit, scratch,
    send_signal, start_router, wait_for_bytes, Proc, Role, RoleProcess, System, HMC,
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
            // The fallback alone: no safety stop after missed deadlines (below).
            "--set=safety.max_missed_deadlines=100000",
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
    // The recording verifies, its held corrections taken as the inputs they were.
    let said = assert_verifies(&out.join("run.mcap"), 600);
    let both = missed + report["missed_deadlines"][0].as_u64().unwrap();
    assert!(
        said.contains(&format!("{both} corrections held at 0")),
        "{said}"
    );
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
    common::wait_until_recording(out, &mut system.supervisor);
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
    common::wait_until_recording(out, &mut system.supervisor);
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

// The safety layer with real processes (docs/safety.md): each fault of the
// simulated plant trips it, in lockstep and in real time, at the tick the trial
// in process trips; every process that took part exits 3 with the stop's line.

/// `hmc ARGS`, to its end: its exit code, stdout and stderr.
fn run_hmc(args: &[String]) -> (Option<i32>, String, String) {
    let output = run_with_limit(Command::new(HMC).args(args), Duration::from_secs(120));
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (
        output.status.code(),
        text(&output.stdout),
        text(&output.stderr),
    )
}

/// A step limit a 9-mm correction fault crosses: the default, the envelope
/// 2 * dx_max (docs/safety.md), is crossed by no correction within it.
const STEP_LIMIT: &str = "--set=safety.max_dx_step_mm=10";

/// The faults of the safety tests at `at_s`: `--set` words, the cause named,
/// and the trip tick at 100 Hz (a sensor frozen at tick T repeats tick T-1's
/// reading; with `stale_ticks = 5` its fifth identical sample is at T + 3).
fn safety_faults(at_s: f64) -> Vec<(&'static str, String, &'static str, u64)> {
    let tick = (at_s * 100.0).round() as u64;
    vec![
        (
            "force spike",
            format!("faults.force_spike={{agent=1,at_s={at_s},force_n=500.0}}"),
            "max_force_n",
            tick,
        ),
        (
            "sensor freeze",
            format!("faults.sensor_freeze={{agent=2,at_s={at_s}}}"),
            "stale_ticks",
            tick + 3,
        ),
        (
            "correction step",
            format!("faults.correction_step={{agent=1,at_s={at_s},dx_mm=9.0}}"),
            "max_dx_step_mm",
            tick,
        ),
    ]
}

/// The JSON of `text` (a summary a command printed), or a panic naming it.
fn json(text: &str, what: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{what}: not JSON ({e}): {text}"))
}

/// The safety stop's line in `stderr`, checked against the summary's record.
fn assert_stop_line(stderr: &str, safety: &serde_json::Value, what: &str) {
    let tick = safety["tick"].as_u64().unwrap();
    let line = format!("safety stop at tick {tick} (t = ");
    assert!(
        stderr.lines().any(|l| l.starts_with(&line)),
        "{what}: no `{line}...` line in:\n{stderr}"
    );
}

#[test]
fn each_fault_trips_across_the_processes_as_in_process_lockstep() {
    for (name, set, cause, tick) in safety_faults(30.0) {
        let args = |extra: &[&str]| -> Vec<String> {
            let mut words: Vec<String> = [
                "--duration=32",
                "--learning=on",
                "--json",
                "--set=safety.stale_ticks=5",
                STEP_LIMIT,
            ]
            .iter()
            .map(|w| w.to_string())
            .collect();
            words.push(format!("--set={set}"));
            words.extend(extra.iter().map(|w| w.to_string()));
            words
        };
        let (code, stdout, stderr) = run_hmc(&[vec!["simulate".to_string()], args(&[])].concat());
        assert_eq!(code, Some(3), "{name}: simulate\n{stderr}");
        let in_process = json(&stdout, name);
        let safety = &in_process["safety"];
        assert_eq!(safety["cause"], cause, "{name}: {safety}");
        assert_eq!(safety["tick"], tick, "{name}: {safety}");
        assert_stop_line(&stderr, safety, name);

        let out_dir = scratch("faults", "safety");
        let out = out_dir.path();
        let launch_args = [
            vec!["launch".to_string(), format!("--out={}", out.display())],
            args(&[]),
        ]
        .concat();
        let (code, stdout, stderr) = run_hmc(&launch_args);
        assert_eq!(code, Some(3), "{name}: launch\n{stderr}");
        assert_eq!(
            json(&stdout, name),
            in_process,
            "{name}: launch differs from in process"
        );
        assert_stop_line(&stderr, safety, name);
        let read = |file: &str| std::fs::read_to_string(out.join(file)).unwrap();
        assert_eq!(
            json(&read("safety.json"), name),
            *safety,
            "{name}: safety.json"
        );
        assert_eq!(json(&read("summary.json"), name), in_process, "{name}");
        // The hold in ticks.csv: dx = 0 and the reference standing still.
        let mut rows = csv::Reader::from_path(out.join("ticks.csv")).unwrap();
        let headers = rows.headers().unwrap().clone();
        let col = |n: &str| headers.iter().position(|h| h == n).unwrap();
        let (hold, dx1, dx2, x_d) = (
            col("hold"),
            col("dx1_mm"),
            col("dx2_mm"),
            col("x_m_desired_m"),
        );
        let rows: Vec<csv::StringRecord> = rows.records().map(Result::unwrap).collect();
        assert_eq!(
            rows.len() as u64,
            tick + 100,
            "{name}: the trip, then 1 s of hold"
        );
        for (k, row) in rows.iter().enumerate() {
            let held = k as u64 >= tick;
            assert_eq!(
                &row[hold],
                if held { "true" } else { "false" },
                "{name}: tick {k}"
            );
            if held {
                assert_eq!((&row[dx1], &row[dx2]), ("0.0", "0.0"), "{name}: tick {k}");
                assert_eq!(&row[x_d], &rows[tick as usize][x_d], "{name}: tick {k}");
            }
        }
        // The recording's safety channel: the trip, the hold's ticks, the record.
        let mcap = std::fs::read(out.join("run.mcap")).unwrap();
        let events: Vec<serde_json::Value> = mcap::MessageStream::new(&mcap)
            .unwrap()
            .map(Result::unwrap)
            .filter(|m| m.channel.topic == "hmc/supervisor/safety")
            .map(|m| serde_json::from_slice(&m.data).unwrap())
            .collect();
        assert_eq!(
            events.len(),
            101,
            "{name}: the trip, 99 ticks of hold, the record"
        );
        assert_eq!(
            (&events[0]["event"], &events[0]["tick"]),
            (&serde_json::json!("trip"), &serde_json::json!(tick)),
            "{name}"
        );
        assert!(
            events[1..100].iter().all(|e| e["event"] == "hold"),
            "{name}"
        );
        assert_eq!(events[100]["event"], "record", "{name}");
        assert_eq!(
            events[100]["record"], *safety,
            "{name}: the record is safety.json"
        );
        let plant_log = read("plant.log");
        assert!(
            plant_log.contains(&format!("safety stop at tick {tick} ")),
            "{name}:\n{plant_log}"
        );
        // A safety stop verifies too: the trip recomputed, the hold, the record.
        assert_verifies(&out.join("run.mcap"), tick + 100);
    }
}

#[test]
fn each_fault_trips_in_real_time_at_the_tick_it_trips_in_process() {
    for (name, set, cause, tick) in safety_faults(2.0) {
        let common = [
            "--duration=3.5".to_string(),
            "--learning=on".to_string(),
            "--json".to_string(),
            "--set=safety.stale_ticks=5".to_string(),
            STEP_LIMIT.to_string(),
            format!("--set={set}"),
        ];
        let (code, stdout, _) = run_hmc(&[vec!["simulate".to_string()], common.to_vec()].concat());
        assert_eq!(code, Some(3), "{name}");
        let in_process = json(&stdout, name);
        let out_dir = scratch("faults", "safety-rt");
        let out = out_dir.path();
        let args = [
            vec![
                "launch".to_string(),
                "--clock=realtime".to_string(),
                format!("--out={}", out.display()),
            ],
            common.to_vec(),
        ]
        .concat();
        let (code, stdout, stderr) = run_hmc(&args);
        assert_eq!(code, Some(3), "{name}: launch --clock=realtime\n{stderr}");
        let safety = json(&stdout, name)["safety"].clone();
        assert_eq!(
            (&safety["cause"], &safety["tick"]),
            (&serde_json::json!(cause), &serde_json::json!(tick)),
            "{name}: {safety}"
        );
        // A real-time run may hold a late correction at 0 where the lockstep
        // run applied it; with none held, it is the trial in process.
        let realtime: serde_json::Value = json(
            &std::fs::read_to_string(out.join("realtime.json")).unwrap(),
            name,
        );
        if realtime["missed_deadlines"] == serde_json::json!([0, 0]) {
            assert_eq!(safety, in_process["safety"], "{name}");
        }
        assert_stop_line(&stderr, &safety, name);
    }
}

/// Real time: an agent frozen (SIGSTOP) misses deadline after deadline; the
/// plant holds its actuator at 0, then trips after `max_missed_deadlines` in a
/// row, and the plant and the supervisor exit 3.
#[test]
fn an_agent_that_misses_its_deadlines_in_a_row_trips_the_plant() {
    let out_dir = scratch("faults", "missed");
    let out = out_dir.path();
    let out_arg = format!("--out={}", out.display());
    let mut system = System::builder("faults-missed")
        .plant_args(["--wait-timeout=30"])
        .supervisor_args([
            "--clock=realtime",
            "--duration=6",
            "--learning=on",
            "--set=safety.max_missed_deadlines=20",
            &out_arg,
        ])
        .start();
    wait_for_bytes(
        &out.join("ticks.csv.partial"),
        40_000,
        &mut system.supervisor,
        Duration::from_secs(30),
    );
    system.agent2.signal(Signal::SIGSTOP);
    let supervisor = system.supervisor.wait(Duration::from_secs(30));
    let plant = system.plant.wait(Duration::from_secs(30));
    system.agent2.signal(Signal::SIGCONT);
    let says = String::from_utf8_lossy(&supervisor.stderr);
    assert_eq!(supervisor.status.code(), Some(3), "{says}");
    assert_eq!(
        plant.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&plant.stderr)
    );
    assert!(
        says.contains("max_missed_deadlines missed in a row (agent 2, value 20, limit 20)"),
        "{says}"
    );
    let safety: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("safety.json")).unwrap()).unwrap();
    assert_eq!(safety["cause"], "max_missed_deadlines", "{safety}");
    assert_eq!(
        safety["margins"]["max_missed_deadlines"]["seen"][1], 20,
        "{safety}"
    );
    // The trip after the missed deadlines is recomputed from them.
    let trip = safety["tick"].as_u64().unwrap();
    assert_verifies(&out.join("run.mcap"), trip + 100);
}

/// Seconds since midnight (UTC) of a log line's tracing timestamp
/// (`2026-12-23T17:56:50.641826Z ...`).
fn log_seconds_of_day(line: &str) -> Option<f64> {
    let time = line
        .split_whitespace()
        .next()?
        .split('T')
        .nth(1)?
        .trim_end_matches('Z');
    let mut parts = time.split(':');
    let (h, m, s) = (parts.next()?, parts.next()?, parts.next()?);
    Some(h.parse::<f64>().ok()? * 3600.0 + m.parse::<f64>().ok()? * 60.0 + s.parse::<f64>().ok()?)
}

/// `hmc estop` during a real-time `hmc launch`: the plant trips within one
/// tick of the e-stop's arrival and a few ms of its publication (both times
/// logged), and every process of the run exits 3 naming the operator.
#[test]
fn an_operators_estop_trips_a_real_time_run_within_a_tick() {
    let out_dir = scratch("faults", "estop");
    let out = out_dir.path();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let namespace = common::namespace("estop");
    let mut launch = Proc::start(
        "hmc launch",
        Command::new(HMC).args([
            "launch",
            "--clock=realtime",
            "--duration=30",
            "--learning=on",
            "--json",
            &format!("--namespace={namespace}"),
            &format!("--listen={endpoint}"),
            &format!("--out={}", out.display()),
        ]),
    );
    wait_for_bytes(
        &out.join("ticks.csv.partial"),
        40_000,
        &mut launch,
        Duration::from_secs(30),
    );
    let estop = run_with_limit(
        Command::new(HMC).args([
            "estop",
            "--no-multicast-scouting",
            &format!("--namespace={namespace}"),
            "-e",
            &endpoint,
        ]),
        Duration::from_secs(30),
    );
    let said = String::from_utf8_lossy(&estop.stdout).into_owned();
    assert!(
        estop.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&estop.stderr)
    );
    let sent_unix_s: f64 = said
        .split("at unix time ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no send time in {said:?}"));
    let safety = common::safety_stop(&mut launch, out, "operator_estop");
    let trip_tick = safety["tick"].as_u64().unwrap();
    let plant_log = std::fs::read_to_string(out.join("plant.log")).unwrap();
    let heard = plant_log
        .lines()
        .find(|l| {
            l.contains("operator e-stop from session") && l.contains("tripping at the next check")
        })
        .unwrap_or_else(|| panic!("the plant did not log the e-stop:\n{plant_log}"));
    let heard_tick: u64 = heard
        .split(" at tick ")
        .nth(1)
        .and_then(|rest| rest.split(':').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no tick in {heard}"));
    assert!(
        (heard_tick..=heard_tick + 1).contains(&trip_tick),
        "heard at tick {heard_tick}, tripped at tick {trip_tick}"
    );
    let tripped = plant_log
        .lines()
        .find(|l| l.contains(&format!("safety stop at tick {trip_tick} ")))
        .unwrap_or_else(|| panic!("no trip line:\n{plant_log}"));
    let day = |unix: f64| unix.rem_euclid(86_400.0);
    let delay_s = (log_seconds_of_day(tripped).unwrap() - day(sent_unix_s)).rem_euclid(86_400.0);
    println!("e-stop sent at {sent_unix_s:.6}; heard at tick {heard_tick}, tripped at tick {trip_tick}, logged {:.2} ms after the send", delay_s * 1e3);
    // The trip is logged after the send (one clock), and at most a tick (10 ms)
    // plus the links' and the log's delays later.
    assert!(delay_s > 0.0 && delay_s < 0.05, "{delay_s} s");
    // The e-stop is an input of the run: the recording verifies with it.
    let said = assert_verifies(&out.join("run.mcap"), trip_tick + 100);
    assert!(
        said.contains(&format!("an operator's e-stop at tick {trip_tick}")),
        "{said}"
    );
}
