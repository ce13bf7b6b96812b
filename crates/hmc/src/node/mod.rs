//! The three process kinds of a run (plant, agent, supervisor) as thin I/O loops
//! over the protocol's state machines, and what they share: the Zenoh wiring, the
//! wire conversions, the count of refused samples, the supervisor's recording.

pub mod agent;
pub mod net;
pub mod plant;
pub mod recording;
pub mod rejects;
pub mod supervisor;
pub mod wire;
