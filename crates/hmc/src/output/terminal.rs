//! What the processes and tools write to the terminal: lines on standard
//! output that fail instead of panicking, and progress bars on stderr.

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar on stderr for `total` items; it draws nothing when stderr is
/// not a terminal.
pub fn progress_bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// Standard output was closed by its reader (`hmc ... | head -1`): the
/// command ends quietly with the code of a process killed by SIGPIPE.
#[derive(Debug, Clone, Copy)]
pub struct ClosedPipe;

impl std::fmt::Display for ClosedPipe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("standard output was closed")
    }
}

impl std::error::Error for ClosedPipe {}

/// Writes one line to standard output; a closed pipe is [`ClosedPipe`], any
/// other failure (a full disk) an error that names standard output. Use it
/// through [`crate::outln!`]: `println!` panics on both.
pub fn out(line: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    let written = stdout
        .write_fmt(line)
        .and_then(|()| stdout.write_all(b"\n"))
        .and_then(|()| stdout.flush());
    match written {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(ClosedPipe.into()),
        Err(e) => Err(anyhow::Error::new(e).context("cannot write to standard output")),
    }
}

/// `println!` that returns an error instead of panicking (see [`out`]).
#[macro_export]
macro_rules! outln {
    () => {
        $crate::output::terminal::out(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::output::terminal::out(format_args!($($arg)*))
    };
}

/// One line of a study's safety record: its trips, and each margin's largest
/// value over both agents beside its limit.
pub fn safety_line(tripped: usize, margins: Option<&hmc_safety::Margins>) -> String {
    let Some(m) = margins else {
        return format!("safety: {tripped} tripped, no trial finished");
    };
    let most = |seen: [f64; 2]| seen[0].max(seen[1]);
    format!(
        "safety: {tripped} tripped{}; largest |F| {:.2} N (limit {}), correction step {:.3} mm \
         (limit {}), stale run {} ticks (limit {}), missed deadlines in a row {} (limit {})",
        if tripped > 0 { " (!)" } else { "" },
        most(m.max_force_n.seen),
        m.max_force_n.limit,
        most(m.max_dx_step_mm.seen),
        m.max_dx_step_mm.limit,
        m.stale_ticks.seen[0].max(m.stale_ticks.seen[1]),
        m.stale_ticks.limit,
        m.max_missed_deadlines.seen[0].max(m.max_missed_deadlines.seen[1]),
        m.max_missed_deadlines.limit,
    )
}
