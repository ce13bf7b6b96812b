//! The command line: the flags every binary shares (the configuration's, the
//! Zenoh session's, the processes'), each turned into the plain settings the
//! runtime takes; logging, and the exit code of a failure.

pub mod processes;
pub mod run_args;
pub mod tools;
pub mod zenoh;

use crate::output::terminal::ClosedPipe;
use crate::settings::ConfigSources;
use clap::Args;
use hmc_config::Config;
use std::path::PathBuf;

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

impl ConfigArgs {
    /// Where the configuration comes from, as the processes take it.
    pub fn sources(&self) -> ConfigSources {
        ConfigSources {
            files: self.config.clone(),
            overrides: self.overrides.clone(),
        }
    }

    /// Loads and validates the project configuration (paper defaults without a file).
    pub fn load(&self) -> anyhow::Result<Config> {
        self.sources().load()
    }

    /// Refuses a Zenoh configuration where none is used.
    pub fn refuse_zenoh_file(&self, command: &str) -> anyhow::Result<()> {
        self.sources().refuse_zenoh_file(command)
    }
}

/// Logs through `tracing`, filtered by `RUST_LOG` (default `info`): to stderr,
/// coloured only on a terminal; or, when [`LOG_FILE_VAR`](crate::process::children::LOG_FILE_VAR) names a file, to that
/// file, with only warnings and errors on stderr unless `RUST_LOG` is set.
pub fn init_logging() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::{fmt, EnvFilter, Layer};
    // Zenoh's Unix-socket link warns of every failed attempt to reach a socket
    // not (or no longer) there, which Zenoh retries; the session reports what
    // matters. Its errors still show.
    const QUIET: &str = "zenoh_link_unixsock_stream=error";
    let asked = || EnvFilter::try_from_default_env().ok();
    let filter = || asked().unwrap_or_else(|| EnvFilter::new(format!("info,{QUIET}")));
    let path = std::env::var_os(crate::process::children::LOG_FILE_VAR);
    let (file, failed) = match path.as_ref().map(std::fs::File::create) {
        Some(Ok(file)) => (Some(file), None),
        Some(Err(error)) => (None, Some(error)),
        None => (None, None),
    };
    let shown = match file {
        Some(_) => asked().unwrap_or_else(|| EnvFilter::new(format!("warn,{QUIET}"))),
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

/// The exit code of a process whose run the safety layer stopped.
pub const SAFETY_STOP_EXIT: u8 = 3;

/// A run ended by the safety layer's latched stop: the error carries its line
/// (`safety stop at tick K (t = T s): CAUSE (agent I, value V, limit L)`), and
/// the process exits with [`SAFETY_STOP_EXIT`].
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SafetyStop(pub String);

impl SafetyStop {
    /// The stop of a run whose safety record says it tripped.
    pub fn of(safety: &hmc_safety::SafetyReport) -> anyhow::Result<()> {
        match safety.trip() {
            Some(trip) => Err(SafetyStop(trip.to_string()).into()),
            None => Ok(()),
        }
    }
}

/// The exit code after [`ClosedPipe`] (128 + SIGPIPE, as a shell reports it).
const CLOSED_PIPE_EXIT: u8 = 141;

/// The exit code of a binary's `main`: prints the error chain on failure (to
/// stderr, if it can: a closed stderr is no reason to panic).
pub fn exit_with(result: anyhow::Result<()>) -> std::process::ExitCode {
    use std::io::Write;
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) if error.chain().any(|e| e.is::<ClosedPipe>()) => {
            std::process::ExitCode::from(CLOSED_PIPE_EXIT)
        }
        Err(error) if error.chain().any(|e| e.is::<SafetyStop>()) => {
            writeln!(std::io::stderr(), "{error:#}").ok();
            std::process::ExitCode::from(SAFETY_STOP_EXIT)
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
    use super::processes::{RtArgs, TrialArgs};
    use super::zenoh::ZenohArgs;
    use super::*;
    use crate::link::{Links, SessionSettings, ZenohMode, ZenohSettings};
    use crate::node::supervisor::TrialSettings;
    use crate::process::children::command_line;
    use crate::process::rt::RtSettings;
    use crate::settings::{ConfigSources, Learning, Schedule};
    use clap::Parser;

    /// Every flag struct whose settings a process hands on to its children.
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

    /// The settings a child is started with.
    #[derive(Debug, PartialEq)]
    struct Settings {
        zenoh: ZenohSettings,
        config: ConfigSources,
        schedule: Schedule,
        trial: TrialSettings,
        rt: RtSettings,
    }

    impl Child {
        fn settings(&self) -> Settings {
            Settings {
                zenoh: self.zenoh.settings(),
                config: self.config.sources(),
                schedule: self.trial.schedule.schedule(),
                trial: self.trial.settings(),
                rt: self.rt.settings(),
            }
        }
    }

    fn round_trip(settings: &Settings) {
        let Settings {
            zenoh,
            config,
            schedule,
            trial,
            rt,
        } = settings;
        let words = command_line(&[], &[zenoh, config, schedule, trial, rt]);
        let parsed = Child::try_parse_from(std::iter::once("child".to_string()).chain(words))
            .unwrap_or_else(|e| panic!("the children's words do not parse: {e}"));
        assert_eq!(&parsed.settings(), settings);
    }

    #[test]
    fn every_setting_survives_the_command_line_of_a_child() {
        // Struct literals, not `..Default::default()`: a new field must be set
        // here, and then fails this test unless its `to_args` passes it on.
        let zenoh = ZenohSettings {
            session: SessionSettings {
                mode: Some(ZenohMode::Client),
                links: Links {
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
        let config = ConfigSources {
            files: vec!["my dir/setup.toml".into(), "zenoh.json5".into()],
            overrides: vec!["agent.hidden_units=6".into(), "trial.seed=3".into()],
        };
        let schedule = Schedule {
            learning: Some(Learning::Frozen),
            duration: Some(12.25),
            seed: Some(u64::MAX),
        };
        let trial = TrialSettings {
            clock: hmc_protocol::Clock::Realtime,
            tick_timeout_ms: 17,
            wait_timeout: 3.5,
            out: "results/a run".into(),
        };
        let rt = RtSettings {
            rt_priority: Some(50),
            lock_memory: true,
        };
        round_trip(&Settings {
            zenoh,
            config,
            schedule,
            trial,
            rt,
        });
        for learning in Learning::ALL {
            let schedule = Schedule {
                learning: Some(learning),
                ..Schedule::default()
            };
            let words = command_line(&[], &[&schedule]);
            let parsed =
                Child::try_parse_from(std::iter::once("child".to_string()).chain(words)).unwrap();
            assert_eq!(parsed.trial.schedule.schedule(), schedule);
        }
    }

    #[test]
    fn defaults_survive_the_command_line_of_a_child() {
        let defaults = Child::try_parse_from(["child"]).unwrap().settings();
        round_trip(&defaults);
        assert_eq!(defaults.zenoh, ZenohSettings::default());
        assert_eq!(defaults.trial, TrialSettings::default());
        assert_eq!(defaults.rt, RtSettings::default());
        assert_eq!(defaults.schedule, Schedule::default());
    }
}
