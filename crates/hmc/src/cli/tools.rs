//! The values of the tools' flags that the tools' own types spell.

use crate::tools::bench_net::Variant;
use clap::builder::PossibleValue;
use clap::ValueEnum;

/// `--options`, with each value's help.
impl ValueEnum for Variant {
    fn value_variants<'a>() -> &'a [Self] {
        &Variant::ALL
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let help = match self {
            Variant::Default => "Zenoh's defaults (hmc's own default is `lowlatency`)",
            Variant::NoQos => "`transport/unicast/qos/enabled:false` (one priority queue instead of eight)",
            Variant::Lowlatency => "`transport/unicast/lowlatency:true` with the `transport/unicast/qos/enabled:false` it requires",
            Variant::NoBatching => "`transport/link/tx/queue/batching/enabled:false` (no adaptive batching)",
        };
        Some(PossibleValue::new(self.name()).help(help))
    }
}
