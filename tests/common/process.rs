//! One child process of a test: killed and reaped when dropped, its stdout and
//! stderr read as they come, every wait on it bounded.

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};
use wait_timeout::ChildExt;

/// How long a pipe may stay open after its process exited (a child of it may
/// hold it), and how long a killed process may take to be reaped.
const PIPE_CLOSE: Duration = Duration::from_secs(10);

/// How often a wait on a process looks whether it has exited.
const POLL: Duration = Duration::from_millis(5);

/// The lines of one pipe, read by a thread of their own (so that a full pipe
/// never blocks the process), kept from the start.
struct Lines {
    rx: Receiver<String>,
    seen: Vec<String>,
    /// The first line the next `wait_for` looks at.
    cursor: usize,
    closed: bool,
}

impl Lines {
    fn read(pipe: impl Read + Send + 'static) -> Lines {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut pipe = BufReader::new(pipe);
            let mut line = Vec::new();
            while matches!(pipe.read_until(b'\n', &mut line), Ok(n) if n > 0) {
                let text = String::from_utf8_lossy(&line);
                if tx
                    .send(text.trim_end_matches(['\n', '\r']).to_string())
                    .is_err()
                {
                    break;
                }
                line.clear();
            }
        });
        Lines {
            rx,
            seen: Vec::new(),
            cursor: 0,
            closed: false,
        }
    }

    /// Takes the lines that arrived, waiting for one until `deadline`; false
    /// once the pipe is closed and read to its end, or the deadline passed.
    fn take(&mut self, deadline: Instant) -> bool {
        match self
            .rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
        {
            Ok(line) => self.seen.push(line),
            Err(RecvTimeoutError::Timeout) => return false,
            Err(RecvTimeoutError::Disconnected) => {
                self.closed = true;
                return false;
            }
        }
        self.seen.extend(self.rx.try_iter());
        true
    }

    /// The first line from the cursor on that matches `matches`, waiting for
    /// it until `deadline`.
    fn wait_for(
        &mut self,
        deadline: Instant,
        mut matches: impl FnMut(&str) -> bool,
    ) -> Option<String> {
        loop {
            if let Some(k) = (self.cursor..self.seen.len()).find(|&k| matches(&self.seen[k])) {
                self.cursor = k + 1;
                return Some(self.seen[k].clone());
            }
            self.cursor = self.seen.len();
            if !self.take(deadline) {
                return None;
            }
        }
    }

    /// Reads to the end of the pipe (until `deadline`); false if it is still open.
    fn finish(&mut self, deadline: Instant) -> bool {
        while !self.closed && self.take(deadline) {}
        self.closed
    }

    fn text(&mut self) -> String {
        self.seen.extend(self.rx.try_iter());
        self.seen.iter().map(|line| format!("{line}\n")).collect()
    }
}

/// A child process of a test with a name for messages.
pub struct Proc {
    name: String,
    child: Child,
    stdout: Option<Lines>,
    stderr: Lines,
}

impl Proc {
    /// Starts `command` as `name`, with no stdin and its stdout and stderr read.
    pub fn start(name: &str, command: &mut Command) -> Proc {
        Self::start_with_stdout(name, command, Stdio::piped())
    }

    /// Starts `command` as `name` with its stdout to `stdout` (read if piped).
    pub fn start_with_stdout(name: &str, command: &mut Command, stdout: Stdio) -> Proc {
        let mut child = command
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name} ({command:?}): {e}"));
        Proc {
            name: name.to_string(),
            stdout: child.stdout.take().map(Lines::read),
            stderr: Lines::read(child.stderr.take().unwrap()),
            child,
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` to the process.
    pub fn signal(&self, signal: Signal) {
        send_signal(self.pid(), signal);
    }

    /// Whether the process has not exited yet.
    pub fn running(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// Waits up to `limit` for the process to exit; `None` if it still runs.
    pub fn wait_timeout(&mut self, limit: Duration) -> Option<ExitStatus> {
        self.child.wait_timeout(limit).unwrap()
    }

    /// Waits up to `limit` for the process to exit and for its pipes to close;
    /// `None` if it still runs.
    pub fn output(&mut self, limit: Duration) -> Option<Output> {
        let status = self.wait_timeout(limit)?;
        let deadline = Instant::now() + PIPE_CLOSE;
        let closed = self.stderr.finish(deadline)
            && self.stdout.as_mut().is_none_or(|out| out.finish(deadline));
        assert!(
            closed,
            "{} exited ({status}) but its pipes are still open after {PIPE_CLOSE:?}",
            self.name
        );
        let stdout = self.stdout.as_mut().map(Lines::text).unwrap_or_default();
        Some(Output {
            status,
            stdout: stdout.into_bytes(),
            stderr: self.stderr().into_bytes(),
        })
    }

    /// `output`, panicking (with its stderr) if the process still runs.
    pub fn wait(&mut self, limit: Duration) -> Output {
        self.output(limit).unwrap_or_else(|| {
            let log = self.stderr();
            panic!("{} still running after {limit:?}:\n{log}", self.name)
        })
    }

    /// Everything an exited process wrote to stderr, read to the end of the
    /// pipe (or for [`PIPE_CLOSE`], if a child of it holds the pipe).
    fn last_stderr(&mut self) -> String {
        self.stderr.finish(Instant::now() + PIPE_CLOSE);
        self.stderr()
    }

    /// Everything the process wrote to stderr so far.
    pub fn stderr(&mut self) -> String {
        self.stderr.text()
    }

    /// The next line of stderr that matches `matches` (from the start, then
    /// after the line found last), waiting up to `limit` for it; panics, with
    /// its stderr, if none comes or the process exits without it.
    pub fn wait_line(&mut self, limit: Duration, matches: impl FnMut(&str) -> bool) -> String {
        self.wait_for_line(false, limit, matches)
    }

    /// The next line of stdout that matches `matches`, as `wait_line`.
    pub fn wait_stdout_line(
        &mut self,
        limit: Duration,
        matches: impl FnMut(&str) -> bool,
    ) -> String {
        assert!(
            self.stdout.is_some(),
            "the stdout of {} is not read",
            self.name
        );
        self.wait_for_line(true, limit, matches)
    }

    /// Polls `ready` every 5 ms for up to `limit` while the process runs;
    /// panics, with its stderr, as soon as it exits first, or after `limit`.
    pub fn wait_until(
        &mut self,
        limit: Duration,
        what: &str,
        mut ready: impl FnMut(&mut Proc) -> bool,
    ) {
        let deadline = Instant::now() + limit;
        while !ready(self) {
            if let Some(status) = self.child.try_wait().unwrap() {
                // It may have made it true just before it exited.
                if ready(self) {
                    return;
                }
                let log = self.last_stderr();
                panic!(
                    "{} exited ({status}) before {what}; stderr:\n{log}",
                    self.name
                );
            }
            if Instant::now() > deadline {
                let log = self.stderr();
                panic!("{}: not {what} after {limit:?}; stderr:\n{log}", self.name);
            }
            std::thread::sleep(POLL);
        }
    }

    /// The next line of stdout (or stderr) that matches `matches`, waiting up
    /// to `limit` while the process runs.
    fn wait_for_line(
        &mut self,
        stdout: bool,
        limit: Duration,
        mut matches: impl FnMut(&str) -> bool,
    ) -> String {
        let deadline = Instant::now() + limit;
        loop {
            let exited = self.child.try_wait().unwrap().is_some();
            let lines = match stdout {
                true => self.stdout.as_mut().unwrap(),
                false => &mut self.stderr,
            };
            // After the exit, what is still in the pipe (until it closes).
            let until = match exited {
                true => Instant::now() + PIPE_CLOSE,
                false => (Instant::now() + POLL).min(deadline),
            };
            if let Some(line) = lines.wait_for(until, &mut matches) {
                return line;
            }
            let ended = exited || lines.closed;
            if ended || Instant::now() >= deadline {
                self.no_line(limit, ended);
            }
        }
    }

    /// Panics with the process's stderr and state: `ended` if it exited or
    /// closed the pipe, else it ran for `limit` without the line.
    fn no_line(&mut self, limit: Duration, ended: bool) -> ! {
        let status = match ended {
            true => self.child.wait_timeout(PIPE_CLOSE).unwrap(),
            false => None,
        };
        let (state, log) = match status {
            Some(status) => (
                format!("exited ({status}) without the line"),
                self.last_stderr(),
            ),
            None => (format!("no such line after {limit:?}"), self.stderr()),
        };
        panic!("{}: {state}; stderr:\n{log}", self.name)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.child.kill().ok();
        if !matches!(self.child.wait_timeout(PIPE_CLOSE), Ok(Some(_))) {
            eprintln!("warning: {} not reaped after SIGKILL", self.name);
        }
    }
}

/// Sends `signal` to process `pid` (one the test started, or a child of it).
pub fn send_signal(pid: u32, signal: Signal) {
    let target = Pid::from_raw(pid.try_into().unwrap());
    kill(target, signal).unwrap_or_else(|e| panic!("cannot send {signal} to {pid}: {e}"));
}

/// The fields of /proc/PID/stat after the command name: state, ppid, ...
fn stat(pid: u32) -> Option<Vec<String>> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = &text[text.rfind(')')? + 1..];
    Some(after.split_whitespace().map(str::to_string).collect())
}

/// A process that has ended (gone, or a zombie nobody reaped yet).
pub fn gone(pid: u32) -> bool {
    stat(pid).is_none_or(|fields| fields[0] == "Z" || fields[0] == "X")
}

/// The live children of `parent`, with their command lines.
pub fn children_of(parent: u32) -> Vec<(u32, String)> {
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
