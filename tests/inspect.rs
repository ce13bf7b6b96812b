//! `hmc echo` and `hmc topics` against the real system: a plant, two agents and
//! a supervisor started as processes on loopback, observed by a fifth process
//! connected to the plant.

use crate::common;

use common::{free_port, run_with_limit, scratch, Builder, Proc, Role, System, HMC};
use hmc_protocol::AgentId;
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Whether something listens on loopback `endpoint` (`tcp/127.0.0.1:PORT`).
fn listening(endpoint: &str) -> bool {
    let address: SocketAddr = endpoint.strip_prefix("tcp/").unwrap().parse().unwrap();
    TcpStream::connect_timeout(&address, Duration::from_millis(200)).is_ok()
}

/// A system of four processes in namespace `hmc-NAME-PID`: the plant listening
/// on its own port, started first; then what `before_agents` starts; then the
/// agents, connected to the plant and the supervisor, and the supervisor
/// running one trial with `trial` arguments.
fn start_system<T>(
    name: &str,
    dir: &Path,
    trial: &[&str],
    before_agents: impl FnOnce(&Builder) -> T,
) -> (Builder, System, T) {
    let mut builder = System::builder(name)
        .supervisor_args([format!("--out={}", dir.join("run").display())])
        .supervisor_args(["--wait-timeout", "30"])
        .supervisor_args(trial.iter().copied());
    // As docs/inspecting-traffic.md starts them: each agent listens on loopback
    // (so that an inspector told of it by gossip reaches it) and autoconnects to
    // nothing (so that the agents have no link to each other).
    for id in AgentId::BOTH {
        let listen = format!("tcp/127.0.0.1:{}", free_port());
        builder = builder.agent_args(
            id,
            ["-l", &listen, "--cfg", "scouting/gossip/autoconnect:[]"],
        );
    }
    let mut plant = builder.start_role(Role::Plant);
    let endpoint = builder.plant_endpoint();
    plant.wait_until(
        Duration::from_secs(20),
        &format!("listening on {endpoint}"),
        |_| listening(endpoint),
    );
    let before = before_agents(&builder);
    let system = System {
        plant,
        agent1: builder.start_role(Role::Agent(AgentId::One)),
        agent2: builder.start_role(Role::Agent(AgentId::Two)),
        supervisor: builder.start_role(Role::Supervisor),
    };
    (builder, system, before)
}

/// An inspector connected to the plant alone that listens nowhere (the
/// inspectors' default, spelt out): it reaches the other processes through the
/// plant's gossip.
fn observer(subcommand: &str, plant: &str, ns: &str) -> Command {
    let mut command = Command::new(HMC);
    command.arg(subcommand).args([
        "-e",
        plant,
        "--cfg",
        "listen/endpoints:[]",
        "--mode",
        "peer",
        "--no-multicast-scouting",
        "--namespace",
        ns,
    ]);
    command
}

/// `hmc echo` prints one decoded JSON line per force sample, ticks in order.
#[test]
fn echo_prints_decoded_force_samples() {
    let scratch_dir = scratch("inspect", "echo");
    let dir = scratch_dir.path();
    // The echo subscribes before the agents and the supervisor exist, so that
    // it is there before the lockstep trial's first tick.
    let (builder, mut system, mut echo) = start_system(
        "inspect-echo",
        dir,
        &["--duration", "5", "--learning", "on"],
        |system| {
            let ns = system.namespace();
            let mut echo = Proc::start(
                "echo",
                observer("echo", system.plant_endpoint(), ns)
                    .arg(format!("{ns}/plant/force/1"))
                    .args(["--count", "5", "--timeout", "60"])
                    .env("RUST_LOG", "info"),
            );
            echo.wait_line(Duration::from_secs(20), |line| line.contains("subscribed"));
            echo
        },
    );
    let ns = builder.namespace();
    let echoed = echo.wait(Duration::from_secs(90));
    let output = String::from_utf8_lossy(&echoed.stdout);
    assert!(
        echoed.status.success(),
        "echo failed: {}\n{output}\n{}\nsupervisor: {}",
        echoed.status,
        String::from_utf8_lossy(&echoed.stderr),
        system.supervisor.stderr()
    );
    let lines: Vec<serde_json::Value> = output
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    assert_eq!(lines.len(), 5, "{output}");
    let mut ticks = Vec::new();
    for line in &lines {
        assert_eq!(line["type"], "ForceSample", "{line}");
        assert_eq!(line["key"], format!("{ns}/plant/force/1"), "{line}");
        assert!(line["message"]["force_n"].is_f64(), "{line}");
        assert_eq!(
            line["message"]["header"]["protocol_version"],
            hmc_protocol::PROTOCOL_VERSION,
            "{line}"
        );
        ticks.push(line["message"]["header"]["tick"].as_u64().expect("tick"));
    }
    assert!(ticks.windows(2).all(|w| w[0] < w[1]), "ticks {ticks:?}");

    let supervisor = system.supervisor.wait(Duration::from_secs(90));
    assert!(
        supervisor.status.success(),
        "supervisor failed: {}\n{}",
        supervisor.status,
        String::from_utf8_lossy(&supervisor.stderr)
    );
}

/// `hmc topics --json` lists every key of a running trial with its message type
/// and its rate (100 Hz in real time), and the four liveliness tokens.
#[test]
fn topics_lists_keys_types_rates_and_tokens() {
    let scratch_dir = scratch("inspect", "topics");
    let dir = scratch_dir.path();
    let (builder, mut system, ()) = start_system(
        "inspect-topics",
        dir,
        &[
            "--duration",
            "30",
            "--learning",
            "off",
            "--clock",
            "realtime",
        ],
        |_| {},
    );
    let (ns, plant) = (builder.namespace(), builder.plant_endpoint());
    // Ticks flow once one force sample arrives.
    let first = run_with_limit(
        observer("echo", plant, ns)
            .arg(format!("{ns}/plant/force/2"))
            .args(["--count", "1", "--timeout", "60"]),
        Duration::from_secs(90),
    );
    assert!(
        first.status.success(),
        "{}\nsupervisor: {}",
        String::from_utf8_lossy(&first.stderr),
        system.supervisor.stderr()
    );

    let output = run_with_limit(
        observer("topics", plant, ns).args(["--duration", "2", "--json"]),
        Duration::from_secs(30),
    );
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"));
    let keys = report["keys"].as_array().expect("keys");
    let find = |key: String| {
        keys.iter()
            .find(|k| k["key"] == key.as_str())
            .unwrap_or_else(|| panic!("no {key} in {report}"))
    };
    // 100 Hz of wall time (a loaded machine may miss some ticks); the plant's
    // tick log every 100 ms.
    for (key, kind, rates) in [
        (format!("{ns}/plant/force/1"), "ForceSample", 20.0..=110.0),
        (format!("{ns}/plant/force/2"), "ForceSample", 20.0..=110.0),
        (format!("{ns}/plant/ticks"), "TickLog", 2.0..=11.0),
        (
            format!("{ns}/agent/1/correction"),
            "Correction",
            20.0..=110.0,
        ),
        (
            format!("{ns}/agent/2/correction"),
            "Correction",
            20.0..=110.0,
        ),
    ] {
        let row = find(key);
        assert_eq!(row["type"], kind, "{row}");
        let rate = row["rate_hz"].as_f64().expect("rate");
        assert!(rates.contains(&rate), "{row}");
    }
    let alive: Vec<&str> = report["alive"]
        .as_array()
        .expect("alive")
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    for role in ["plant", "agent/1", "agent/2", "supervisor"] {
        let prefix = format!("{ns}/alive/{role}/");
        assert!(
            alive.iter().any(|key| key.starts_with(&prefix)),
            "{role} not in {alive:?}"
        );
    }

    // The table form names the same keys.
    let output = run_with_limit(
        observer("topics", plant, ns).args(["--duration", "1"]),
        Duration::from_secs(30),
    );
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success());
    assert!(table.starts_with("KEY"), "{table}");
    assert!(table.contains(&format!("{ns}/plant/ticks")), "{table}");
}

/// Without a system, `hmc echo --count` fails after its timeout, naming what
/// it waited for, and `hmc topics` says that it saw nothing.
#[test]
fn inspection_without_a_system_ends_on_time() {
    let ns = common::namespace("inspect-none");
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let started = Instant::now();
    // An inspector that listens on a port of its own and connects nowhere.
    let alone = |args: &[&str]| {
        run_with_limit(
            Command::new(HMC)
                .args(args)
                .args(["--no-multicast-scouting", "-l", &listen])
                .args(["--namespace", &ns]),
            Duration::from_secs(30),
        )
    };
    let output = alone(&["echo", "--count", "1", "--timeout", "1"]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains(&format!("0 of 1 samples on {ns}/**")),
        "{stderr}"
    );
    assert!(started.elapsed() < Duration::from_secs(20));

    let output = alone(&["topics", "--duration", "0.5"]);
    assert!(output.status.success());
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("no samples under"), "{stdout}");

    let output = run_with_limit(
        Command::new(HMC).args(["topics", "--duration=-1"]),
        Duration::from_secs(30),
    );
    assert!(!output.status.success());
}

/// A recording of `hmc launch` (5 s, learning), in `dir/run`.
fn recorded_run(dir: &Path) -> std::path::PathBuf {
    let out = dir.join("run");
    common::launch(&out, &["--duration=5", "--learning=on"]);
    out
}

/// `hmc replay --publish --max` into a fresh namespace: `hmc echo` hears every
/// recorded force sample of agent 1, in order, with the recorded values; into
/// a namespace with a live plant it is refused, naming the plant.
#[test]
fn a_replay_publishes_every_recorded_sample_in_order_and_never_beside_a_live_plant() {
    let scratch_dir = scratch("inspect", "replay");
    let run = recorded_run(scratch_dir.path());
    let mcap = run.join("run.mcap");
    let recorded: Vec<f64> = csv::Reader::from_path(run.join("ticks.csv"))
        .unwrap()
        .deserialize::<hmc_recording::TraceRow>()
        .map(|row| row.unwrap().f1_n)
        .collect();
    assert_eq!(recorded.len(), 500);

    let ns = common::namespace("replay");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let zenoh = ["--no-multicast-scouting", "--namespace", &ns];
    let mut echo = Proc::start(
        "echo",
        Command::new(HMC)
            .args(["echo", &format!("{ns}/plant/force/1"), "-l", &endpoint])
            .args(zenoh)
            .args(["--count", "500", "--timeout", "60"])
            .env("RUST_LOG", "info"),
    );
    echo.wait_line(Duration::from_secs(20), |line| line.contains("subscribed"));
    let replay = run_with_limit(
        Command::new(HMC)
            .arg("replay")
            .arg(&mcap)
            .args(["--publish", "--max", "-e", &endpoint])
            .args(zenoh),
        Duration::from_secs(60),
    );
    let says = String::from_utf8_lossy(&replay.stdout);
    assert!(
        replay.status.success(),
        "{says}{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    assert!(says.contains(&format!("on namespace {ns:?}")), "{says}");
    let echoed = echo.wait(Duration::from_secs(60));
    assert!(
        echoed.status.success(),
        "{}",
        String::from_utf8_lossy(&echoed.stderr)
    );
    let heard: Vec<(u64, f64)> = String::from_utf8_lossy(&echoed.stdout)
        .lines()
        .map(|l| {
            let line: serde_json::Value = serde_json::from_str(l).unwrap();
            let m = &line["message"];
            (
                m["header"]["tick"].as_u64().unwrap(),
                m["force_n"].as_f64().unwrap(),
            )
        })
        .collect();
    let expected: Vec<(u64, f64)> = (0..).zip(recorded.iter().copied()).collect();
    assert_eq!(heard, expected, "every sample of agent 1, in order");

    // Beside a live plant: refused, naming it; nothing published.
    let builder = System::builder("replay-plant");
    let mut plant = builder.start_role(Role::Plant);
    let plant_endpoint = builder.plant_endpoint();
    plant.wait_until(
        Duration::from_secs(20),
        &format!("listening on {plant_endpoint}"),
        |_| listening(plant_endpoint),
    );
    let refused = run_with_limit(
        Command::new(HMC)
            .arg("replay")
            .arg(&mcap)
            .args(["--publish", "--max", "-e", plant_endpoint])
            .args([
                "--no-multicast-scouting",
                "--namespace",
                builder.namespace(),
            ]),
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("refused: plant (session") && stderr.contains("is alive in namespace"),
        "{stderr}"
    );
    assert!(!String::from_utf8_lossy(&refused.stdout).contains("published"));
}

/// `hmc replay --agent 2`: without changes the re-run is the recording on
/// every tick (difference exactly 0); with `agent.hidden_units=6` it differs,
/// and replay.csv and replay.png say how; a plant key is refused, named.
#[test]
fn a_what_if_rerun_of_an_agent_is_exact_unchanged_and_differs_changed() {
    let scratch_dir = scratch("inspect", "what-if");
    let dir = scratch_dir.path();
    let mcap = recorded_run(dir).join("run.mcap");
    let rerun = |out: &str, set: &[&str]| -> (String, Vec<(f64, f64)>) {
        let out = dir.join(out);
        let (code, stdout, stderr) = common::replay(
            &mcap,
            &[&["--agent", "2", "--out", out.to_str().unwrap()], set].concat(),
        );
        assert_eq!(code, Some(0), "{stderr}");
        let png = std::fs::read(out.join("replay.png")).unwrap();
        assert!(
            png.starts_with(b"\x89PNG") && png.len() > 10_000,
            "replay.png"
        );
        let rows: Vec<(f64, f64)> = csv::Reader::from_path(out.join("replay.csv"))
            .unwrap()
            .records()
            .map(|r| {
                let r = r.unwrap();
                (r[3].parse().unwrap(), r[4].parse().unwrap())
            })
            .collect();
        assert_eq!(rows.len(), 500);
        (stdout, rows)
    };
    let (said, same) = rerun("same", &[]);
    assert!(
        same.iter().all(|(_, d)| d.to_bits() == 0),
        "a difference without a change"
    );
    assert!(
        said.contains("RMS difference 0.000000 mm, no tick differs"),
        "{said}"
    );
    let (said, changed) = rerun("changed", &["--set", "agent.hidden_units=6"]);
    let rms = (changed.iter().map(|(_, d)| d * d).sum::<f64>() / 500.0).sqrt();
    assert!(rms > 1e-3 && rms < 20.0, "RMS difference {rms} mm");
    assert!(said.contains("first difference at tick 0"), "{said}");
    let (code, _, stderr) =
        common::replay(&mcap, &["--agent", "2", "--set", "plant.object.mass_kg=1"]);
    assert_eq!(code, Some(1));
    assert!(
        stderr.contains("`plant.object.mass_kg` cannot apply open loop"),
        "{stderr}"
    );
}
