//! What `hmc bench-net` is asked to measure: the option sets and the counts.

use hmc_protocol::{AgentId, Wire};

/// What `hmc bench-net` measures (or, with `replier`, which replier this process is).
#[derive(Debug, PartialEq)]
pub struct BenchNetSettings {
    /// Measured ticks of each measurement (the lockstep trial lasts this many control ticks).
    pub ticks: u64,
    /// Unmeasured ticks of the raw pattern before the measured ones.
    pub warmup: u64,
    /// Zenoh option sets to try, in this order (comma-separated).
    pub options: Vec<Variant>,
    /// Another Zenoh configuration key for every process of every measurement (repeatable).
    pub cfg: Vec<String>,
    /// Rounds over all option sets; the summary shows each measurement's best round.
    pub repeat: u32,
    /// Encoding of every message of the measurement: postcard or json.
    pub wire: Wire,
    /// Measure only the raw pattern (skip `hmc launch`).
    pub raw_only: bool,
    /// Internal: be replier 1 or 2 of the raw pattern (the benchmark starts them).
    pub replier: Option<AgentId>,
    /// Internal: the benchmark's endpoint, for a replier.
    pub endpoint: Option<String>,
    /// Internal: the key-expression namespace of the raw pattern, for a replier.
    pub namespace: Option<String>,
}

/// A set of Zenoh options to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Zenoh's defaults (hmc's own default is `lowlatency`).
    Default,
    /// `transport/unicast/qos/enabled:false` (one priority queue instead of eight).
    NoQos,
    /// `transport/unicast/lowlatency:true` with the `transport/unicast/qos/enabled:false` it requires.
    Lowlatency,
    /// `transport/link/tx/queue/batching/enabled:false` (no adaptive batching).
    NoBatching,
}

impl Variant {
    /// Every variant.
    pub const ALL: [Variant; 4] = [
        Variant::Default,
        Variant::NoQos,
        Variant::Lowlatency,
        Variant::NoBatching,
    ];

    /// The variant's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Default => "default",
            Variant::NoQos => "no-qos",
            Variant::Lowlatency => "lowlatency",
            Variant::NoBatching => "no-batching",
        }
    }

    /// The Zenoh keys of the variant, as `--cfg` values.
    pub(super) fn keys(self) -> &'static [&'static str] {
        match self {
            // hmc's processes default to the low-latency transport: the other
            // variants turn it off explicitly.
            Variant::Default => &[
                "transport/unicast/lowlatency:false",
                "transport/unicast/qos/enabled:true",
            ],
            Variant::NoQos => &[
                "transport/unicast/lowlatency:false",
                "transport/unicast/qos/enabled:false",
            ],
            Variant::Lowlatency => &[
                "transport/unicast/lowlatency:true",
                "transport/unicast/qos/enabled:false",
            ],
            Variant::NoBatching => &[
                "transport/unicast/lowlatency:false",
                "transport/unicast/qos/enabled:true",
                "transport/link/tx/queue/batching/enabled:false",
            ],
        }
    }
}
