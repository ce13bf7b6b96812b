//! The secured configuration of `launch/secure/`: a router with user/password
//! authentication and an access-control list that enforces the paper's
//! decentralization on the network. Real processes, all clients of the router.

use hmc_protocol::{Command, CommandKind, Correction, ForceSample, Header, Keys, Message};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

const HMC: &str = env!("CARGO_BIN_EXE_hmc");
const PLANT: &str = env!("CARGO_BIN_EXE_hmc-plant");
const AGENT: &str = env!("CARGO_BIN_EXE_hmc-agent");
const ROLES: [(&str, &str); 4] = [
    ("plant", "plant-secret"),
    ("agent1", "agent1-secret"),
    ("agent2", "agent2-secret"),
    ("supervisor", "supervisor-secret"),
];

struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for child in &mut self.0 {
            child.kill().ok();
            child.wait().ok();
        }
    }
}

fn secure(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/secure")
        .join(file)
}

fn credentials(user: &str, password: &str) -> [String; 2] {
    [
        format!("--cfg=transport/auth/usrpwd/user:\"{user}\""),
        format!("--cfg=transport/auth/usrpwd/password:\"{password}\""),
    ]
}

/// A router of the shipped configuration, with a dictionary of its own.
fn start_router(dir: &Path) -> (Child, String) {
    let users: String = ROLES.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
    std::fs::write(dir.join("users.txt"), users).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let router = Process::new(HMC)
        .arg("router")
        .arg(format!("--config={}", secure("router.json5").display()))
        .args(["-l", &endpoint])
        .arg(format!(
            "--cfg=transport/auth/usrpwd/dictionary_file:\"{}\"",
            dir.join("users.txt").display()
        ))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until it listens.
    let started = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "the router does not listen"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    (router, endpoint)
}

fn client(endpoint: &str, user: Option<(&str, &str)>) -> zenoh::Result<zenoh::Session> {
    let mut config = zenoh::Config::from_file(secure("agent2.json5")).unwrap();
    config
        .insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .unwrap();
    if let Some((user, password)) = user {
        config
            .insert_json5("transport/auth/usrpwd/user", &format!("\"{user}\""))
            .unwrap();
        config
            .insert_json5("transport/auth/usrpwd/password", &format!("\"{password}\""))
            .unwrap();
    }
    zenoh::open(config).wait()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmc-security-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Without credentials, or with a wrong password, no session is opened.
#[test]
fn a_session_without_credentials_cannot_connect() {
    let dir = scratch("credentials");
    let (router, endpoint) = start_router(&dir);
    let _router = Children(vec![router]);
    assert!(
        client(&endpoint, None).is_err(),
        "connected without credentials"
    );
    assert!(
        client(&endpoint, Some(("agent1", "wrong"))).is_err(),
        "connected with a wrong password"
    );
    assert!(
        client(&endpoint, Some(("nobody", "agent1-secret"))).is_err(),
        "connected as an unknown user"
    );
    assert!(
        client(&endpoint, Some(ROLES[1])).is_ok(),
        "the right credentials must connect"
    );
    std::fs::remove_dir_all(dir).ok();
}

/// A full run through the secured router equals the run in process; meanwhile a
/// session authenticated as agent 2 tries to be agent 1: it forges agent 1's
/// corrections for the very tick the plant waits for, and listens to force 1.
/// The router drops both: the run is unchanged, and not one force-1 sample
/// reaches it (while its own force 2 does).
#[test]
fn a_session_of_the_wrong_role_can_neither_act_as_agent_1_nor_read_its_force() {
    let dir = scratch("roles");
    let (router, endpoint) = start_router(&dir);
    let mut children = Children(vec![router]);
    let spawn =
        |program: &str, head: &[&str], role: usize, config: &str, tail: &[&str], out: Stdio| {
            let (user, password) = ROLES[role];
            Process::new(program)
                .args(head)
                .arg(format!("--config={}", secure(config).display()))
                .args(["-e", &endpoint])
                .args(credentials(user, password))
                .args(tail)
                .env("RUST_LOG", "warn")
                .stdout(out)
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        };
    children
        .0
        .push(spawn(PLANT, &[], 0, "plant.json5", &[], Stdio::null()));
    children.0.push(spawn(
        AGENT,
        &["--id=1"],
        1,
        "agent1.json5",
        &[],
        Stdio::null(),
    ));
    children.0.push(spawn(
        AGENT,
        &["--id=2"],
        2,
        "agent2.json5",
        &[],
        Stdio::null(),
    ));

    // The impostor: authenticated as agent 2.
    let keys = Keys::default();
    let session = client(&endpoint, Some(ROLES[2])).unwrap();
    let run_id = Arc::new(AtomicU64::new(0));
    let tick = Arc::new(AtomicU64::new(0));
    let own_forces = Arc::new(AtomicU64::new(0));
    let stolen_forces = Arc::new(AtomicU64::new(0));
    let (seen_run, seen_tick, own, stolen) = (
        run_id.clone(),
        tick.clone(),
        own_forces.clone(),
        stolen_forces.clone(),
    );
    let _commands = session
        .declare_subscriber(keys.command())
        .callback(move |s| {
            if let Ok(Command {
                header,
                kind: CommandKind::Start(_),
            }) = Command::decode(&s.payload().to_bytes())
            {
                seen_run.store(header.run_id, Ordering::SeqCst);
            }
        })
        .wait()
        .unwrap();
    let _force2 = session
        .declare_subscriber(keys.force(2))
        .callback(move |s| {
            if let Ok(force) = ForceSample::decode(&s.payload().to_bytes()) {
                seen_tick.store(force.header.tick, Ordering::SeqCst);
                own.fetch_add(1, Ordering::SeqCst);
            }
        })
        .wait()
        .unwrap();
    let _force1 = session
        .declare_subscriber(keys.force(1))
        .callback(move |_| {
            stolen.fetch_add(1, Ordering::SeqCst);
        })
        .wait()
        .unwrap();

    let out_dir = dir.join("out");
    let out_arg = format!("--out={}", out_dir.display());
    let mut supervisor = spawn(
        HMC,
        &["supervise"],
        3,
        "supervisor.json5",
        &[
            "--duration=30",
            "--learning=on",
            "--json",
            "--wait-timeout=20",
            &out_arg,
        ],
        Stdio::piped(),
    );
    let started = Instant::now();
    let mut forged = 0u64;
    while supervisor.try_wait().unwrap().is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the secured run hangs"
        );
        let (run, now) = (run_id.load(Ordering::SeqCst), tick.load(Ordering::SeqCst));
        if run != 0 {
            let forgery = Correction {
                header: Header::new(run, now),
                dx_mm: 5.0,
                mu_mm: 5.0,
                sigma_mm: 0.0,
                reward: 1.0,
                reward_estimate: 1.0,
                clipped: false,
            };
            session
                .put(keys.correction(1), forgery.encode())
                .wait()
                .unwrap();
            forged += 1;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let output = supervisor.wait_with_output().unwrap();
    assert!(output.status.success(), "the secured run failed");
    let secured: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let in_process = Process::new(HMC)
        .args(["simulate", "--json", "--duration=30", "--learning=on"])
        .output()
        .unwrap();
    let in_process: serde_json::Value = serde_json::from_slice(&in_process.stdout).unwrap();
    println!(
        "forged {forged} corrections; impostor received {} own forces, {} of agent 1's",
        own_forces.load(Ordering::SeqCst),
        stolen_forces.load(Ordering::SeqCst)
    );
    assert!(forged > 1000, "only {forged} forgeries were sent");
    assert!(
        own_forces.load(Ordering::SeqCst) > 1000,
        "the impostor's session did not work"
    );
    assert_eq!(
        stolen_forces.load(Ordering::SeqCst),
        0,
        "agent 2's session read force 1"
    );
    assert_eq!(secured, in_process, "a forged correction reached the plant");
    std::fs::remove_dir_all(dir).ok();
}
