//! `hmc echo` and `hmc topics` against the real system: a plant, two agents and
//! a supervisor started as processes on loopback, observed by a fifth process
//! connected to the plant.

mod common;

use common::{free_port, run_with_limit, scratch, AGENT, HMC, PLANT};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Every child of a test; all are killed when the test ends, passed or not.
#[derive(Default)]
struct Children(Vec<(String, Child)>);

impl Children {
    /// Starts `command` in the background, its stdout to `NAME.out` and its
    /// stderr to `NAME.log` in `dir`.
    fn spawn(&mut self, dir: &Path, name: &str, command: &mut Command) {
        let out = std::fs::File::create(dir.join(format!("{name}.out"))).unwrap();
        let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
        let child = command
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        self.0.push((name.to_string(), child));
    }

    /// Waits for the child called `name` to exit; panics after `limit`.
    fn wait(&mut self, name: &str, limit: Duration) -> std::process::ExitStatus {
        let (_, child) = self
            .0
            .iter_mut()
            .find(|(n, _)| n == name)
            .expect("known child");
        let started = Instant::now();
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                return status;
            }
            assert!(
                started.elapsed() < limit,
                "{name} still running after {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            child.kill().ok();
            child.wait().ok();
        }
    }
}

/// Waits until something listens on `port`.
fn wait_listening(port: u16, limit: Duration) {
    let address = SocketAddr::from(([127, 0, 0, 1], port));
    let started = Instant::now();
    while TcpStream::connect_timeout(&address, Duration::from_millis(200)).is_err() {
        assert!(
            started.elapsed() < limit,
            "nothing listens on {port} after {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A system of four processes in namespace `ns`: the plant listening on its own
/// port, the agents connected to the plant and the supervisor, the supervisor
/// running one trial with `trial` arguments. Returns the plant's endpoint.
fn start_system(
    children: &mut Children,
    dir: &Path,
    ns: &str,
    trial: &[&str],
    before_agents: impl FnOnce(&mut Children, &str),
) -> String {
    let plant_port = free_port();
    let supervisor_port = free_port();
    let plant = format!("tcp/127.0.0.1:{plant_port}");
    let supervisor = format!("tcp/127.0.0.1:{supervisor_port}");
    let common = [
        "--mode",
        "peer",
        "--no-multicast-scouting",
        "--namespace",
        ns,
    ];
    children.spawn(
        dir,
        "plant",
        Command::new(PLANT).args(common).args(["-l", &plant]),
    );
    wait_listening(plant_port, Duration::from_secs(20));
    before_agents(children, &plant);
    // As docs/inspecting-traffic.md starts them: each agent listens on loopback
    // (so that an inspector told of it by gossip reaches it) and autoconnects to
    // nothing (so that the agents have no link to each other).
    for id in ["1", "2"] {
        let listen = format!("tcp/127.0.0.1:{}", free_port());
        children.spawn(
            dir,
            &format!("agent{id}"),
            Command::new(AGENT).args(common).args([
                "--id",
                id,
                "-e",
                &plant,
                "-e",
                &supervisor,
                "-l",
                &listen,
                "--cfg",
                "scouting/gossip/autoconnect:[]",
            ]),
        );
    }
    children.spawn(
        dir,
        "supervisor",
        Command::new(HMC)
            .arg("supervise")
            .args(common)
            .args(["-l", &supervisor, "-e", &plant])
            .arg(format!("--out={}", dir.join("run").display()))
            .args(["--wait-timeout", "30"])
            .args(trial),
    );
    plant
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

fn log(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap_or_default()
}

/// `hmc echo` prints one decoded JSON line per force sample, ticks in order.
#[test]
fn echo_prints_decoded_force_samples() {
    let dir = scratch("inspect", "echo");
    let ns = format!("inspect-echo-{}", std::process::id());
    let mut children = Children::default();
    // The echo subscribes before the agents and the supervisor exist, so that
    // it is there before the lockstep trial's first tick.
    start_system(
        &mut children,
        &dir,
        &ns,
        &["--duration", "5", "--learning", "on"],
        |children, plant| {
            children.spawn(
                &dir,
                "echo",
                observer("echo", plant, &ns)
                    .arg(format!("{ns}/plant/force/1"))
                    .args(["--count", "5", "--timeout", "60"]),
            );
            std::thread::sleep(Duration::from_millis(500));
        },
    );
    let status = children.wait("echo", Duration::from_secs(90));
    let output = std::fs::read_to_string(dir.join("echo.out")).unwrap_or_default();
    assert!(
        status.success(),
        "echo failed: {status}\n{output}\n{}\nsupervisor: {}",
        log(&dir, "echo"),
        log(&dir, "supervisor")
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
        assert_eq!(line["message"]["header"]["protocol_version"], 2, "{line}");
        ticks.push(line["message"]["header"]["tick"].as_u64().expect("tick"));
    }
    assert!(ticks.windows(2).all(|w| w[0] < w[1]), "ticks {ticks:?}");

    let status = children.wait("supervisor", Duration::from_secs(90));
    assert!(
        status.success(),
        "supervisor failed: {status}\n{}",
        log(&dir, "supervisor")
    );
    drop(children);
    std::fs::remove_dir_all(dir).ok();
}

/// `hmc topics --json` lists every key of a running trial with its message type
/// and its rate (100 Hz in real time), and the four liveliness tokens.
#[test]
fn topics_lists_keys_types_rates_and_tokens() {
    let dir = scratch("inspect", "topics");
    let ns = format!("inspect-topics-{}", std::process::id());
    let mut children = Children::default();
    let plant = start_system(
        &mut children,
        &dir,
        &ns,
        &[
            "--duration",
            "30",
            "--learning",
            "off",
            "--clock",
            "realtime",
        ],
        |_, _| {},
    );
    // Ticks flow once one force sample arrives.
    let first = run_with_limit(
        observer("echo", &plant, &ns)
            .arg(format!("{ns}/plant/force/2"))
            .args(["--count", "1", "--timeout", "60"]),
        Duration::from_secs(90),
    );
    assert!(
        first.status.success(),
        "{}\nsupervisor: {}",
        String::from_utf8_lossy(&first.stderr),
        log(&dir, "supervisor")
    );

    let output = run_with_limit(
        observer("topics", &plant, &ns).args(["--duration", "2", "--json"]),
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
    for (key, kind) in [
        (format!("{ns}/plant/force/1"), "ForceSample"),
        (format!("{ns}/plant/force/2"), "ForceSample"),
        (format!("{ns}/plant/state"), "PlantState"),
        (format!("{ns}/agent/1/correction"), "Correction"),
        (format!("{ns}/agent/2/correction"), "Correction"),
    ] {
        let row = find(key);
        assert_eq!(row["type"], kind, "{row}");
        let rate = row["rate_hz"].as_f64().expect("rate");
        // 100 Hz of wall time; a loaded machine may miss some ticks.
        assert!((20.0..=110.0).contains(&rate), "{row}");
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
        observer("topics", &plant, &ns).args(["--duration", "1"]),
        Duration::from_secs(30),
    );
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success());
    assert!(table.starts_with("KEY"), "{table}");
    assert!(table.contains(&format!("{ns}/plant/state")), "{table}");
    drop(children);
    std::fs::remove_dir_all(dir).ok();
}

/// Without a system, `hmc echo --count` fails after its timeout, naming what
/// it waited for, and `hmc topics` says that it saw nothing.
#[test]
fn inspection_without_a_system_ends_on_time() {
    let ns = format!("inspect-none-{}", std::process::id());
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let started = Instant::now();
    let output = run_with_limit(
        Command::new(HMC).args([
            "echo",
            "--count",
            "1",
            "--timeout",
            "1",
            "--no-multicast-scouting",
            "-l",
            &listen,
            "--namespace",
            &ns,
        ]),
        Duration::from_secs(30),
    );
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains(&format!("0 of 1 samples on {ns}/**")),
        "{stderr}"
    );
    assert!(started.elapsed() < Duration::from_secs(20));

    let output = run_with_limit(
        Command::new(HMC).args([
            "topics",
            "--duration",
            "0.5",
            "--no-multicast-scouting",
            "-l",
            &listen,
            "--namespace",
            &ns,
        ]),
        Duration::from_secs(30),
    );
    assert!(output.status.success());
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("no samples under"), "{stdout}");

    let output = run_with_limit(
        Command::new(HMC).args(["topics", "--duration=-1"]),
        Duration::from_secs(30),
    );
    assert!(!output.status.success());
}
