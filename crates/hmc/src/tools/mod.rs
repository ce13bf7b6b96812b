//! The tools around a running system: `hmc launch`, the inspectors (`echo`,
//! `topics`), the router, the Foxglove view, the operator's e-stop and the
//! network benchmark.

pub mod bench_net;
pub mod estop;
pub mod inspect;
pub mod launch;
pub mod replay;
pub mod router;
pub mod view;
