//! `hmc router`: the router's flags.

use clap::Args;
use hmc::cli::zenoh::LinkArgs;
use hmc::cli::ConfigArgs;
use hmc::tools::router::RouterSettings;

/// Arguments of `hmc router`.
#[derive(Debug, Args)]
pub struct RouterArgs {
    /// Where the router listens [default: the configuration file's, else Zenoh's
    /// `tcp/[::]:7447`], which other routers it connects to, scouting (clients
    /// need `-e` with this router's endpoint without multicast) and any key.
    #[command(flatten)]
    pub links: LinkArgs,
    /// A Zenoh configuration (FILE.json5), e.g. `launch/zenoh/router.json5`; flags win over it.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Stop after this many seconds [default: run until Ctrl-C or SIGTERM].
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
}

impl RouterArgs {
    /// The settings asked for.
    pub fn settings(&self) -> RouterSettings {
        RouterSettings {
            links: self.links.links(),
            config: self.config.sources(),
            duration: self.duration,
        }
    }
}
