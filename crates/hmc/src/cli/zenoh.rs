//! The usual Zenoh flags, as zenoh's own examples take them.

use crate::link::{Links, SessionSettings, ZenohMode, ZenohSettings};
use clap::builder::PossibleValue;
use clap::{Args, ValueEnum};
use hmc_protocol::{Wire, DEFAULT_NAMESPACE};

/// `--mode`, with each value's help.
impl ValueEnum for ZenohMode {
    fn value_variants<'a>() -> &'a [Self] {
        &[ZenohMode::Peer, ZenohMode::Client]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let help = match self {
            ZenohMode::Peer => "Connect to other peers directly",
            ZenohMode::Client => "Connect through a router (`zenohd`)",
        };
        Some(PossibleValue::new(self.name()).help(help))
    }
}

/// The links of a Zenoh session: where to connect, where to listen, scouting,
/// and any configuration key. The router takes these alone; every other
/// process takes them within [`ZenohArgs`].
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct LinkArgs {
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
}

impl LinkArgs {
    /// The links asked for.
    pub fn links(&self) -> Links {
        Links {
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            no_multicast_scouting: self.no_multicast_scouting,
            cfg: self.cfg.clone(),
        }
    }
}

/// The Zenoh flags of every hmc process but the router: the session mode, its
/// links and the namespace of the system (the configuration file comes with
/// `--config FILE.json5`, see [`super::ConfigArgs`]). The tools that only
/// read (echo, topics, view) take these alone.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct SessionArgs {
    /// Zenoh session mode [default: peer, or the Zenoh configuration file's].
    #[arg(short, long, value_enum)]
    pub mode: Option<ZenohMode>,
    #[command(flatten)]
    pub links: LinkArgs,
    /// Key-expression namespace of this system.
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
    pub namespace: String,
}

impl SessionArgs {
    /// The session asked for.
    pub fn settings(&self) -> SessionSettings {
        SessionSettings {
            mode: self.mode,
            links: self.links.links(),
            namespace: self.namespace.clone(),
        }
    }
}

/// [`SessionArgs`] and the wire of a process that publishes.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct ZenohArgs {
    #[command(flatten)]
    pub session: SessionArgs,
    /// Encoding of what this process publishes: postcard or json (every
    /// process reads both, by the encoding each sample names).
    #[arg(long, default_value_t = Wire::Postcard, value_name = "postcard|json")]
    pub wire: Wire,
}

impl ZenohArgs {
    /// The session and wire asked for.
    pub fn settings(&self) -> ZenohSettings {
        ZenohSettings {
            session: self.session.settings(),
            wire: self.wire,
        }
    }
}
