//! Decoding any hmc payload (postcard or JSON) to JSON, chosen by its Zenoh
//! encoding string, for inspection tools (`hmc echo`, `hmc topics`); and the
//! JSON schema of every message. Pure: no Zenoh here, the caller passes the
//! encoding as text (e.g. `application/x-postcard;hmc.ForceSample.v4`).

use crate::{
    parse_encoding, BatchResult, Command, Correction, DecodeError, ForceSample, JobOffer, Message,
    PlantState, ResultAck, Status, Task, TaskRequest, TickLog, PROTOCOL_VERSION,
};

/// Why a payload could not be shown as JSON.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JsonDecodeError {
    /// The encoding names no message type of this build (another format, another
    /// application, or an hmc type this build does not know).
    #[error("unknown encoding {0:?}")]
    UnknownEncoding(String),
    /// The encoding names an hmc message of another protocol version.
    #[error(
        "encoding {encoding:?} is protocol version {found}, this build speaks version {expected}"
    )]
    Version {
        /// The encoding string.
        encoding: String,
        /// Version named by the encoding.
        found: String,
        /// This build's version.
        expected: u16,
    },
    /// The encoding is known but the payload does not decode as its message.
    #[error(transparent)]
    Decode(#[from] DecodeError),
}

/// A payload decoded to JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct JsonMessage {
    /// The message type, e.g. `ForceSample`.
    pub type_name: &'static str,
    /// The message, as `serde_json` renders it (non-finite floats become `null`).
    pub value: serde_json::Value,
}

type Decoder = fn(&str, &[u8]) -> Result<serde_json::Value, DecodeError>;

fn to_json<M: Message>(encoding: &str, bytes: &[u8]) -> Result<serde_json::Value, DecodeError> {
    let message = M::decode_as(encoding, bytes)?;
    serde_json::to_value(&message).map_err(|e| DecodeError::Malformed {
        message: M::NAME,
        len: bytes.len(),
        reason: format!("not representable as JSON: {e}"),
    })
}

/// Every message type of the protocol with its decoder.
const DECODERS: [(&str, Decoder); 6] = [
    (ForceSample::NAME, to_json::<ForceSample>),
    (Correction::NAME, to_json::<Correction>),
    (PlantState::NAME, to_json::<PlantState>),
    (TickLog::NAME, to_json::<TickLog>),
    (Command::NAME, to_json::<Command>),
    (Status::NAME, to_json::<Status>),
];

/// Names of every message type of the protocol.
pub fn message_type_names() -> impl Iterator<Item = &'static str> {
    DECODERS.iter().map(|(name, _)| *name)
}

fn lookup(encoding: &str) -> Result<(&'static str, Decoder), JsonDecodeError> {
    let unknown = || JsonDecodeError::UnknownEncoding(encoding.to_string());
    let (name, version) = parse_encoding(encoding)
        .and_then(|parsed| parsed.schema)
        .ok_or_else(unknown)?;
    let &(name, decoder) = DECODERS
        .iter()
        .find(|(known, _)| *known == name)
        .ok_or_else(unknown)?;
    if version != PROTOCOL_VERSION.to_string() {
        return Err(JsonDecodeError::Version {
            encoding: encoding.to_string(),
            found: version.to_string(),
            expected: PROTOCOL_VERSION,
        });
    }
    Ok((name, decoder))
}

/// The message type an encoding string names, if it is one of this build's
/// types at this build's protocol version.
pub fn message_type_of(encoding: &str) -> Option<&'static str> {
    lookup(encoding).ok().map(|(name, _)| name)
}

/// Decodes `payload` as the message type its `encoding` names, to JSON.
/// Never panics, whatever the bytes.
pub fn decode_json(encoding: &str, payload: &[u8]) -> Result<JsonMessage, JsonDecodeError> {
    let (type_name, decoder) = lookup(encoding)?;
    Ok(JsonMessage {
        type_name,
        value: decoder(encoding, payload)?,
    })
}

/// A message type's JSON schema, as the recordings and the JSON wire use it.
fn schema_of<M: Message>() -> (&'static str, serde_json::Value) {
    let schema = serde_json::to_value(schemars::schema_for!(M)).expect("schemas serialize");
    (M::NAME, schema)
}

/// The JSON schema of every message of the protocol (the system's and the
/// Monte Carlo workers'), by type name.
pub fn message_schemas() -> Vec<(&'static str, serde_json::Value)> {
    vec![
        schema_of::<ForceSample>(),
        schema_of::<Correction>(),
        schema_of::<PlantState>(),
        schema_of::<TickLog>(),
        schema_of::<Command>(),
        schema_of::<Status>(),
        schema_of::<JobOffer>(),
        schema_of::<TaskRequest>(),
        schema_of::<Task>(),
        schema_of::<BatchResult>(),
        schema_of::<ResultAck>(),
    ]
}
