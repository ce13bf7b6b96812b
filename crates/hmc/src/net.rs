//! Zenoh wiring shared by every process: the usual Zenoh command-line flags,
//! opening a session, typed publishers and decoding of samples.

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use hmc_protocol::{DecodeError, Keys, Message, DEFAULT_NAMESPACE};
use std::path::Path;
use std::time::{Duration, Instant};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ZenohMode {
    /// Connect to other peers directly.
    Peer,
    /// Connect through a router (`zenohd`).
    Client,
}

/// The Zenoh flags of zenoh's own examples (the configuration file comes with
/// `--config FILE.json5`, see [`crate::cli::ConfigArgs`]), plus the namespace.
#[derive(Debug, Clone, Default, Args)]
pub struct ZenohArgs {
    /// Zenoh session mode [default: peer, or the Zenoh configuration file's].
    #[arg(short, long, value_enum)]
    pub mode: Option<ZenohMode>,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(short = 'e', long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(short, long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Disable multicast scouting (set endpoints instead).
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// Any Zenoh configuration key, e.g. `--cfg transport/unicast/lowlatency:true` (repeatable).
    #[arg(long = "cfg", value_name = "KEY:VALUE")]
    pub cfg: Vec<String>,
    /// Key-expression namespace of this system.
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
    pub namespace: String,
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialize")
}

impl ZenohArgs {
    /// The key expressions of this system.
    pub fn keys(&self) -> Keys {
        Keys::new(&self.namespace)
    }

    /// The Zenoh configuration: the file (if any), then the flags on top.
    pub fn zenoh_config(&self, file: Option<&Path>) -> anyhow::Result<zenoh::Config> {
        let mut config = match file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                anyhow::anyhow!("invalid Zenoh configuration {}: {e}", path.display())
            })?,
            None => zenoh::Config::default(),
        };
        let mut insert = |key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| anyhow::anyhow!("invalid Zenoh setting {key} = {value}: {e}"))
        };
        if let Some(mode) = self.mode {
            let mode = match mode {
                ZenohMode::Peer => "\"peer\"",
                ZenohMode::Client => "\"client\"",
            };
            insert("mode", mode.to_string())?;
        }
        if !self.connect.is_empty() {
            insert("connect/endpoints", json_list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            insert("listen/endpoints", json_list(&self.listen))?;
        }
        if self.no_multicast_scouting {
            insert("scouting/multicast/enabled", "false".to_string())?;
        }
        for item in &self.cfg {
            let Some((key, value)) = item.split_once(':') else {
                bail!("--cfg {item}: expected KEY:VALUE, e.g. scouting/multicast/enabled:false");
            };
            insert(key, value.to_string())?;
        }
        Ok(config)
    }

    /// Opens the session.
    pub fn open(&self, file: Option<&Path>) -> anyhow::Result<Session> {
        let config = self.zenoh_config(file)?;
        zenoh::open(config)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))
    }
}

/// A publisher of message type `M` on `key`: reliable delivery (blocking on
/// congestion, so that no sample is dropped), express (no batching), real-time
/// priority, and an encoding that names the message type.
pub fn declare_publisher<M: Message>(
    session: &Session,
    key: String,
) -> anyhow::Result<Publisher<'static>> {
    session
        .declare_publisher(key.clone())
        .encoding(M::encoding())
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot declare publisher on {key}: {e}"))
}

/// Publishes `message`.
pub fn put<M: Message>(publisher: &Publisher<'_>, message: &M) -> anyhow::Result<()> {
    publisher
        .put(message.encode())
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e}", publisher.key_expr()))
}

/// Decodes a sample's payload as `M`.
pub fn decode<M: Message>(sample: &Sample) -> Result<M, DecodeError> {
    M::decode(&sample.payload().to_bytes())
}

/// Waits until `publisher` has at least one matching subscriber, so that the
/// first publications are not lost before routes exist.
pub fn wait_matching(publisher: &Publisher<'_>, timeout: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        let matching = publisher
            .matching_status()
            .wait()
            .map_err(|e| anyhow::anyhow!("matching status of {}: {e}", publisher.key_expr()))?
            .matching();
        if matching {
            return Ok(());
        }
        if Instant::now() >= deadline {
            bail!(
                "no subscriber for {} after {:.1} s: is the process that reads it running and connected?",
                publisher.key_expr(),
                timeout.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Declares the liveliness token of a process.
pub fn declare_alive(
    session: &Session,
    key: String,
) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(key.clone())
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot declare liveliness token {key}: {e}"))
        .context("liveliness")
}
