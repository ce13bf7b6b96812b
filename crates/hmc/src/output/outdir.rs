//! One writer per output directory: `DIR/.hmc.lock` holds the writer's pid and
//! an exclusive `flock(2)` on it. The kernel drops the lock when its holder
//! dies, however it dies, so a lock left by a dead process is simply taken
//! over; a live holder is named in the error. The lock file itself stays (to
//! remove it would let a waiting opener lock an unlinked file beside a new one).

use anyhow::{bail, Context};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// Name of the lock file in an output directory.
pub const LOCK_FILE: &str = ".hmc.lock";

/// The names of the files of one recorded run (each with a `.partial` form
/// while the run goes on); [`RUN_FILES`] lists them all.
pub mod run_file {
    /// Every message of the run (MCAP).
    pub const MCAP: &str = "run.mcap";
    /// One row per tick.
    pub const TICKS: &str = "ticks.csv";
    /// The trial's figures, as `hmc simulate --json` prints them.
    pub const SUMMARY: &str = "summary.json";
    /// The real-time figures (real-time runs).
    pub const REALTIME: &str = "realtime.json";
    /// Every process's refusals by cause.
    pub const REFUSALS: &str = "refusals.json";
    /// The plant's report of the finished run (ticks, tick-loop wall time,
    /// end-stop steps, real-time figures, refusals), written by the supervisor:
    /// `hmc bench-net` reads its wall time from there.
    pub const DONE: &str = "done.json";
    /// Whether the safety layer tripped, how, and the margins it saw.
    pub const SAFETY: &str = "safety.json";
}

/// The files of one recorded run.
pub const RUN_FILES: [&str; 7] = [
    run_file::MCAP,
    run_file::TICKS,
    run_file::SUMMARY,
    run_file::REALTIME,
    run_file::REFUSALS,
    run_file::DONE,
    run_file::SAFETY,
];

/// The lock of an output directory, held until dropped. A lock held by this
/// process or by its parent (`hmc launch` for the supervisor it started) is
/// shared, not taken again.
#[derive(Debug)]
pub struct OutputLock {
    /// The open, locked file (`None` when the lock is shared with the holder).
    _file: Option<File>,
}

fn pid_in(file: &mut File) -> Option<u32> {
    let mut text = String::new();
    file.rewind().ok()?;
    file.read_to_string(&mut text).ok()?;
    text.trim().parse().ok()
}

impl OutputLock {
    /// Locks `dir` (created if needed) for this process; refuses at once if a
    /// live process other than this one or its parent holds it.
    pub fn acquire(dir: &Path) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create output directory {}", dir.display()))?;
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot open lock file {}", path.display()))?;
        // SAFETY: flock(2) on a descriptor this function owns.
        let locked = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0;
        if !locked {
            let error = std::io::Error::last_os_error();
            if error.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(error).with_context(|| format!("cannot lock {}", path.display()));
            }
            return match pid_in(&mut file) {
                Some(pid) if pid == std::process::id() || Some(pid) == parent_pid() => {
                    Ok(Self { _file: None })
                }
                Some(pid) => bail!(
                    "output directory {} is in use by another run (pid {pid}, lock {}): wait for it to end or choose another --out",
                    dir.display(),
                    path.display()
                ),
                None => bail!(
                    "output directory {} is in use by another run (lock {}, no pid in it yet)",
                    dir.display(),
                    path.display()
                ),
            };
        }
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| writeln!(file, "{}", std::process::id()))
            .and_then(|()| file.flush())
            .with_context(|| format!("cannot write lock file {}", path.display()))?;
        Ok(Self { _file: Some(file) })
    }
}

fn parent_pid() -> Option<u32> {
    // SAFETY: getppid(2) cannot fail.
    u32::try_from(unsafe { libc::getppid() }).ok()
}

/// `path` with `.partial` appended to its file name.
pub fn partial(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

/// Removes the files an earlier run left in `dir` ([`RUN_FILES`] and their
/// `.partial` forms), so that a run never mixes its files with another's.
pub fn clear_run_files(dir: &Path) -> anyhow::Result<()> {
    for name in RUN_FILES {
        for path in [dir.join(name), partial(&dir.join(name))] {
            match std::fs::remove_file(&path) {
                Ok(()) => tracing::info!(file = %path.display(), "removed the previous run's file"),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    return Err(e).with_context(|| format!("cannot remove {}", path.display()))
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hmc-outdir-{}-{name}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        dir
    }

    #[test]
    fn a_stale_lock_is_taken_over_and_holds_our_pid() {
        let dir = scratch("stale");
        std::fs::create_dir_all(&dir).unwrap();
        // A pid that no process has: the file is there, but nobody holds its flock.
        std::fs::write(dir.join(LOCK_FILE), "4194304999\n").unwrap();
        let lock = OutputLock::acquire(&dir).unwrap();
        assert!(lock._file.is_some());
        let text = std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn old_run_files_are_cleared_and_others_kept() {
        let dir = scratch("clear");
        std::fs::create_dir_all(&dir).unwrap();
        for name in [
            "summary.json",
            "run.mcap.partial",
            "ticks.csv",
            "done.json",
            "notes.txt",
        ] {
            std::fs::write(dir.join(name), "old").unwrap();
        }
        clear_run_files(&dir).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["notes.txt"]);
        std::fs::remove_dir_all(&dir).ok();
    }
}
