//! Helpers of the system tests. Each file in `tests/` is a test crate of its own and
//! takes what it needs with `mod common;`, so a helper unused by one of them is not
//! dead code of the whole suite.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The `hmc` binary of this build.
pub const HMC: &str = env!("CARGO_BIN_EXE_hmc");
/// The `hmc-plant` binary of this build.
pub const PLANT: &str = env!("CARGO_BIN_EXE_hmc-plant");
/// The `hmc-agent` binary of this build.
pub const AGENT: &str = env!("CARGO_BIN_EXE_hmc-agent");

/// An empty scratch directory `hmc-SUITE-PID-NAME` in the system's temporary
/// directory (emptied first if a previous run left it).
pub fn scratch(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmc-{suite}-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A TCP port on loopback that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Waits up to `limit` for `child` to exit; `None` if it is still running.
pub fn wait_exit(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let started = Instant::now();
    while started.elapsed() < limit {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

/// Runs `command` to completion with its output captured (no stdin, warnings
/// only in its log); kills it and panics after `limit`.
pub fn run_with_limit(command: &mut Command, limit: Duration) -> Output {
    let mut child = command
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > limit {
            child.kill().ok();
            child.wait().ok();
            panic!("{command:?} still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Child processes, killed and reaped when dropped, whatever the test's outcome.
pub struct Children(pub Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for child in &mut self.0 {
            child.kill().ok();
            child.wait().ok();
        }
    }
}

/// What a snooping session heard of the latest start command of the supervisor.
#[derive(Default)]
pub struct Snoop {
    run_id: AtomicU64,
    members: std::sync::Mutex<Option<hmc_protocol::Members>>,
}

impl Snoop {
    /// The run id (0 until a start was heard).
    pub fn run_id(&self) -> u64 {
        self.run_id.load(Ordering::SeqCst)
    }

    /// The sessions the start names as the run's members.
    pub fn members(&self) -> Option<hmc_protocol::Members> {
        *self.members.lock().unwrap()
    }
}

/// The latest start command the supervisor sent, as `session` hears it; the
/// subscriber lives as long as the returned handle.
pub fn snoop_run_id(
    session: &zenoh::Session,
    keys: &hmc_protocol::Keys,
) -> (zenoh::pubsub::Subscriber<()>, Arc<Snoop>) {
    use hmc_protocol::{Command, CommandKind, Message};
    use zenoh::Wait;
    let snoop = Arc::new(Snoop::default());
    let seen = snoop.clone();
    let subscriber = session
        .declare_subscriber(keys.command())
        .callback(move |sample| {
            if let Ok(Command {
                header,
                kind: CommandKind::Start(spec),
            }) = Command::decode(&sample.payload().to_bytes())
            {
                *seen.members.lock().unwrap() = Some(spec.members);
                seen.run_id.store(header.run_id, Ordering::SeqCst);
            }
        })
        .wait()
        .unwrap();
    (subscriber, snoop)
}

/// The session an `hmc-agent` (logging at info) says it is up with, read from
/// its stderr; the receiver keeps the rest of its log (and the pipe drained).
pub fn agent_session(
    child: &mut Child,
) -> (hmc_protocol::SessionId, std::sync::mpsc::Receiver<String>) {
    use std::io::{BufRead, BufReader};
    let stderr = BufReader::new(child.stderr.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in stderr.lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let line = rx
            .recv_timeout(left)
            .expect("the agent never said it is up");
        if let Some(rest) = line.split("session=").nth(1) {
            let id = rest.split_whitespace().next().unwrap();
            return (id.parse().unwrap(), rx);
        }
    }
}
