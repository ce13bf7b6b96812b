//! Monte Carlo studies over `hmc worker` processes (docs/workers.md): two real
//! workers on loopback serve `hmc experiment monte-carlo --workers`, which must
//! write the files of the in-process study, byte for byte, even when one worker
//! is SIGKILLed in the middle.

use crate::common;

use common::{assert_same_files, free_port, namespace, run_study, scratch, Proc, HMC};
use nix::sys::signal::Signal;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// `hmc ARGS` as `name`, logging with filter `log`.
fn start(name: &str, args: &[String], log: &str) -> Proc {
    Proc::start(name, Command::new(HMC).args(args).env("RUST_LOG", log))
}

/// Waits for a successful exit; the process's stderr.
fn expect_success(process: &mut Proc, limit: Duration) -> String {
    let output = process.wait(limit);
    let log = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(
        output.status.success(),
        "{} failed ({}):\n{log}",
        process.name(),
        output.status
    );
    log
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// An `hmc worker` listening on its own loopback port.
fn worker(name: &str, namespace: &str, port: u16, extra: &[&str]) -> Proc {
    let mut args = strings(&[
        "worker",
        "-l",
        &endpoint(port),
        "--no-multicast-scouting",
        "--namespace",
        namespace,
    ]);
    args.extend(strings(extra));
    let mut process = start(name, &args, "warn,hmc::study::workers=debug");
    process.wait_line(Duration::from_secs(10), |line| {
        line.contains("worker ready")
    });
    process
}

/// `hmc experiment monte-carlo` with `study` into `out`, plus `extra` flags.
fn monte_carlo(name: &str, study: &[&str], out: &Path, extra: &[String]) -> Proc {
    let mut args = strings(&["experiment", "monte-carlo"]);
    args.extend(strings(study));
    args.push(format!("--out={}", out.display()));
    args.extend(extra.iter().cloned());
    start(name, &args, "warn,hmc::study::workers=info")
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
    run_study(&[&["experiment", "monte-carlo"], study].concat(), &local);
    assert_same_files(
        distributed,
        &local,
        &["summary.json", "trials.csv"],
        "on the workers",
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(distributed.join("summary.json")).unwrap())
            .unwrap();
    let trials = study[1].parse::<u64>().unwrap();
    assert_eq!(summary["trials"], trials, "{summary}");
}

#[test]
fn two_workers_give_the_in_process_summary() {
    let scratch_dir = scratch("workers", "two");
    let dir = scratch_dir.path();
    let namespace = namespace("workers-two");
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
    let log = expect_success(&mut coordinator, Duration::from_secs(30));
    println!("distributed study: {:?}", started.elapsed());
    assert!(log.contains("job done"), "{log}");
    assert_same_as_in_process(&study, &out, dir);
}

#[test]
fn a_worker_killed_mid_study_loses_no_trial() {
    let scratch_dir = scratch("workers", "kill");
    let dir = scratch_dir.path();
    let namespace = namespace("workers-kill");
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
    let within = Duration::from_secs(20);
    victim.wait_line(within, |line| line.contains("batch handed back"));
    victim.wait_new_line(within, |line| line.contains("took a batch"));
    victim.signal(Signal::SIGKILL);
    let killed = Instant::now();
    assert!(
        coordinator.running(),
        "the study ended before the kill:\n{}",
        coordinator.stderr()
    );
    let log = expect_success(&mut coordinator, Duration::from_secs(30));
    println!("study finished {:?} after the kill", killed.elapsed());
    assert!(
        log.contains("worker left with unfinished trials: handing them out again"),
        "{log}"
    );
    assert!(!log.contains("handed_out_again=0"), "{log}");
    let log = expect_success(&mut survivor, Duration::from_secs(10));
    assert!(log.contains("job over"), "{log}");
    assert_same_as_in_process(&study, &out, dir);
}

#[test]
fn a_coordinator_without_workers_fails_with_a_clear_error() {
    let scratch_dir = scratch("workers", "none");
    let dir = scratch_dir.path();
    let namespace = namespace("workers-none");
    let started = Instant::now();
    let mut coordinator = monte_carlo(
        "coordinator",
        &["--trials", "4"],
        &dir.join("out"),
        &coordinator_flags(&namespace, &[], &["--worker-timeout", "1"]),
    );
    let output = coordinator
        .output(Duration::from_secs(15))
        .expect("the coordinator waits for ever");
    assert!(!output.status.success());
    let log = String::from_utf8_lossy(&output.stderr);
    assert!(log.contains("no hmc worker came in 1 s"), "{log}");
    assert!(log.contains(&namespace), "{log}");
    println!("failed after {:?}", started.elapsed());
    assert!(!dir.join("out/summary.json").exists());
}
