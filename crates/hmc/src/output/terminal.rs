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
