//! The distributed system as it runs across hosts (docs/multi-host.md): in
//! client mode through `hmc router` on loopback, and in peer mode with every
//! process on its own host, the hosts being network namespaces on a bridge
//! (TEST-NET-2 addresses, 198.51.100.0/24), in a user namespace when not run
//! as root. Both against the in-process simulation, bit for bit.

use crate::common;
use crate::security;

use common::{
    free_port, namespace, run_with_limit, scratch, start_router, Proc, Role, RoleProcess, System,
    AGENT, HMC, PLANT,
};
use hmc_protocol::AgentId;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The trial both tests run (10 s of plant time, 1000 lockstep ticks); its first
/// two flags are the schedule `hmc simulate` takes too.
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

/// The supervisor's successful run, then every other process's successful
/// exit, and the supervisor's `--json` summary equal to the trial in process.
fn assert_equals_in_process(system: &mut System) {
    let output = system.expect_success(Role::Supervisor, Duration::from_secs(30));
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| {
        panic!(
            "the supervisor printed no JSON ({e}): {text}\n{}",
            system.logs()
        )
    });
    for role in [
        Role::Plant,
        Role::Agent(AgentId::One),
        Role::Agent(AgentId::Two),
    ] {
        system.expect_success(role, Duration::from_secs(10));
    }
    assert_eq!(summary, common::simulate(&TRIAL[..2]), "{}", system.logs());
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
    assert_equals_in_process(&mut system);
}

/// Runs `program ARGS` to completion, returning its stderr on failure.
fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let output = run_with_limit(Command::new(program).args(args), Duration::from_secs(10));
    if output.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}` failed ({}): {}",
            args.join(" "),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ))
    }
}

/// A network namespace of its own, held by a `cat` that reads the test's pipe:
/// it ends (and with its last process the namespace) when the holder is
/// dropped or the test process dies.
struct Holder {
    child: Child,
    pid: String,
}

impl Holder {
    fn new() -> Result<Holder, String> {
        let mut child = Command::new("unshare")
            .args(["--net", "--", "sh", "-c", "echo up; exec cat"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start `unshare --net`: {e}"))?;
        let pid = child.id().to_string();
        // The line comes after the namespace was made (or never).
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .ok();
        if line.trim() != "up" {
            let mut stderr = String::new();
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut stderr)
                .ok();
            child.kill().ok();
            child.wait().ok();
            return Err(format!("`unshare --net` failed: {}", stderr.trim()));
        }
        Ok(Holder { child, pid })
    }

    /// Runs `ip ARGS` in this namespace.
    fn ip(&self, args: &[&str]) -> Result<(), String> {
        run(
            "nsenter",
            &[&["-t", &self.pid, "-n", "ip"][..], args].concat(),
        )
    }
}

impl Drop for Holder {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

/// The test's network: one namespace per host, each with `eth0` on a bridge in
/// a switch namespace. Nothing is created in the test process's own namespace;
/// every namespace (with its veth ends and the bridge) ends with its holder
/// and the processes started in it.
struct Network {
    _switch: Holder,
    hosts: Vec<Holder>,
}

impl Network {
    /// Creates the switch and one host per address.
    fn create(addresses: &[&str]) -> Result<Network, String> {
        let switch = Holder::new()?;
        switch.ip(&["link", "add", "br0", "type", "bridge"])?;
        switch.ip(&["link", "set", "br0", "up"])?;
        let mut hosts = Vec::new();
        for (index, address) in addresses.iter().enumerate() {
            let host = Holder::new()?;
            let port = format!("p{index}");
            switch.ip(&[
                "link", "add", &port, "type", "veth", "peer", "name", "eth0", "netns", &host.pid,
            ])?;
            switch.ip(&["link", "set", &port, "master", "br0"])?;
            switch.ip(&["link", "set", &port, "up"])?;
            host.ip(&["addr", "add", &format!("{address}/24"), "dev", "eth0"])?;
            host.ip(&["link", "set", "eth0", "up"])?;
            host.ip(&["link", "set", "lo", "up"])?;
            hosts.push(host);
        }
        Ok(Network {
            _switch: switch,
            hosts,
        })
    }

    /// `program` to be run on host `index` (`nsenter`, which execs it: the
    /// child's process id is the program's).
    fn command(&self, index: usize, program: &str) -> Command {
        let mut command = Command::new("nsenter");
        command.args(["-t", &self.hosts[index].pid, "-n", "--", program]);
        command
    }
}

/// Whether this process runs as root (of its user namespace): `/proc/self`
/// belongs to the effective user.
/// Set in the environment of the test re-run in a user namespace.
const IN_USER_NAMESPACE: &str = "HMC_MULTIHOST_USER_NAMESPACE";

/// Runs test `name` of this binary again in a user namespace of its own, as
/// its root (`unshare --user --map-root-user --net`), and fails as it fails;
/// where unprivileged user namespaces are disabled, fails naming the sysctls.
fn rerun_in_user_namespace(name: &str) {
    assert!(
        std::env::var_os(IN_USER_NAMESPACE).is_none(),
        "not root inside the user namespace"
    );
    let unshare = ["--user", "--map-root-user", "--net", "--"];
    let probe = run_with_limit(
        Command::new("unshare").args(unshare).arg("true"),
        Duration::from_secs(10),
    );
    assert!(
        probe.status.success(),
        "not root, and no user namespace can be made ({}: {}): network namespaces \
         need root or unprivileged user namespaces (sysctl kernel.unprivileged_userns_clone=1 \
         where it exists, user.max_user_namespaces > 0)",
        probe.status,
        String::from_utf8_lossy(&probe.stderr).trim()
    );
    let output = run_with_limit(
        Command::new("unshare")
            .args(unshare)
            .arg(std::env::current_exe().unwrap())
            .args([name, "--exact", "--nocapture", "--test-threads=1"])
            .env(IN_USER_NAMESPACE, "1"),
        Duration::from_secs(180),
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    let log = format!("{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "in a user namespace: {log}");
    assert!(stdout.contains("1 passed"), "the test did not run: {log}");
}

/// Peer mode across four hosts, as docs/multi-host.md tells: the plant, each
/// agent and the supervisor in a network namespace of their own, started with
/// the files of `launch/zenoh/` and `-e` to the others' addresses. Needs
/// iproute2 and util-linux (`unshare`, `nsenter`); not as root, it runs in a
/// user namespace, and fails where none can be made.
#[test]
fn peers_on_four_hosts_in_network_namespaces_equal_in_process() {
    if !common::is_root() {
        return rerun_in_user_namespace(
            "peers_on_four_hosts_in_network_namespaces_equal_in_process",
        );
    }
    const PLANT_ADDRESS: &str = "198.51.100.1";
    const SUPERVISOR_ADDRESS: &str = "198.51.100.4";
    // The plant, agent 1, agent 2 and the supervisor.
    let hosts = [
        PLANT_ADDRESS,
        "198.51.100.2",
        "198.51.100.3",
        SUPERVISOR_ADDRESS,
    ];
    let network = Network::create(&hosts)
        .unwrap_or_else(|error| panic!("cannot create network namespaces: {error}"));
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
        agent1: start(Role::Agent(AgentId::One), 1, AGENT, &agent("1")),
        agent2: start(Role::Agent(AgentId::Two), 2, AGENT, &agent("2")),
    };
    assert_equals_in_process(&mut system);
    drop(system);
    drop(network);
}

/// The secured layout across hosts, as docs/security.md tells: `hmc router`
/// with the shipped `launch/secure/router.json5` on a host of its own, and the
/// plant, each agent and the supervisor on theirs, every one a client of the
/// router over QUIC with mutual TLS (certificates of a CA made for the test; the
/// router's names its address), its password and the shipped configuration.
/// The lockstep trial gives the in-process numbers. Not as root, it runs in a
/// user namespace.
#[test]
fn the_secured_layout_on_five_hosts_equals_in_process() {
    if !common::is_root() {
        return rerun_in_user_namespace("the_secured_layout_on_five_hosts_equals_in_process");
    }
    const ROUTER_ADDRESS: &str = "198.51.100.10";
    // The router, the plant, agent 1, agent 2 and the supervisor.
    let hosts = [
        ROUTER_ADDRESS,
        "198.51.100.11",
        "198.51.100.12",
        "198.51.100.13",
        "198.51.100.14",
    ];
    let network = Network::create(&hosts)
        .unwrap_or_else(|error| panic!("cannot create network namespaces: {error}"));
    let scratch_dir = scratch("multihost", "secured");
    let dir = scratch_dir.path();
    let certificates = security::Certificates::for_router(dir, ROUTER_ADDRESS);
    // The scheme of the secured links: the one word to change for `tls/` once
    // eclipse-zenoh/zenoh#2557 is fixed (docs/security.md).
    let endpoint = format!("{SECURED_SCHEME}/{ROUTER_ADDRESS}:7447");
    let (_router, line) = start_router(
        network
            .command(0, HMC)
            .arg("router")
            .args(security::router_args(dir, &certificates))
            .args(["-l", &endpoint, "--duration=120"])
            .env("RUST_LOG", "info"),
    );
    assert!(line.contains(&endpoint), "{line}");
    let start = |role: Role, host: usize, config: &str, args: &[&str]| {
        let (user, password) = security::ROLES[role.index()];
        let mut command = network.command(host, role.program());
        command
            .args(role.subcommand())
            .arg(format!("--config={}", security::secure(config).display()))
            .args(["-e", &endpoint])
            .args(security::credentials(user, password))
            .args(certificates.client_args(user))
            .args(args)
            .env("RUST_LOG", "warn");
        Proc::start(&role.name(), &mut command)
    };
    let out = format!("--out={}", dir.join("run").display());
    let mut supervisor_args = TRIAL.to_vec();
    supervisor_args.push(&out);
    let started = std::time::Instant::now();
    let mut system = System {
        plant: start(Role::Plant, 1, "plant.json5", &["--wait-timeout=30"]),
        agent1: start(
            Role::Agent(AgentId::One),
            2,
            "agent1.json5",
            &["--wait-timeout=30"],
        ),
        agent2: start(
            Role::Agent(AgentId::Two),
            3,
            "agent2.json5",
            &["--wait-timeout=30"],
        ),
        supervisor: start(Role::Supervisor, 4, "supervisor.json5", &supervisor_args),
    };
    assert_equals_in_process(&mut system);
    println!(
        "secured across five network namespaces: {:.2} s for the 10-s trial, start to exit",
        started.elapsed().as_secs_f64()
    );
    drop(system);
    drop(network);
}

/// The scheme of the secured multi-host links (docs/security.md).
const SECURED_SCHEME: &str = "quic";
