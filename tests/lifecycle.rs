//! What a user does to the whole system, with the real binaries: SIGTERM and
//! SIGKILL to `hmc launch`, a second launch into the same output directory,
//! and a SIGKILL of the recorder read back by readers that are not ours (the
//! mcap crate's, and the Python `mcap` package's: `pip install mcap`).

mod common;

use common::{scratch, HMC};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `hmc launch` with its output captured in the background (so that a full
/// pipe never blocks it), killed on drop.
struct Launch {
    child: Child,
    stderr: Option<std::thread::JoinHandle<String>>,
}

impl Launch {
    fn start(out: &Path, args: &[&str]) -> Self {
        let mut child = Command::new(HMC)
            .arg("launch")
            .arg(format!("--out={}", out.display()))
            .args(args)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn hmc launch");
        let mut pipe = child.stderr.take().unwrap();
        let stderr = std::thread::spawn(move || {
            let mut text = String::new();
            pipe.read_to_string(&mut text).ok();
            text
        });
        Self {
            child,
            stderr: Some(stderr),
        }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Its stderr, once it has exited.
    fn stderr(&mut self) -> String {
        self.stderr
            .take()
            .map(|t| t.join().unwrap())
            .unwrap_or_default()
    }
}

impl Drop for Launch {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

/// The fields of /proc/PID/stat after the command name: state, ppid, ...
fn stat(pid: u32) -> Option<Vec<String>> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = &text[text.rfind(')')? + 1..];
    Some(after.split_whitespace().map(str::to_string).collect())
}

/// A process that has ended (gone, or a zombie nobody reaped yet).
fn gone(pid: u32) -> bool {
    stat(pid).is_none_or(|fields| fields[0] == "Z" || fields[0] == "X")
}

/// The live children of `parent`, with their command lines.
fn children_of(parent: u32) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        let Some(fields) = stat(pid) else { continue };
        if fields[1] == parent.to_string() && !gone(pid) {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            found.push((pid, String::from_utf8_lossy(&cmdline).replace('\0', " ")));
        }
    }
    found
}

/// Waits until `file` has at least `bytes` bytes (the run is recording).
fn wait_for_bytes(file: &Path, bytes: u64, launch: &mut Launch) {
    let started = Instant::now();
    while std::fs::metadata(file).map_or(0, |m| m.len()) < bytes {
        if let Some(status) = launch.child.try_wait().unwrap() {
            panic!("hmc launch ended early ({status}): {}", launch.stderr());
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "{} never reached {bytes} bytes",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The four children of a running launch.
fn four_children(launch: &Launch) -> Vec<(u32, String)> {
    let children = children_of(launch.pid());
    assert_eq!(children.len(), 4, "children of hmc launch: {children:?}");
    children
}

fn signal(pid: u32, signal: i32) {
    // SAFETY: kill(2) on a process this test started (or its child).
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, signal) }, 0);
}

/// Waits (up to `limit`) until every pid is gone; the time it took.
fn time_until_gone(pids: &[u32], from: Instant, limit: Duration) -> Duration {
    while !pids.iter().all(|&pid| gone(pid)) {
        let alive: Vec<u32> = pids.iter().copied().filter(|&p| !gone(p)).collect();
        assert!(
            from.elapsed() < limit,
            "still running after {limit:?}: {alive:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    from.elapsed()
}

/// SIGTERM to `hmc launch`: a second launch into the same --out meanwhile is
/// refused at once naming the holder; then every process is gone within 2 s
/// and launch exits 143.
#[test]
fn sigterm_to_launch_stops_every_process_and_a_second_launch_is_refused() {
    let out = scratch("lifecycle", "sigterm");
    let mut launch = Launch::start(&out, &["--clock=realtime", "--duration=60"]);
    wait_for_bytes(&out.join("ticks.csv.partial"), 2_000, &mut launch);
    let children = four_children(&launch);

    let started = Instant::now();
    let second = Command::new(HMC)
        .args(["launch", "--clock=realtime", "--duration=60"])
        .arg(format!("--out={}", out.display()))
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .output()
        .unwrap();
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
    signal(launch.pid(), libc::SIGTERM);
    let pids: Vec<u32> = children.iter().map(|c| c.0).chain([launch.pid()]).collect();
    let status = loop {
        if let Some(status) = launch.child.try_wait().unwrap() {
            break status;
        }
        assert!(
            sent.elapsed() < Duration::from_secs(5),
            "hmc launch still runs"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let all_gone = time_until_gone(&pids, sent, Duration::from_secs(5));
    let log = launch.stderr();
    println!(
        "second launch refused in {refused_in:?}; SIGTERM to every process gone: {all_gone:?} (exit {status})"
    );
    assert_eq!(status.code(), Some(143), "{log}");
    assert!(all_gone <= Duration::from_secs(2), "{all_gone:?}");
    std::fs::remove_dir_all(out).ok();
}

/// SIGKILL to `hmc launch`: its children die with it (PR_SET_PDEATHSIG) within 1 s.
#[test]
fn sigkill_of_launch_takes_its_children_along() {
    let out = scratch("lifecycle", "sigkill");
    let mut launch = Launch::start(&out, &["--clock=realtime", "--duration=60"]);
    wait_for_bytes(&out.join("ticks.csv.partial"), 2_000, &mut launch);
    let children: Vec<u32> = four_children(&launch).iter().map(|c| c.0).collect();
    let sent = Instant::now();
    signal(launch.pid(), libc::SIGKILL);
    let all_gone = time_until_gone(&children, sent, Duration::from_secs(5));
    println!("SIGKILL of hmc launch to its children gone: {all_gone:?}");
    assert!(all_gone <= Duration::from_secs(1), "{all_gone:?}");
    std::fs::remove_dir_all(out).ok();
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
    let output = Command::new("python3")
        .args(["-c", script])
        .arg(path)
        .output()
        .expect("python3 is needed (with `pip install mcap`)");
    let says = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "the Python mcap reader failed (is `pip install mcap` done?): {}{says}",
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
    let out = scratch("lifecycle", "recorder-kill");
    let mut launch = Launch::start(&out, &["--duration=1200", "--tick-timeout-ms=1000"]);
    let csv_path: PathBuf = out.join("ticks.csv.partial");
    wait_for_bytes(&csv_path, 200_000, &mut launch);
    let (supervisor, _) = four_children(&launch)
        .into_iter()
        .find(|(_, cmdline)| cmdline.contains(" supervise "))
        .expect("the supervisor process");
    signal(supervisor, libc::SIGKILL);
    let limit = Instant::now() + Duration::from_secs(20);
    while launch.child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < limit, "hmc launch did not end");
        std::thread::sleep(Duration::from_millis(20));
    }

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
    std::fs::remove_dir_all(out).ok();
}

/// Runs `hmc ARGS` to its end; (exit code, stderr).
fn hmc(args: &[&str], stdout: Stdio) -> (Option<i32>, String) {
    let output = Command::new(HMC)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// A closed pipe ends a command quietly (141, as if by SIGPIPE); a full disk
/// gives an error naming standard output; neither panics.
#[test]
fn output_errors_end_cleanly() {
    let mut child = Command::new(HMC)
        .args(["simulate", "--duration=1", "--json"])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away before anything is printed
    let output = child.wait_with_output().unwrap();
    let says = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(141), "{says}");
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
    let out = scratch("lifecycle", "small");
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
    std::fs::remove_dir_all(out).ok();
}
