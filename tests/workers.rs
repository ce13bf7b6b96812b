//! Monte Carlo studies over `hmc worker` processes (docs/workers.md): two real
//! workers on loopback serve `hmc experiment monte-carlo --workers`, which must
//! write the files of the in-process study, byte for byte, even when one worker
//! is SIGKILLed in the middle.

mod common;

use common::{free_port, scratch, wait_exit, HMC};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// `text` without terminal colour codes.
fn plain(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// A child process whose stderr is collected line by line; killed when dropped.
struct Process {
    name: String,
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
}

impl Process {
    fn start(name: &str, args: &[String], log: &str) -> Process {
        let mut child = Command::new(HMC)
            .args(args)
            .env("RUST_LOG", log)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        let lines = Arc::new(Mutex::new(Vec::new()));
        let sink = lines.clone();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                sink.lock().unwrap().push(plain(&line));
            }
        });
        Process {
            name: name.to_string(),
            child,
            lines,
        }
    }

    fn log(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    /// Lines of stderr that contain `text`.
    fn count(&self, text: &str) -> usize {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .filter(|l| l.contains(text))
            .count()
    }

    /// Waits until a line of stderr contains `text`.
    fn wait_for(&mut self, text: &str, limit: Duration) {
        self.wait_for_count(text, 1, limit);
    }

    /// Waits until `count` lines of stderr contain `text`.
    fn wait_for_count(&mut self, text: &str, count: usize, limit: Duration) {
        let started = Instant::now();
        while self.count(text) < count {
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!(
                    "{} exited ({status}) before {text:?}:\n{}",
                    self.name,
                    self.log()
                );
            }
            assert!(
                started.elapsed() < limit,
                "{}: no {text:?} after {limit:?}:\n{}",
                self.name,
                self.log()
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Waits for a successful exit.
    fn expect_success(&mut self, limit: Duration) {
        let status = wait_exit(&mut self.child, limit).unwrap_or_else(|| {
            panic!(
                "{} still running after {limit:?}:\n{}",
                self.name,
                self.log()
            )
        });
        // Let the reader thread take the last lines.
        std::thread::sleep(Duration::from_millis(50));
        assert!(
            status.success(),
            "{} failed ({status}):\n{}",
            self.name,
            self.log()
        );
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// An `hmc worker` listening on its own loopback port.
fn worker(name: &str, namespace: &str, port: u16, extra: &[&str]) -> Process {
    let mut args = strings(&[
        "worker",
        "-l",
        &endpoint(port),
        "--no-multicast-scouting",
        "--namespace",
        namespace,
    ]);
    args.extend(strings(extra));
    let mut process = Process::start(name, &args, "warn,hmc::study::workers=debug");
    process.wait_for("worker ready", Duration::from_secs(10));
    process
}

/// `hmc experiment monte-carlo` with `study` into `out`, plus `extra` flags.
fn monte_carlo(name: &str, study: &[&str], out: &Path, extra: &[String]) -> Process {
    let mut args = strings(&["experiment", "monte-carlo"]);
    args.extend(strings(study));
    args.push(format!("--out={}", out.display()));
    args.extend(extra.iter().cloned());
    Process::start(name, &args, "warn,hmc::study::workers=info")
}

/// The coordinator flags: connect to each worker, listen on loopback only.
fn coordinator_flags(namespace: &str, ports: &[u16], extra: &[&str]) -> Vec<String> {
    let mut args = strings(&[
        "--workers",
        "--no-multicast-scouting",
        "--namespace",
        namespace,
    ]);
    args.extend(strings(&["-l", "tcp/127.0.0.1:0"]));
    for &port in ports {
        args.push("-e".into());
        args.push(endpoint(port));
    }
    args.extend(strings(extra));
    args
}

/// The study's files are those of the same study in process, byte for byte.
fn assert_same_as_in_process(study: &[&str], distributed: &Path, scratch_dir: &Path) {
    let local = scratch_dir.join("in-process");
    monte_carlo("in-process study", study, &local, &[]).expect_success(Duration::from_secs(30));
    for file in ["summary.json", "trials.csv"] {
        let read = |dir: &Path| {
            std::fs::read_to_string(dir.join(file))
                .unwrap_or_else(|e| panic!("{}: {e}", dir.join(file).display()))
        };
        assert_eq!(read(distributed), read(&local), "{file} differs");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(distributed.join("summary.json")).unwrap())
            .unwrap();
    let trials = study[1].parse::<u64>().unwrap();
    assert_eq!(summary["trials"], trials, "{summary}");
}

#[test]
fn two_workers_give_the_in_process_summary() {
    let dir = scratch("workers", "two");
    let namespace = format!("hmc-workers-two-{}", std::process::id());
    let ports = [free_port(), free_port()];
    let _w1 = worker("worker 1", &namespace, ports[0], &[]);
    let _w2 = worker("worker 2", &namespace, ports[1], &[]);
    let study = ["--trials", "40", "--set", "trial.duration_s=20"];
    let out = dir.join("distributed");
    let started = Instant::now();
    let mut coordinator = monte_carlo(
        "coordinator",
        &study,
        &out,
        &coordinator_flags(&namespace, &ports, &[]),
    );
    coordinator.expect_success(Duration::from_secs(30));
    println!("distributed study: {:?}", started.elapsed());
    let log = coordinator.log();
    assert!(log.contains("job done"), "{log}");
    assert_same_as_in_process(&study, &out, &dir);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_worker_killed_mid_study_loses_no_trial() {
    let dir = scratch("workers", "kill");
    let namespace = format!("hmc-workers-kill-{}", std::process::id());
    let ports = [free_port(), free_port()];
    let mut victim = worker("worker to kill", &namespace, ports[0], &[]);
    // The survivor exits by itself once told that the job is done.
    let mut survivor = worker("surviving worker", &namespace, ports[1], &["--once"]);
    // Slow trials in small batches: the study is still running when the victim
    // has handed back its first batch.
    let study = ["--trials", "80", "--set", "trial.duration_s=60"];
    let out = dir.join("distributed");
    let mut coordinator = monte_carlo(
        "coordinator",
        &study,
        &out,
        &coordinator_flags(&namespace, &ports, &["--batch-size", "2"]),
    );
    // Kill the victim right after it took a batch, once it has handed one back:
    // it then certainly holds a batch it will never finish.
    victim.wait_for("batch handed back", Duration::from_secs(20));
    let taken = victim.count("took a batch");
    victim.wait_for_count("took a batch", taken + 1, Duration::from_secs(20));
    victim.child.kill().unwrap();
    let killed = Instant::now();
    assert!(
        coordinator.child.try_wait().unwrap().is_none(),
        "the study ended before the kill:\n{}",
        coordinator.log()
    );
    coordinator.expect_success(Duration::from_secs(30));
    println!("study finished {:?} after the kill", killed.elapsed());
    let log = coordinator.log();
    assert!(
        log.contains("worker left with unfinished trials: handing them out again"),
        "{log}"
    );
    assert!(!log.contains("handed_out_again=0"), "{log}");
    survivor.expect_success(Duration::from_secs(10));
    assert!(survivor.log().contains("job over"), "{}", survivor.log());
    assert_same_as_in_process(&study, &out, &dir);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_coordinator_without_workers_fails_with_a_clear_error() {
    let dir = scratch("workers", "none");
    let namespace = format!("hmc-workers-none-{}", std::process::id());
    let started = Instant::now();
    let mut coordinator = monte_carlo(
        "coordinator",
        &["--trials", "4"],
        &dir.join("out"),
        &coordinator_flags(&namespace, &[], &["--worker-timeout", "1"]),
    );
    let status = wait_exit(&mut coordinator.child, Duration::from_secs(15))
        .expect("the coordinator waits for ever");
    std::thread::sleep(Duration::from_millis(50));
    assert!(!status.success());
    let log = coordinator.log();
    assert!(log.contains("no hmc worker came in 1 s"), "{log}");
    assert!(log.contains(&namespace), "{log}");
    println!("failed after {:?}", started.elapsed());
    assert!(!dir.join("out/summary.json").exists());
    std::fs::remove_dir_all(dir).ok();
}
