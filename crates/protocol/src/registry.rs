//! The one list of the protocol's messages. A type is a [`Message`] only by
//! its line here, and that line gives it its decoder to JSON (`hmc echo`), its
//! schema (`hmc schemas`, the recordings) and its place in [`MESSAGES`]; the
//! tests check that each one has golden bytes and, for a run's, a route in the
//! simulated network of the machine tests.

use crate::{
    Command, Correction, DecodeError, Estop, ForceSample, Header, Message, PlantState, Status,
    TickLog, Wire,
};

/// A decoder of one message type's payload, to JSON.
pub(crate) type Decoder = fn(&str, &[u8]) -> Result<serde_json::Value, DecodeError>;

/// A message of the registry: its name, decoder and schema.
pub(crate) struct Entry {
    pub name: &'static str,
    pub to_json: Decoder,
    pub schema: fn() -> serde_json::Value,
}

/// Decodes a payload of `M` by its encoding, to JSON.
pub(crate) fn to_json<M: Message>(
    encoding: &str,
    bytes: &[u8],
) -> Result<serde_json::Value, DecodeError> {
    let message = M::decode_as(encoding, bytes)?;
    serde_json::to_value(&message).map_err(|e| DecodeError::Malformed {
        message: M::NAME,
        len: bytes.len(),
        reason: format!("not representable as JSON: {e}"),
    })
}

/// A message type's JSON schema, as the recordings and the JSON wire use it.
pub(crate) fn schema_of<M: Message>() -> serde_json::Value {
    serde_json::to_value(schemars::schema_for!(M)).expect("schemas serialize")
}

macro_rules! messages {
    (run: $($run:ident),+; record: $($record:ident),+ $(;)?) => {
        $(impl Message for $run {
            const NAME: &'static str = stringify!($run);
            fn header(&self) -> &Header {
                &self.header
            }
        })+
        $(impl Message for $record {
            const NAME: &'static str = stringify!($record);
            fn header(&self) -> &Header {
                &self.header
            }
        })+

        /// The type names of the messages of a run (plant, agents, supervisor).
        pub const RUN_MESSAGES: &[&str] = &[$(stringify!($run)),+];

        /// The type names of every message: a run's on the wire, then a
        /// run's in its recordings only.
        pub const MESSAGES: &[&str] = &[$(stringify!($run),)+ $(stringify!($record)),+];

        /// Every message with its decoder and schema, in the order of [`MESSAGES`].
        pub(crate) const REGISTRY: &[Entry] = &[
            $(Entry { name: stringify!($run), to_json: to_json::<$run>, schema: schema_of::<$run> },)+
            $(Entry { name: stringify!($record), to_json: to_json::<$record>, schema: schema_of::<$record> },)+
        ];

        /// The bytes on `wire` of the message of type `name` that `value`
        /// (its JSON) describes; `None` for another name or a value not of
        /// its shape. What the tests that edit messages as JSON and the
        /// Python agent (`hmc_gym`) encode with.
        pub fn encode_as(name: &str, value: &serde_json::Value, wire: Wire) -> Option<Vec<u8>> {
            fn encode<M: Message>(value: &serde_json::Value, wire: Wire) -> Option<Vec<u8>> {
                serde_json::from_value::<M>(value.clone()).ok().map(|m| m.encode_on(wire))
            }
            match name {
                $(stringify!($run) => encode::<$run>(value, wire),)+
                $(stringify!($record) => encode::<$record>(value, wire),)+
                _ => None,
            }
        }
    };
}

messages! {
    run: ForceSample, Correction, TickLog, Command, Status, Estop;
    // Recorded (MCAP, the live view) and carried inside a `TickLog`; no key of
    // the wire has it alone.
    record: PlantState;
}
