//! Conversions between the libraries' types and the wire's: the protocol's id
//! of a Zenoh session here, and the messages' (from `hmc_recording::convert`,
//! which the recordings' readers share).

use hmc_protocol::SessionId;
pub use hmc_recording::convert::{correction, observation, output, plant_state};

/// The protocol's id of a Zenoh session.
pub fn session_id(session: &zenoh::Session) -> SessionId {
    SessionId::from_le_bytes(session.zid().to_le_bytes())
}
