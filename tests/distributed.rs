//! The distributed system, as real processes on loopback: the plant, two agents
//! and the supervisor over Zenoh, against the in-process simulation.

use crate::common;

use common::{
    assert_same_files, assert_verifies, launch, run_study, run_with_limit, scratch, simulate,
    System, HMC,
};
use nix::sys::signal::Signal;
use std::process::Command;
use std::time::{Duration, Instant};

/// The typical trial of the paper through `hmc launch` gives, bit for bit, the
/// numbers of `hmc simulate`; the run is recorded as MCAP and CSV.
#[test]
fn typical_trial_through_launch_equals_in_process() {
    let out_dir = scratch("dist", "typical");
    let out = out_dir.path();
    let distributed = launch(out, &[]);
    let in_process = simulate(&[]);
    assert_eq!(distributed, in_process);
    // Learning worked: far below the baseline's 8.7 N.
    assert!(
        distributed["rms_interaction_n"].as_f64().unwrap() < 3.0,
        "{distributed}"
    );

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary, in_process);
    let csv = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 12_000, "header + one row per tick");

    // The plant's done report, as bench-net reads it.
    let done: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("done.json")).unwrap()).unwrap();
    assert_eq!(done["ticks"], 12_000, "{done}");
    assert!(done["wall_s"].as_f64().unwrap() > 0.0, "{done}");

    let mcap = std::fs::read(out.join("run.mcap")).unwrap();
    let mut per_topic = std::collections::BTreeMap::<String, usize>::new();
    // Logged on the wall clock: after 2020, not at the epoch.
    let after_2020_ns = 1_577_836_800u64 * 1_000_000_000;
    for message in mcap::MessageStream::new(&mcap).unwrap() {
        let message = message.unwrap();
        assert!(
            message.log_time > after_2020_ns,
            "log_time {}",
            message.log_time
        );
        assert_eq!(message.channel.message_encoding, "json");
        let schema = message.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        serde_json::from_slice::<serde_json::Value>(&message.data).unwrap();
        *per_topic.entry(message.channel.topic.clone()).or_default() += 1;
    }
    for topic in [
        "hmc/plant/state",
        "hmc/plant/force/1",
        "hmc/plant/force/2",
        "hmc/agent/1/correction",
        "hmc/agent/2/correction",
        "hmc/supervisor/tick",
    ] {
        assert_eq!(
            per_topic.get(topic),
            Some(&12_000),
            "{topic}: {per_topic:?}"
        );
    }
    assert!(!out.join("run.mcap.partial").exists());

    // The recording describes its run and re-verifies, bit for bit.
    let run = hmc_recording::read(&mcap).unwrap();
    assert_eq!(run.meta.config_toml, hmc_config::Config::paper().to_toml());
    assert_eq!(run.meta.protocol_version, hmc_protocol::PROTOCOL_VERSION);
    assert_eq!(run.meta.wire, hmc_protocol::Wire::Postcard);
    let members = run.meta.members;
    assert!(members.plant != members.supervisor && members.agents[0] != members.agents[1]);
    let said = assert_verifies(&out.join("run.mcap"), 12_000);
    assert!(!said.contains("partial"), "{said}");
}

/// `hmc launch` logs each process to its file in the run folder; the terminal
/// gets the line that tells where to watch from, the warnings and the summary.
#[test]
fn launch_logs_each_process_to_its_file_and_says_where_to_watch() {
    let out_dir = scratch("dist", "logs");
    let out = out_dir.path();
    let output = run_with_limit(
        Command::new(HMC)
            .args(["launch", "--duration=2"])
            .arg(format!("--out={}", out.display()))
            .env_remove("RUST_LOG"),
        Duration::from_secs(120),
    );
    let terminal = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{terminal}");
    assert!(
        terminal.contains("--no-multicast-scouting -e tcp/127.0.0.1:"),
        "{terminal}"
    );
    for (file, line) in [
        ("plant.log", "run set up"),
        ("agent-1.log", "agent up"),
        ("agent-2.log", "agent up"),
        ("supervisor.log", "every process ready"),
    ] {
        let log = std::fs::read_to_string(out.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(log.contains(line), "{file} lacks {line:?}:\n{log}");
        assert!(
            !terminal.contains(line),
            "{line:?} reached the terminal:\n{terminal}"
        );
        assert!(!log.contains('\u{1b}'), "{file} has colour codes");
    }
}

/// The supervisor hands its configuration and seed to the other processes:
/// another seed, net size and object give the in-process numbers too, and
/// different ones than the defaults; so does the whole system on the JSON wire.
#[test]
fn lockstep_hands_out_config_and_seed() {
    let out_dir = scratch("dist", "config");
    let out = out_dir.path();
    let args = [
        "--duration=30",
        "--seed=7",
        "--learning=on",
        "--set=agent.hidden_units=6",
        "--set=plant.object.mass_kg=0.5",
    ];
    let distributed = launch(out, &args);
    assert_eq!(distributed, simulate(&args));
    assert_verifies(&out.join("run.mcap"), 3000);
    let on_json = launch(out, &[&args[..], &["--wire=json"]].concat());
    assert_eq!(on_json, distributed);
    assert_verifies(&out.join("run.mcap"), 3000);
    let run = hmc_recording::read(&std::fs::read(out.join("run.mcap")).unwrap()).unwrap();
    assert_eq!(run.meta.wire, hmc_protocol::Wire::Json);
    assert_eq!(run.meta.seed, 7);
    assert_ne!(distributed, simulate(&["--duration=30", "--learning=on"]));
}

/// A sudden change of the object (`trial.object_change`) happens at the same
/// tick in the distributed plant as in process: the numbers agree bit for bit,
/// and differ from those of the unchanged object.
#[test]
fn object_change_through_launch_equals_in_process() {
    let out_dir = scratch("dist", "object-change");
    let out = out_dir.path();
    let args = [
        "--duration=30",
        "--learning=on",
        "--set=trial.object_change={ at_s = 15.0, stiffness_n_per_m = 6004.0, mass_kg = 0.592 }",
    ];
    let distributed = launch(out, &args);
    assert_eq!(distributed, simulate(&args));
    assert_ne!(distributed, simulate(&args[..2]));
}

/// Processes started by hand (as on several terminals): an agent killed in the
/// middle of a lockstep run makes the plant and the supervisor stop with an
/// error that names it, instead of hanging.
#[test]
fn an_agent_killed_mid_run_stops_plant_and_supervisor_with_a_clear_error() {
    let out_dir = scratch("dist", "kill");
    let out = out_dir.path();
    let mut system = System::builder("kill")
        .plant_args(["--wait-timeout=30"])
        .supervisor_args([
            "--tick-timeout-ms=1000".to_string(),
            format!("--out={}", out.display()),
        ])
        .start();

    // Wait until ticks are being recorded, then kill agent 2.
    let partial = out.join("ticks.csv.partial");
    common::wait_until_recording(out, &mut system.supervisor);
    let killed_at = Instant::now();
    system.agent2.signal(Signal::SIGKILL);

    let plant = system.plant.wait(Duration::from_secs(10));
    let supervisor = system.supervisor.wait(Duration::from_secs(10));
    let detected = killed_at.elapsed();
    assert!(!plant.status.success());
    assert!(!supervisor.status.success());
    let plant_says = String::from_utf8_lossy(&plant.stderr);
    let supervisor_says = String::from_utf8_lossy(&supervisor.stderr);
    assert!(plant_says.contains("agent 2"), "plant: {plant_says}");
    assert!(
        supervisor_says.contains("agent 2"),
        "supervisor: {supervisor_says}"
    );
    println!("detected in {detected:?}\nplant: {plant_says}\nsupervisor: {supervisor_says}");
    // The recording made so far is still there to read.
    assert!(std::fs::metadata(&partial).unwrap().len() > 50_000);
    // Agent 1 exits by itself too (the plant went away).
    system.agent1.wait(Duration::from_secs(10));
}

/// Real-time mode paces the plant by the wall clock and reports its figures.
#[test]
fn realtime_mode_runs_at_the_control_rate() {
    let out_dir = scratch("dist", "realtime");
    let out = out_dir.path();
    let started = Instant::now();
    let summary = launch(out, &["--clock=realtime", "--duration=3", "--learning=on"]);
    let elapsed = started.elapsed();
    assert!(
        elapsed >= Duration::from_secs(3),
        "3 s of plant time took {elapsed:?}"
    );
    assert_eq!(summary["samples"], 300);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("realtime.json")).unwrap()).unwrap();
    for key in [
        "missed_ticks",
        "late_corrections",
        "missing_corrections",
        "latency_p50_us",
        "latency_p99_us",
        "latency_max_us",
    ] {
        assert!(report.get(key).is_some(), "{key}: {report}");
    }
    // A correction crosses Zenoh twice between processes (force out, correction
    // back): tens of microseconds at least; on time, within the 5-ms deadline.
    assert_latency_within(&report, 10.0, DEADLINE_US);
    // A plain run: every process reported, refusing nothing.
    let refusals: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("refusals.json")).unwrap()).unwrap();
    let none = serde_json::json!({});
    for process in ["plant", "agent_1", "agent_2", "supervisor"] {
        assert_eq!(refusals[process], none, "{process}: {refusals}");
    }
}

/// Half the 10-ms period: a correction the plant takes later than this is late,
/// never applied, so no latency of the histogram exceeds it.
const DEADLINE_US: f64 = 5_000.0;

/// `realtime.json`'s latencies are ordered, the median at least `low_us`, and
/// none beyond `deadline_us`.
fn assert_latency_within(report: &serde_json::Value, low_us: f64, deadline_us: f64) {
    let [p50, p99, max] = ["latency_p50_us", "latency_p99_us", "latency_max_us"].map(|key| {
        report[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key}: {report}"))
    });
    assert!(low_us <= p50 && p50 <= p99 && p99 <= max, "{report}");
    assert!(max <= deadline_us, "{report}");
}

/// An agent that answers 2 ms late (the agents' hidden test flag): the plant's
/// median correction latency is at least those 2 ms, and within the deadline.
#[test]
fn realtime_latency_measures_an_agent_that_answers_late() {
    let out_dir = scratch("dist", "rt-delay");
    let out = out_dir.path();
    let delay_ms: u32 = 2;
    let mut system = System::builder("rt-delay")
        .agents_args([format!("--test-answer-delay-ms={delay_ms}")])
        .supervisor_args([
            "--clock=realtime".to_string(),
            "--duration=2".to_string(),
            format!("--out={}", out.display()),
        ])
        .start();
    system.expect_success(common::Role::Supervisor, Duration::from_secs(60));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("realtime.json")).unwrap()).unwrap();
    let delay_us = 1_000.0 * f64::from(delay_ms);
    assert_latency_within(&report, delay_us, DEADLINE_US);
    let p50 = report["latency_p50_us"].as_f64().unwrap();
    // The delay itself, plus at most 2 ms of transport and scheduling.
    assert!(p50 <= delay_us + 2_000.0, "{report}");
}

/// Agents that answer 8 ms late miss every 5-ms deadline: every tick is held
/// for both, and with no correction applied on time there is no latency to
/// report (`null`, not the 0 of an empty histogram).
#[test]
fn realtime_without_any_correction_on_time_reports_no_latency() {
    let out_dir = scratch("dist", "rt-all-late");
    let out = out_dir.path();
    let mut system = System::builder("rt-all-late")
        .agents_args(["--test-answer-delay-ms=8"])
        .supervisor_args([
            "--clock=realtime".to_string(),
            "--duration=1".to_string(),
            // Every deadline missed: the fallback alone, no safety stop.
            "--set=safety.max_missed_deadlines=100000".to_string(),
            format!("--out={}", out.display()),
        ])
        .start();
    system.expect_success(common::Role::Supervisor, Duration::from_secs(60));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("realtime.json")).unwrap()).unwrap();
    assert_eq!(
        report["missed_deadlines"],
        serde_json::json!([100, 100]),
        "{report}"
    );
    for key in ["latency_p50_us", "latency_p99_us", "latency_max_us"] {
        assert!(report[key].is_null(), "{key}: {report}");
    }
}

/// `hmc experiment ... --distributed` runs the trials across the real processes
/// and writes the same results as in process: the typical trial, the
/// generalization test (pre-training, then the agent processes continue with
/// their weights on another path), a small Monte Carlo study and a small
/// robustness study (with sudden changes of the object).
#[test]
fn experiments_with_distributed_write_the_in_process_results() {
    let cases: [(&str, &[&str], &[&str]); 4] = [
        ("typical", &["experiment", "typical"], &["summary.json"]),
        (
            "generalization",
            &["experiment", "generalization"],
            &["summary.json"],
        ),
        (
            "monte-carlo",
            &[
                "experiment",
                "monte-carlo",
                "--trials=2",
                "--set=trial.duration_s=20",
            ],
            &["summary.json", "trials.csv"],
        ),
        (
            "robustness",
            &[
                "experiment",
                "robustness",
                "--trials=1",
                "--mass=2",
                "--stiffness=1",
                "--damping=1",
                "--change-factors=2",
                "--change-at=15",
                "--set=trial.duration_s=30",
            ],
            &["grid.csv", "changes.csv"],
        ),
    ];
    for (name, args, files) in cases {
        let local_dir = scratch("dist", &format!("{name}-local"));
        let local = local_dir.path();
        let remote_dir = scratch("dist", &format!("{name}-remote"));
        let remote = remote_dir.path();
        run_study(args, local);
        run_study(&[args, &["--distributed"]].concat(), remote);
        assert_same_files(
            remote,
            local,
            files,
            &format!("({name}) with --distributed"),
        );
    }
}

/// The TCP sockets of process `pid`: (listening, local port, remote port),
/// from its descriptors and the kernel's socket tables.
fn tcp_sockets(pid: u32) -> Vec<(bool, u16, u16)> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|dir| {
            dir.flatten()
                .filter_map(|fd| std::fs::read_link(fd.path()).ok())
                .filter_map(|link| {
                    let link = link.to_string_lossy().into_owned();
                    Some(
                        link.strip_prefix("socket:[")?
                            .strip_suffix(']')?
                            .to_string(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let port = |field: &str| u16::from_str_radix(field.rsplit(':').next().unwrap_or(""), 16).ok();
    ["tcp", "tcp6"]
        .iter()
        .filter_map(|table| std::fs::read_to_string(format!("/proc/{pid}/net/{table}")).ok())
        .flat_map(|text| text.lines().skip(1).map(str::to_string).collect::<Vec<_>>())
        .filter_map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            (f.len() > 9 && inodes.iter().any(|i| i == f[9]))
                .then(|| Some((f[3] == "0A", port(f[1])?, port(f[2])?)))
                .flatten()
        })
        .collect()
}

/// The agents started as the README starts them by hand (peers, each told to
/// connect to the plant and the supervisor, nothing else) listen nowhere and
/// have links to those two only: none to each other, gossip notwithstanding.
#[test]
fn the_agents_listen_nowhere_and_link_to_the_plant_and_the_supervisor_only() {
    let out = scratch("dist", "links");
    let builder = System::builder("links").supervisor_args([
        "--clock=realtime".to_string(),
        "--duration=60".to_string(),
        format!("--out={}", out.path().display()),
    ]);
    let port_of = |endpoint: &str| endpoint.rsplit(':').next().unwrap().parse::<u16>().unwrap();
    let allowed = [
        port_of(builder.plant_endpoint()),
        port_of(builder.supervisor_endpoint()),
    ];
    let mut system = builder.start();
    // Once both agents have two links (to the plant and the supervisor, if
    // all is well), and a while after, for gossip to act.
    let linked = |pid| tcp_sockets(pid).iter().filter(|s| !s.0).count() >= 2;
    let (one, two) = (system.agent1.pid(), system.agent2.pid());
    assert!(
        common::wait_until(Duration::from_secs(20), || linked(one) && linked(two)),
        "the agents never had two links each\n{}",
        system.logs()
    );
    std::thread::sleep(Duration::from_secs(2));
    for (name, pid) in [("agent 1", one), ("agent 2", two)] {
        let sockets = tcp_sockets(pid);
        assert!(!sockets.is_empty(), "{name}: no sockets read");
        for (listening, local, remote) in sockets {
            assert!(!listening, "{name} listens on port {local}");
            assert!(
                allowed.contains(&remote),
                "{name} has a link from port {local} to port {remote}, not the plant's or the \
                 supervisor's {allowed:?}"
            );
        }
    }
}
