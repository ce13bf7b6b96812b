//! The tools around a running system: `hmc launch`, the inspectors (`echo`,
//! `topics`), the router, the Foxglove view, the network benchmark and the keys
//! of a secured launch.

pub mod bench_net;
pub mod inspect;
pub mod launch;
pub mod router;
pub mod secure;
pub mod view;
