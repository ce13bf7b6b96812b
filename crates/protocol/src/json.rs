//! Decoding any hmc payload to JSON, chosen by its Zenoh encoding string, for
//! inspection tools (`hmc echo`, `hmc topics`). Pure: no Zenoh here, the caller
//! passes the encoding as text (e.g. `application/x-postcard;hmc.ForceSample.v1`).

use crate::{
    Command, Correction, DecodeError, ForceSample, Message, PlantState, Status, POSTCARD_ENCODING,
    PROTOCOL_VERSION,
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

type Decoder = fn(&[u8]) -> Result<serde_json::Value, DecodeError>;

fn to_json<M: Message>(bytes: &[u8]) -> Result<serde_json::Value, DecodeError> {
    let message = M::decode(bytes)?;
    serde_json::to_value(&message).map_err(|e| DecodeError::Malformed {
        message: M::NAME,
        len: bytes.len(),
        reason: format!("not representable as JSON: {e}"),
    })
}

/// Every message type of the protocol with its decoder.
const DECODERS: [(&str, Decoder); 5] = [
    (ForceSample::NAME, to_json::<ForceSample>),
    (Correction::NAME, to_json::<Correction>),
    (PlantState::NAME, to_json::<PlantState>),
    (Command::NAME, to_json::<Command>),
    (Status::NAME, to_json::<Status>),
];

/// Names of every message type of the protocol.
pub fn message_type_names() -> impl Iterator<Item = &'static str> {
    DECODERS.iter().map(|(name, _)| *name)
}

/// Splits `application/x-postcard;hmc.<Type>.v<N>` into type and version.
fn parse(encoding: &str) -> Option<(&str, &str)> {
    let schema = encoding
        .strip_prefix(POSTCARD_ENCODING)?
        .strip_prefix(';')?;
    let rest = schema.strip_prefix("hmc.")?;
    let (name, version) = rest.rsplit_once(".v")?;
    Some((name, version))
}

fn lookup(encoding: &str) -> Result<(&'static str, Decoder), JsonDecodeError> {
    let unknown = || JsonDecodeError::UnknownEncoding(encoding.to_string());
    let (name, version) = parse(encoding).ok_or_else(unknown)?;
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
        value: decoder(payload)?,
    })
}
