//! The tools around a running system: `hmc launch`, the inspectors (`echo`,
//! `topics`), the router, the Foxglove view and the network benchmark.

pub mod bench_net;
pub mod inspect;
pub mod launch;
pub mod router;
pub mod view;
