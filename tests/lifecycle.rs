//! What a user does to the whole system, with the real binaries: SIGTERM and
//! SIGKILL to `hmc launch`, a second launch into the same output directory,
//! and a SIGKILL of the recorder read back by readers that are not ours (the
//! mcap crate's, and the Python `mcap` package's, in the tests' own virtual environment).

use crate::common;

use common::{
    children_of, gone, run_with_limit, scratch, send_signal, wait_for_bytes, wait_until, Proc, HMC,
};
use nix::sys::signal::Signal;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// `hmc launch` into `out` with `args`, its output read in the background (so
/// that a full pipe never blocks it).
fn start_launch(out: &Path, args: &[&str]) -> Proc {
    Proc::start_with_stdout(
        "hmc launch",
        Command::new(HMC)
            .arg("launch")
            .arg(format!("--out={}", out.display()))
            .args(args)
            .env("RUST_LOG", "warn"),
        Stdio::null(),
    )
}

/// Waits until the launch records (ticks.csv.partial in `out` has 2000 bytes).
fn wait_for_recording(out: &Path, launch: &mut Proc) {
    let partial = out.join("ticks.csv.partial");
    wait_for_bytes(&partial, 2_000, launch, Duration::from_secs(60));
}

/// The four children of a running launch.
fn four_children(launch: &Proc) -> Vec<(u32, String)> {
    let children = children_of(launch.pid());
    assert_eq!(children.len(), 4, "children of hmc launch: {children:?}");
    children
}

/// Waits (up to `limit`) until every pid is gone; the time it took.
fn time_until_gone(pids: &[u32], from: Instant, limit: Duration) -> Duration {
    let all_gone = wait_until(limit.saturating_sub(from.elapsed()), || {
        pids.iter().all(|&pid| gone(pid))
    });
    let alive: Vec<u32> = pids.iter().copied().filter(|&p| !gone(p)).collect();
    assert!(all_gone, "still running after {limit:?}: {alive:?}");
    from.elapsed()
}

/// SIGTERM to `hmc launch`: a second launch into the same --out meanwhile is
/// refused at once naming the holder; then every process is gone within 2 s
/// and launch exits 143.
#[test]
fn sigterm_to_launch_stops_every_process_and_a_second_launch_is_refused() {
    let out_dir = scratch("lifecycle", "sigterm");
    let out = out_dir.path();
    let mut launch = start_launch(out, &["--clock=realtime", "--duration=60"]);
    wait_for_recording(out, &mut launch);
    let children = four_children(&launch);

    let started = Instant::now();
    let second = run_with_limit(
        Command::new(HMC)
            .args(["launch", "--clock=realtime", "--duration=60"])
            .arg(format!("--out={}", out.display())),
        Duration::from_secs(30),
    );
    let refused_in = started.elapsed();
    let says = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "the second launch ran: {says}");
    assert!(
        says.contains(&format!("pid {}", launch.pid())) && says.contains("in use"),
        "{says}"
    );
    assert!(
        refused_in < Duration::from_secs(2),
        "refused after {refused_in:?}"
    );
    // It started nothing: the first run's children are still the only ones.
    assert_eq!(four_children(&launch).len(), 4);

    let sent = Instant::now();
    launch.signal(Signal::SIGTERM);
    let pids: Vec<u32> = children.iter().map(|c| c.0).chain([launch.pid()]).collect();
    let status = launch
        .wait_timeout(Duration::from_secs(5))
        .expect("hmc launch still runs");
    let all_gone = time_until_gone(&pids, sent, Duration::from_secs(5));
    let log = String::from_utf8_lossy(&launch.wait(Duration::ZERO).stderr).into_owned();
    println!(
        "second launch refused in {refused_in:?}; SIGTERM to every process gone: {all_gone:?} (exit {status})"
    );
    assert_eq!(status.code(), Some(143), "{log}");
    assert!(all_gone <= Duration::from_secs(2), "{all_gone:?}");
}

/// SIGKILL to `hmc launch`: its children die with it (PR_SET_PDEATHSIG) within 1 s.
#[test]
fn sigkill_of_launch_takes_its_children_along() {
    let out_dir = scratch("lifecycle", "sigkill");
    let out = out_dir.path();
    let mut launch = start_launch(out, &["--clock=realtime", "--duration=60"]);
    wait_for_recording(out, &mut launch);
    let children: Vec<u32> = four_children(&launch).iter().map(|c| c.0).collect();
    let sent = Instant::now();
    launch.signal(Signal::SIGKILL);
    let all_gone = time_until_gone(&children, sent, Duration::from_secs(5));
    println!("SIGKILL of hmc launch to its children gone: {all_gone:?}");
    assert!(all_gone <= Duration::from_secs(1), "{all_gone:?}");
}

/// The messages of an MCAP file as the Python `mcap` package reads them
/// (`make_reader(f).iter_messages()`): (count, count on the tick topic).
fn python_mcap_counts(path: &Path) -> (usize, usize) {
    let script = r#"
import sys
from mcap.reader import make_reader
total = ticks = 0
with open(sys.argv[1], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages():
        total += 1
        ticks += channel.topic.endswith("/supervisor/tick")
print(total, ticks)
"#;
    let output = run_with_limit(
        Command::new(common::python())
            .args(["-c", script])
            .arg(path),
        Duration::from_secs(60),
    );
    let says = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "the Python mcap reader failed: {}{says}",
        String::from_utf8_lossy(&output.stderr)
    );
    let counts: Vec<usize> = says
        .split_whitespace()
        .map(|n| n.parse().unwrap())
        .collect();
    (counts[0], counts[1])
}

/// The messages of an MCAP file as the mcap crate reads them.
fn crate_mcap_counts(path: &Path) -> (usize, usize) {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = (0, 0);
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        counts.0 += 1;
        counts.1 += usize::from(message.channel.topic.ends_with("/supervisor/tick"));
    }
    counts
}

/// SIGKILL of the recorder (the supervisor) in the middle of a run: both
/// `.partial` files read back with readers that are not the writer's code, up
/// to the same flushed tick.
#[test]
fn a_sigkilled_recorder_leaves_files_the_standard_readers_read() {
    let out_dir = scratch("lifecycle", "recorder-kill");
    let out = out_dir.path();
    let mut launch = start_launch(out, &["--duration=1200", "--tick-timeout-ms=1000"]);
    let csv_path: PathBuf = out.join("ticks.csv.partial");
    wait_for_bytes(&csv_path, 200_000, &mut launch, Duration::from_secs(60));
    let (supervisor, _) = four_children(&launch)
        .into_iter()
        .find(|(_, cmdline)| cmdline.contains(" supervise "))
        .expect("the supervisor process");
    send_signal(supervisor, Signal::SIGKILL);
    assert!(
        launch.wait_timeout(Duration::from_secs(20)).is_some(),
        "hmc launch did not end"
    );

    let mcap_path = out.join("run.mcap.partial");
    let (python_total, python_ticks) = python_mcap_counts(&mcap_path);
    let (crate_total, crate_ticks) = crate_mcap_counts(&mcap_path);
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    assert!(csv.ends_with('\n'), "ticks.csv.partial ends mid-row");
    let mut reader = csv::Reader::from_reader(csv.as_bytes());
    let width = reader.headers().unwrap().len();
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert!(rows.iter().all(|r| r.len() == width), "a short row");
    println!(
        "recovered after SIGKILL: {crate_total} messages ({crate_ticks} ticks) by the mcap crate, \
         {python_total} ({python_ticks}) by Python mcap, {} CSV rows",
        rows.len()
    );
    assert_eq!((python_total, python_ticks), (crate_total, crate_ticks));
    assert!(crate_ticks >= 500, "only {crate_ticks} ticks recovered");
    // Both files are flushed together every 100 ticks (from tick 0); a kill
    // between the two writes leaves the CSV one flush behind.
    assert_eq!(
        crate_ticks % 100,
        1,
        "MCAP cut between flushes: {crate_ticks} ticks"
    );
    assert_eq!(
        rows.len() % 100,
        1,
        "CSV cut between flushes: {} rows",
        rows.len()
    );
    assert!(crate_ticks.abs_diff(rows.len()) <= 100);
    // The partial recording verifies up to its last flush, and says so.
    let said = common::assert_verifies(&mcap_path, crate_ticks as u64);
    assert!(
        said.contains(&format!(
            "a partial recording: verified up to its last complete tick, {}, of 120000",
            crate_ticks - 1
        )),
        "{said}"
    );
}

/// Runs `hmc ARGS` to its end with its stdout to `stdout`; (exit code, stderr).
fn hmc(args: &[&str], stdout: Stdio) -> (Option<i32>, String) {
    let output = Proc::start_with_stdout(
        "hmc",
        Command::new(HMC).args(args).env("RUST_LOG", "warn"),
        stdout,
    )
    .wait(Duration::from_secs(60));
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// A closed pipe ends a command quietly (141, as if by SIGPIPE); a full disk
/// gives an error naming standard output; neither panics.
#[test]
fn output_errors_end_cleanly() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader); // the reader goes away before anything is printed
    let (code, says) = hmc(&["simulate", "--duration=1", "--json"], Stdio::from(writer));
    assert_eq!(code, Some(141), "{says}");
    assert!(!says.contains("panicked"), "{says}");
    assert!(
        says.trim().is_empty(),
        "a closed pipe is no error to report: {says}"
    );

    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let (code, says) = hmc(&["simulate", "--duration=1", "--json"], Stdio::from(full));
    assert_eq!(code, Some(1), "{says}");
    assert!(
        says.contains("standard output") && says.contains("No space left"),
        "{says}"
    );
    assert!(!says.contains("panicked"), "{says}");
}

/// The smaller items: impossible arguments are refused before anything runs,
/// naming what is wrong.
#[test]
fn impossible_arguments_are_refused_before_anything_runs() {
    let out_dir = scratch("lifecycle", "small");
    let out = out_dir.path();
    let out_arg = format!("--out={}", out.display());
    for (args, names) in [
        (vec!["simulate", "--duration=1e-300"], "trial.duration_s"),
        (
            vec!["launch", "--duration=1e-300", &out_arg],
            "trial.duration_s",
        ),
        (
            vec!["launch", "--tick-timeout-ms=0", &out_arg],
            "tick-timeout-ms",
        ),
        (
            vec!["experiment", "monte-carlo", "--trials=0", &out_arg],
            "--trials",
        ),
        (
            vec!["simulate", "--set=plant.object.damping_n_s_per_m=2000"],
            "plant.object.damping_n_s_per_m",
        ),
        (
            vec!["simulate", "--config=/nonexistent/hmc.toml"],
            "/nonexistent/hmc.toml",
        ),
    ] {
        let started = Instant::now();
        let (code, says) = hmc(&args, Stdio::null());
        assert!(matches!(code, Some(1 | 2)), "{args:?}: {code:?} {says}");
        assert!(says.contains(names), "{args:?}: {says}");
        assert!(started.elapsed() < Duration::from_secs(5), "{args:?} ran");
        // One cause, said once.
        assert!(says.matches("(os error").count() <= 1, "{args:?}: {says}");
    }
    // No launch got as far as its processes: no recording was started.
    assert!(!out.join("ticks.csv.partial").exists());

    // --trace naming a directory is refused before the trial, leaving nothing.
    let (code, says) = hmc(
        &[
            "simulate",
            "--duration=1",
            &format!("--trace={}", out.display()),
        ],
        Stdio::null(),
    );
    assert_eq!(code, Some(1), "{says}");
    assert!(
        says.contains("--trace") && says.contains("directory"),
        "{says}"
    );
    let hidden: Vec<_> = std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .flatten()
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.starts_with(".hmc-lifecycle-") && name.ends_with(".partial")
        })
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
}
