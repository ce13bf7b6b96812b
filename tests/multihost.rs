//! The distributed system as it runs across hosts (docs/multi-host.md): in
//! client mode through `hmc router` on loopback, and in peer mode with every
//! process on its own host, the hosts being network namespaces on a bridge
//! (TEST-NET-2 addresses, 198.51.100.0/24). Both against the in-process
//! simulation, bit for bit.

mod common;

use common::{free_port, scratch, wait_exit, AGENT, HMC, PLANT};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// The trial both tests run (10 s of plant time, 1000 lockstep ticks).
const TRIAL: [&str; 4] = [
    "--duration=10",
    "--learning=on",
    "--json",
    "--wait-timeout=20",
];

/// The Zenoh configuration files of `launch/zenoh/`.
fn zenoh_file(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/zenoh")
        .join(name)
        .display()
        .to_string()
}

/// `hmc simulate` with the same trial, in process.
fn simulate() -> serde_json::Value {
    let mut child = Command::new(HMC)
        .args(["simulate", "--duration=10", "--learning=on", "--json"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hmc simulate");
    let status = wait_exit(&mut child, Duration::from_secs(30));
    if status.is_none() {
        child.kill().ok();
    }
    let output = child.wait_with_output().unwrap();
    assert!(
        status.is_some_and(|s| s.success()),
        "hmc simulate: {status:?}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("hmc simulate --json prints JSON")
}

/// The processes of one test, each with its stdout and stderr in files of the
/// scratch directory; every child still running is killed when the test ends,
/// whatever happens.
struct Processes {
    dir: PathBuf,
    children: Vec<(String, Child)>,
}

impl Processes {
    fn new(dir: &Path) -> Self {
        Processes {
            dir: dir.to_path_buf(),
            children: Vec::new(),
        }
    }

    /// Starts `command` as `name` (stdout and stderr to `name.out`, `name.err`).
    fn start(&mut self, name: &str, mut command: Command) -> usize {
        let file =
            |ext: &str| std::fs::File::create(self.dir.join(format!("{name}.{ext}"))).unwrap();
        let child = command
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(file("out"))
            .stderr(file("err"))
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name} ({command:?}): {e}"));
        self.children.push((name.to_string(), child));
        self.children.len() - 1
    }

    /// Everything the processes wrote to stderr, for a failure message.
    fn logs(&self) -> String {
        let mut text = String::new();
        for (name, _) in &self.children {
            let err =
                std::fs::read_to_string(self.dir.join(format!("{name}.err"))).unwrap_or_default();
            text.push_str(&format!("--- {name} stderr:\n{err}\n"));
        }
        text
    }

    /// Waits (bounded) for process `index` to exit and asserts success.
    fn expect_success(&mut self, index: usize, limit: Duration) {
        let status = wait_exit(&mut self.children[index].1, limit);
        let name = &self.children[index].0;
        assert!(
            status.is_some_and(|s| s.success()),
            "{name}: {}\n{}",
            status.map_or(format!("still running after {limit:?}"), |s| s.to_string()),
            self.logs()
        );
    }

    /// The supervisor's `--json` summary (stdout of process `name`).
    fn json_of(&self, name: &str) -> serde_json::Value {
        let text = std::fs::read_to_string(self.dir.join(format!("{name}.out"))).unwrap();
        serde_json::from_str(&text)
            .unwrap_or_else(|e| panic!("{name} printed no JSON ({e}): {text}\n{}", self.logs()))
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        for (_, child) in &mut self.children {
            child.kill().ok();
            child.wait().ok();
        }
    }
}

/// A router started as `hmc router`, waited for until it prints that it listens.
struct Router(Child);

impl Router {
    fn start(endpoint: &str) -> Router {
        let mut child = Command::new(HMC)
            .args(["router", "-l", endpoint, "--no-multicast-scouting"])
            // A backstop should the test process die without its Drop guard.
            .arg("--duration=120")
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn hmc router");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            if let Some(Ok(line)) = lines.next() {
                tx.send(line).ok();
            }
            // Keep reading until the router exits, so that it never blocks on stdout.
            for _ in lines {}
        });
        let router = Router(child);
        let line = rx
            .recv_timeout(Duration::from_secs(15))
            .expect("hmc router did not say it listens within 15 s");
        assert!(
            line.contains("listening on") && line.contains(endpoint),
            "{line}"
        );
        router
    }
}

impl Drop for Router {
    fn drop(&mut self) {
        self.0.kill().ok();
        self.0.wait().ok();
    }
}

/// Client mode on loopback: `hmc router`, and the plant, both agents and the
/// supervisor as clients of it (no process connects to another directly). The
/// lockstep trial gives the in-process numbers, and every process exits 0.
#[test]
fn client_mode_through_hmc_router_equals_in_process() {
    let dir = scratch("multihost", "client");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let namespace = format!("hmc-mh-client-{}", std::process::id());
    let _router = Router::start(&endpoint);
    // `--no-multicast-scouting`: a client with multicast scouting on still binds
    // the multicast port to answer scouts, even with an endpoint to connect to.
    let client = [
        "--mode",
        "client",
        "-e",
        &endpoint,
        "--no-multicast-scouting",
        "--namespace",
        &namespace,
    ];
    let mut processes = Processes::new(&dir);
    let mut plant = Command::new(PLANT);
    plant.args(client).arg("--wait-timeout=30");
    let plant = processes.start("plant", plant);
    let mut agents = Vec::new();
    for id in ["1", "2"] {
        let mut agent = Command::new(AGENT);
        agent
            .args(["--id", id])
            .args(client)
            .arg("--wait-timeout=30");
        agents.push(processes.start(&format!("agent{id}"), agent));
    }
    let mut supervisor = Command::new(HMC);
    supervisor
        .arg("supervise")
        .args(client)
        .args(TRIAL)
        .arg(format!("--out={}", dir.join("run").display()));
    let supervisor = processes.start("supervisor", supervisor);

    processes.expect_success(supervisor, Duration::from_secs(30));
    let distributed = processes.json_of("supervisor");
    for index in [plant, agents[0], agents[1]] {
        processes.expect_success(index, Duration::from_secs(10));
    }
    assert_eq!(distributed, simulate(), "{}", processes.logs());
    drop(processes);
    std::fs::remove_dir_all(dir).ok();
}

/// Prefix of the network namespaces of this test; the process id follows.
const NETNS_PREFIX: &str = "hmcmh";

/// Runs `ip ARGS`, returning its stderr on failure.
fn ip(args: &[&str]) -> Result<(), String> {
    let output = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run `ip {}`: {e}", args.join(" ")))?;
    if output.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}` failed ({}): {}",
            args.join(" "),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ))
    }
}

/// Deletes namespaces left by an earlier run of this test that was killed
/// before its guard could (their process id is gone).
fn delete_stale_namespaces() {
    let Ok(output) = Command::new("ip").args(["netns", "list"]).output() else {
        return;
    };
    for line in String::from_utf8_lossy(&output.stdout).lines() {
        let Some(name) = line.split_whitespace().next() else {
            continue;
        };
        let Some(rest) = name.strip_prefix(NETNS_PREFIX) else {
            continue;
        };
        let pid: String = rest.chars().take_while(char::is_ascii_digit).collect();
        if !pid.is_empty() && !Path::new(&format!("/proc/{pid}")).exists() {
            ip(&["netns", "del", name]).ok();
        }
    }
}

/// The test's network: one namespace per host, each with `eth0` on a bridge in
/// a switch namespace. Nothing is created in the test process's own namespace,
/// and every namespace (with its veth ends and the bridge) is deleted on drop.
struct Network {
    switch: String,
    hosts: Vec<String>,
}

impl Network {
    /// Creates the switch and one host per `(name, address)`.
    fn create(hosts: &[(&str, &str)]) -> Result<Network, String> {
        let prefix = format!("{NETNS_PREFIX}{}", std::process::id());
        let switch = format!("{prefix}-sw");
        ip(&["netns", "add", &switch])?;
        let mut network = Network {
            switch: switch.clone(),
            hosts: Vec::new(),
        };
        let sw = switch.as_str();
        ip(&["-n", sw, "link", "add", "br0", "type", "bridge"])?;
        ip(&["-n", sw, "link", "set", "br0", "up"])?;
        for (index, (name, address)) in hosts.iter().enumerate() {
            let host = format!("{prefix}-{name}");
            ip(&["netns", "add", &host])?;
            network.hosts.push(host.clone());
            let port = format!("p{index}");
            ip(&[
                "-n", sw, "link", "add", &port, "type", "veth", "peer", "name", "eth0", "netns",
                &host,
            ])?;
            ip(&["-n", sw, "link", "set", &port, "master", "br0"])?;
            ip(&["-n", sw, "link", "set", &port, "up"])?;
            ip(&[
                "-n",
                &host,
                "addr",
                "add",
                &format!("{address}/24"),
                "dev",
                "eth0",
            ])?;
            ip(&["-n", &host, "link", "set", "eth0", "up"])?;
            ip(&["-n", &host, "link", "set", "lo", "up"])?;
        }
        Ok(network)
    }

    /// `program` to be run on host `index` (`ip netns exec`, which execs it:
    /// the child's process id is the program's).
    fn command(&self, index: usize, program: &str) -> Command {
        let mut command = Command::new("ip");
        command.args(["netns", "exec", &self.hosts[index], program]);
        command
    }
}

impl Drop for Network {
    fn drop(&mut self) {
        for name in self.hosts.iter().chain([&self.switch]) {
            if let Err(error) = ip(&["netns", "del", name]) {
                eprintln!("warning: {error}");
            }
        }
    }
}

/// Peer mode across four hosts, as docs/multi-host.md tells: the plant, each
/// agent and the supervisor in a network namespace of their own, started with
/// the files of `launch/zenoh/` and `-e` to the others' addresses. Skips (and
/// says why) where namespaces cannot be made: no `ip` or no privilege.
#[test]
fn peers_on_four_hosts_in_network_namespaces_equal_in_process() {
    if let Err(error) = ip(&["-V"]) {
        println!("SKIPPED peers_on_four_hosts_in_network_namespaces: no `ip` (iproute2): {error}");
        return;
    }
    delete_stale_namespaces();
    const PLANT_ADDRESS: &str = "198.51.100.1";
    const SUPERVISOR_ADDRESS: &str = "198.51.100.4";
    let hosts = [
        ("plant", PLANT_ADDRESS),
        ("agent1", "198.51.100.2"),
        ("agent2", "198.51.100.3"),
        ("supervisor", SUPERVISOR_ADDRESS),
    ];
    let network = match Network::create(&hosts) {
        Ok(network) => network,
        Err(error) => {
            println!("SKIPPED peers_on_four_hosts_in_network_namespaces: cannot create network namespaces: {error}");
            return;
        }
    };
    let dir = scratch("multihost", "netns");
    let namespace = format!("hmc-mh-netns-{}", std::process::id());
    let plant_endpoint = format!("tcp/{PLANT_ADDRESS}:7447");
    let supervisor_endpoint = format!("tcp/{SUPERVISOR_ADDRESS}:7448");
    let mut processes = Processes::new(&dir);

    // The plant as documented: the file's listener (0.0.0.0:7447 of its host).
    let mut plant = network.command(0, PLANT);
    plant
        .args(["--config", &zenoh_file("plant-peer.json5")])
        .args(["--namespace", &namespace, "--wait-timeout=30"]);
    let plant = processes.start("plant", plant);
    // The supervisor with an explicit listener on its host's address (`-l`
    // replaces the file's `tcp/0.0.0.0:7448`).
    let mut supervisor = network.command(3, HMC);
    supervisor
        .args([
            "supervise",
            "--config",
            &zenoh_file("supervisor-peer.json5"),
        ])
        .args(["-l", &supervisor_endpoint, "-e", &plant_endpoint])
        .args(["--namespace", &namespace])
        .args(TRIAL)
        .arg(format!("--out={}", dir.join("run").display()));
    let supervisor = processes.start("supervisor", supervisor);
    let mut agents = Vec::new();
    for (host, id) in [(1, "1"), (2, "2")] {
        let mut agent = network.command(host, AGENT);
        agent
            .args(["--id", id, "--config", &zenoh_file("agent-peer.json5")])
            .args(["-e", &plant_endpoint, "-e", &supervisor_endpoint])
            .args(["--namespace", &namespace, "--wait-timeout=30"]);
        agents.push(processes.start(&format!("agent{id}"), agent));
    }

    processes.expect_success(supervisor, Duration::from_secs(30));
    let distributed = processes.json_of("supervisor");
    for index in [plant, agents[0], agents[1]] {
        processes.expect_success(index, Duration::from_secs(10));
    }
    assert_eq!(distributed, simulate(), "{}", processes.logs());
    drop(processes);
    drop(network);
    std::fs::remove_dir_all(dir).ok();
}
