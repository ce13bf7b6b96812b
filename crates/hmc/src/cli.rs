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
#[derive(Debug, Clone, Default, PartialEq, Args)]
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

    /// The Zenoh configuration file; refuses a project configuration, which
    /// `command` takes from elsewhere (the router, a worker).
    pub fn zenoh_file_only(&self, command: &str) -> anyhow::Result<Option<&Path>> {
        if let Some(path) = self.project_file()? {
            bail!(
                "{command} reads no project configuration ({}); --config takes a Zenoh configuration (.json5)",
                path.display()
            );
        }
        if !self.overrides.is_empty() {
            bail!("{command} reads no project configuration: --set has nothing to set");
        }
        self.zenoh_file()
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

impl ToArgs for ConfigArgs {
    fn to_args(&self) -> Vec<String> {
        let files = self
            .config
            .iter()
            .map(|f| format!("--config={}", f.display()));
        let sets = self.overrides.iter().map(|item| format!("--set={item}"));
        files.chain(sets).collect()
    }
}

/// Flags that a process hands on to the processes it starts: each argument
/// struct gives its values back as command-line words that parse to the same
/// values (see the round-trip test), so a new flag cannot be dropped silently.
pub trait ToArgs {
    /// The values as `--flag=value` words.
    fn to_args(&self) -> Vec<String>;
}

/// The command line of a child: `first` (a subcommand, an `--id`), then the
/// words of every part.
pub fn command_line(first: &[&str], parts: &[&dyn ToArgs]) -> Vec<String> {
    let first = first.iter().map(|w| w.to_string());
    first
        .chain(parts.iter().flat_map(|p| p.to_args()))
        .collect()
}

/// The environment variable that sends a process's log to a file: `hmc launch`
/// sets it for each process it starts (`OUT/plant.log`, ...).
pub const LOG_FILE_VAR: &str = "HMC_LOG_FILE";

/// Logs through `tracing`, filtered by `RUST_LOG` (default `info`): to stderr,
/// coloured only on a terminal; or, when [`LOG_FILE_VAR`] names a file, to that
/// file, with only warnings and errors on stderr unless `RUST_LOG` is set.
pub fn init_logging() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::{fmt, EnvFilter, Layer};
    let asked = || EnvFilter::try_from_default_env().ok();
    let filter = || asked().unwrap_or_else(|| EnvFilter::new("info"));
    let path = std::env::var_os(LOG_FILE_VAR);
    let (file, failed) = match path.as_ref().map(std::fs::File::create) {
        Some(Ok(file)) => (Some(file), None),
        Some(Err(error)) => (None, Some(error)),
        None => (None, None),
    };
    let shown = match file {
        Some(_) => asked().unwrap_or_else(|| EnvFilter::new("warn")),
        None => filter(),
    };
    let to_file = file.map(|file| {
        fmt::layer()
            .with_writer(std::sync::Mutex::new(file))
            .with_ansi(false)
            .with_filter(filter())
    });
    let terminal = fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_filter(shown);
    tracing_subscriber::registry()
        .with(to_file)
        .with(terminal)
        .init();
    if let (Some(path), Some(error)) = (path, failed) {
        tracing::warn!(
            "cannot write the log to {}: {error}",
            path.to_string_lossy()
        );
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::net::{LinkArgs, SessionArgs, ZenohArgs, ZenohMode};
    use crate::node::supervisor::{ClockArg, TrialArgs};
    use crate::process::rt::RtArgs;
    use crate::run_args::{Learning, ScheduleArgs};
    use clap::Parser;

    /// Every argument struct that a process hands on to its children.
    #[derive(Debug, Parser)]
    struct Child {
        #[command(flatten)]
        zenoh: ZenohArgs,
        #[command(flatten)]
        config: ConfigArgs,
        #[command(flatten)]
        trial: TrialArgs,
        #[command(flatten)]
        rt: RtArgs,
    }

    fn round_trip(zenoh: &ZenohArgs, config: &ConfigArgs, trial: &TrialArgs, rt: &RtArgs) {
        let words = command_line(&[], &[zenoh, config, trial, rt]);
        let parsed = Child::try_parse_from(std::iter::once("child".to_string()).chain(words))
            .unwrap_or_else(|e| panic!("the children's words do not parse: {e}"));
        assert_eq!(&parsed.zenoh, zenoh);
        assert_eq!(&parsed.config, config);
        assert_eq!(&parsed.trial, trial);
        assert_eq!(&parsed.rt, rt);
    }

    #[test]
    fn every_flag_survives_the_command_line_of_a_child() {
        // Struct literals, not `..Default::default()`: a new field must be set
        // here, and then fails this test unless its `to_args` passes it on.
        let zenoh = ZenohArgs {
            session: SessionArgs {
                mode: Some(ZenohMode::Client),
                links: LinkArgs {
                    connect: vec!["tcp/10.0.0.1:7447".into(), "quic/[::1]:7448".into()],
                    listen: vec!["tcp/0.0.0.0:7449".into()],
                    no_multicast_scouting: true,
                    cfg: vec![
                        "transport/unicast/lowlatency:true".into(),
                        r#"connect/endpoints:["tcp/a:1", "tcp/b:2"]"#.into(),
                    ],
                },
                namespace: "lab/rig 2".into(),
            },
            wire: hmc_protocol::Wire::Json,
        };
        let config = ConfigArgs {
            config: vec!["my dir/setup.toml".into(), "zenoh.json5".into()],
            overrides: vec!["agent.hidden_units=6".into(), "trial.seed=3".into()],
        };
        let trial = TrialArgs {
            schedule: ScheduleArgs {
                learning: Some(Learning::Frozen),
                duration: Some(12.25),
                seed: Some(u64::MAX),
            },
            clock: ClockArg::Realtime,
            tick_timeout_ms: 17,
            wait_timeout: 3.5,
            out: "results/a run".into(),
            json: true,
        };
        let rt = RtArgs {
            rt_priority: Some(50),
            lock_memory: true,
        };
        round_trip(&zenoh, &config, &trial, &rt);
    }

    #[test]
    fn defaults_survive_the_command_line_of_a_child() {
        let defaults = Child::try_parse_from(["child"]).unwrap();
        round_trip(
            &defaults.zenoh,
            &defaults.config,
            &defaults.trial,
            &defaults.rt,
        );
        assert_eq!(defaults.zenoh, ZenohArgs::default());
        assert_eq!(defaults.trial, TrialArgs::default());
        assert_eq!(defaults.rt, RtArgs::default());
    }
}
