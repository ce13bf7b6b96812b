//! The distributed system as it runs across hosts (docs/multi-host.md): in
//! client mode through `hmc router` on loopback, and in peer mode with every
//! process on its own host, the hosts being network namespaces on a bridge
//! (TEST-NET-2 addresses, 198.51.100.0/24). Both against the in-process
//! simulation, bit for bit.

mod common;

use common::{
    free_port, namespace, run_with_limit, scratch, start_router, Proc, Role, System, AGENT, HMC,
    PLANT,
};
use std::path::Path;
use std::process::Command;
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
    let output = run_with_limit(
        Command::new(HMC).args(["simulate", "--duration=10", "--learning=on", "--json"]),
        Duration::from_secs(30),
    );
    assert!(
        output.status.success(),
        "hmc simulate: {}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("hmc simulate --json prints JSON")
}

/// The supervisor's successful run, then every other process's successful
/// exit; the supervisor's `--json` summary.
fn summary_of(system: &mut System) -> serde_json::Value {
    let output = system.expect_success(Role::Supervisor, Duration::from_secs(30));
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    let summary = serde_json::from_str(&text).unwrap_or_else(|e| {
        panic!(
            "the supervisor printed no JSON ({e}): {text}\n{}",
            system.logs()
        )
    });
    for role in [Role::Plant, Role::Agent(1), Role::Agent(2)] {
        system.expect_success(role, Duration::from_secs(10));
    }
    summary
}

/// Client mode on loopback: `hmc router`, and the plant, both agents and the
/// supervisor as clients of it (no process connects to another directly). The
/// lockstep trial gives the in-process numbers, and every process exits 0.
#[test]
fn client_mode_through_hmc_router_equals_in_process() {
    let scratch_dir = scratch("multihost", "client");
    let dir = scratch_dir.path();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (_router, line) = start_router(
        Command::new(HMC)
            .args(["router", "-l", &endpoint, "--no-multicast-scouting"])
            // A backstop should the test process die without its Drop guard.
            .arg("--duration=120")
            .env("RUST_LOG", "warn"),
    );
    assert!(line.contains(&endpoint), "{line}");
    // `--no-multicast-scouting`: a client with multicast scouting on still binds
    // the multicast port to answer scouts, even with an endpoint to connect to.
    let mut system = System::builder("mh-client")
        .clients_of(&endpoint)
        .plant_args(["--wait-timeout=30"])
        .agents_args(["--wait-timeout=30"])
        .supervisor_args(TRIAL)
        .supervisor_args([format!("--out={}", dir.join("run").display())])
        .start();
    let distributed = summary_of(&mut system);
    assert_eq!(distributed, simulate(), "{}", system.logs());
}

/// Prefix of the network namespaces of this test; the process id follows.
const NETNS_PREFIX: &str = "hmcmh";

/// Runs `ip ARGS`, returning its stderr on failure.
fn ip(args: &[&str]) -> Result<(), String> {
    let output = run_with_limit(Command::new("ip").args(args), Duration::from_secs(10));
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
    let output = run_with_limit(
        Command::new("ip").args(["netns", "list"]),
        Duration::from_secs(10),
    );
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
/// the files of `launch/zenoh/` and `-e` to the others' addresses. Needs root
/// and iproute2 (`ip netns`), and fails where namespaces cannot be made.
#[test]
fn peers_on_four_hosts_in_network_namespaces_equal_in_process() {
    delete_stale_namespaces();
    const PLANT_ADDRESS: &str = "198.51.100.1";
    const SUPERVISOR_ADDRESS: &str = "198.51.100.4";
    let hosts = [
        ("plant", PLANT_ADDRESS),
        ("agent1", "198.51.100.2"),
        ("agent2", "198.51.100.3"),
        ("supervisor", SUPERVISOR_ADDRESS),
    ];
    let network = Network::create(&hosts).unwrap_or_else(|error| {
        panic!("cannot create network namespaces (root and iproute2 are needed): {error}")
    });
    let scratch_dir = scratch("multihost", "netns");
    let dir = scratch_dir.path();
    let namespace = namespace("mh-netns");
    let plant_endpoint = format!("tcp/{PLANT_ADDRESS}:7447");
    let supervisor_endpoint = format!("tcp/{SUPERVISOR_ADDRESS}:7448");
    let start = |role: Role, host: usize, program: &str, args: &[&str]| {
        let mut command = network.command(host, program);
        command
            .args(args)
            .args(["--namespace", &namespace])
            .env("RUST_LOG", "warn");
        Proc::start(&role.name(), &mut command)
    };
    let (plant_file, agent_file, supervisor_file) = (
        zenoh_file("plant-peer.json5"),
        zenoh_file("agent-peer.json5"),
        zenoh_file("supervisor-peer.json5"),
    );
    let out = format!("--out={}", dir.join("run").display());
    // The supervisor with an explicit listener on its host's address (`-l`
    // replaces the file's `tcp/0.0.0.0:7448`).
    let mut supervisor = vec!["supervise", "--config", &supervisor_file];
    supervisor.extend(["-l", &supervisor_endpoint, "-e", &plant_endpoint]);
    supervisor.extend(TRIAL);
    supervisor.push(&out);
    let agent = |id| {
        let links = ["-e", &plant_endpoint, "-e", &supervisor_endpoint];
        [
            &["--id", id, "--config", &agent_file][..],
            &links,
            &["--wait-timeout=30"],
        ]
        .concat()
    };
    let mut system = System {
        // The plant as documented: the file's listener (0.0.0.0:7447 of its host).
        plant: start(
            Role::Plant,
            0,
            PLANT,
            &["--config", &plant_file, "--wait-timeout=30"],
        ),
        supervisor: start(Role::Supervisor, 3, HMC, &supervisor),
        agent1: start(Role::Agent(1), 1, AGENT, &agent("1")),
        agent2: start(Role::Agent(2), 2, AGENT, &agent("2")),
    };
    let distributed = summary_of(&mut system);
    assert_eq!(distributed, simulate(), "{}", system.logs());
    drop(system);
    drop(network);
}
