//! The Zenoh plumbing every process shares, apart from the processes themselves
//! (node/): the settings of a session and the words of their flags, opening a
//! session (with a client's watch on its router, owned by the session's
//! holder: no process-global state), typed publishers and subscribers, and
//! loopback ports.

pub mod ports;
pub mod pubsub;
pub mod session;
pub mod settings;

pub use ports::{free_loopback_port, loopback_endpoint};
pub use pubsub::{
    declare_alive, declare_publisher, decode, forward, is_matched, put, subscribe_decoded,
    wait_matching, watch_claims, Inbox, Out,
};
pub use session::{check_runtime, session_id, Listen, RouterWatch};
pub use settings::{Links, SessionSettings, ZenohMode, ZenohSettings};
