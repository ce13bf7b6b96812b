//! Command-line arguments and terminal output shared by every binary.

use anyhow::{bail, Context};
use clap::Args;
use hmc_config::Config;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

/// Where the configuration comes from: the built-in paper defaults, a project
/// TOML file, and `--set` overrides on top. `--config` also takes a Zenoh
/// configuration (`.json5` or `.json`), as zenoh's own tools do; the extension
/// tells which is which, and both may be given.
#[derive(Debug, Clone, Default, Args)]
pub struct ConfigArgs {
    /// Project configuration (FILE.toml) and/or Zenoh configuration (FILE.json5); repeatable.
    #[arg(short, long, value_name = "FILE")]
    pub config: Vec<PathBuf>,
    /// Override one project key, e.g. `--set plant.object.mass_kg=0.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// What kind of configuration file a path names, by its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FileKind {
    Project,
    Zenoh,
}

fn kind_of(path: &Path) -> anyhow::Result<FileKind> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => Ok(FileKind::Project),
        Some("json5" | "json") => Ok(FileKind::Zenoh),
        _ => bail!(
            "--config {}: expected a project configuration (.toml) or a Zenoh configuration (.json5 or .json)",
            path.display()
        ),
    }
}

impl ConfigArgs {
    fn only(&self, kind: FileKind) -> anyhow::Result<Option<&Path>> {
        let mut found = None;
        for path in &self.config {
            if kind_of(path)? == kind {
                if found.is_some() {
                    bail!(
                        "--config given twice for the same kind of file ({})",
                        path.display()
                    );
                }
                found = Some(path.as_path());
            }
        }
        Ok(found)
    }

    /// The project configuration file, if one was given.
    pub fn project_file(&self) -> anyhow::Result<Option<&Path>> {
        self.only(FileKind::Project)
    }

    /// The Zenoh configuration file, if one was given.
    pub fn zenoh_file(&self) -> anyhow::Result<Option<&Path>> {
        self.only(FileKind::Zenoh)
    }

    /// Loads and validates the project configuration (paper defaults without a file).
    pub fn load(&self) -> anyhow::Result<Config> {
        Config::load(self.project_file()?, &self.overrides).context("invalid configuration")
    }

    /// The project configuration if a file or an override was given, else `None`.
    pub fn project_config_if_given(&self) -> anyhow::Result<Option<Config>> {
        if self.project_file()?.is_none() && self.overrides.is_empty() {
            return Ok(None);
        }
        self.load().map(Some)
    }

    /// Refuses a Zenoh configuration where none is used.
    pub fn refuse_zenoh_file(&self, command: &str) -> anyhow::Result<()> {
        if let Some(path) = self.zenoh_file()? {
            bail!(
                "{command} runs in one process and uses no Zenoh configuration ({})",
                path.display()
            );
        }
        Ok(())
    }
}

/// Logs through `tracing` to stderr, coloured only on a terminal; `RUST_LOG`
/// filters (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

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

/// The exit code after [`ClosedPipe`] (128 + SIGPIPE, as a shell reports it).
const CLOSED_PIPE_EXIT: u8 = 141;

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

/// `println!` that returns an error instead of panicking (see [`cli::out`](crate::cli::out)).
#[macro_export]
macro_rules! outln {
    () => {
        $crate::cli::out(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::cli::out(format_args!($($arg)*))
    };
}

/// The exit code of a binary's `main`: prints the error chain on failure (to
/// stderr, if it can: a closed stderr is no reason to panic).
pub fn exit_with(result: anyhow::Result<()>) -> std::process::ExitCode {
    use std::io::Write;
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) if error.chain().any(|e| e.is::<ClosedPipe>()) => {
            std::process::ExitCode::from(CLOSED_PIPE_EXIT)
        }
        // A failure after a stop signal (a child that stopped on it, say) is
        // the signal's doing.
        Err(error) => {
            match crate::process::lifecycle::interrupt_of(&error)
                .or_else(crate::process::lifecycle::interrupted)
            {
                Some(interrupt) => {
                    let what = format!("{error:#}");
                    if what == interrupt.to_string() {
                        writeln!(std::io::stderr(), "{interrupt}").ok();
                    } else {
                        writeln!(std::io::stderr(), "{interrupt}: {what}").ok();
                    }
                    std::process::ExitCode::from(interrupt.exit_code())
                }
                None => {
                    writeln!(std::io::stderr(), "error: {error:#}").ok();
                    std::process::ExitCode::FAILURE
                }
            }
        }
    }
}

/// A positive, finite number of seconds (a command-line value).
pub fn seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s < 1e9 => Ok(s),
        Ok(_) => Err(format!("{text}: expected a positive number of seconds")),
        Err(e) => Err(format!("{text}: {e}")),
    }
}
