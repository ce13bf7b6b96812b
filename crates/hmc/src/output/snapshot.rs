//! The checkpoint format: an agent's complete state (both nets, the generator, the
//! delay line and the action waiting for its reward) as a versioned, checksummed
//! byte string, restored bit-exactly.
//!
//! Layout (little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 4 | magic `HMCW` |
//! | 4 | format version ([`Snapshot::FORMAT_VERSION`]) |
//! | 4 | hidden units `H` |
//! | 8 | payload length `n` |
//! | n | payload: the agent, postcard-encoded |
//! | 4 | CRC-32 (IEEE) of all bytes before it |

use hmc_agent::Agent;

/// Errors reading a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SnapshotError {
    /// Fewer bytes than the header and checksum need, or than the header announces.
    #[error("checkpoint truncated: {len} bytes, expected {expected}")]
    Truncated {
        /// Bytes present.
        len: usize,
        /// Bytes needed.
        expected: usize,
    },
    /// Not an hmc checkpoint.
    #[error("not an hmc weight checkpoint (magic {found:?}, expected \"HMCW\")")]
    BadMagic {
        /// The first four bytes.
        found: [u8; 4],
    },
    /// Written by another format version.
    #[error("checkpoint format version {found}, this build reads version {expected}")]
    Version {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// The checksum does not match: the bytes were altered.
    #[error("checkpoint corrupt: CRC-32 {found:#010x}, computed {computed:#010x}")]
    Checksum {
        /// Checksum in the file.
        found: u32,
        /// Checksum of the bytes.
        computed: u32,
    },
    /// A net of another size than the configuration asks for.
    #[error("checkpoint has {found} hidden units, the configuration asks for {expected}")]
    HiddenUnits {
        /// Size in the file.
        found: usize,
        /// Size expected.
        expected: usize,
    },
    /// The payload does not decode.
    #[error("checkpoint payload does not decode: {0}")]
    Payload(String),
}

/// Encoding and decoding of [`Agent`] checkpoints.
pub struct Snapshot;

const MAGIC: [u8; 4] = *b"HMCW";
const HEADER_LEN: usize = 20;
const CHECKSUM_LEN: usize = 4;

impl Snapshot {
    /// Version of the layout written by [`Snapshot::encode`].
    pub const FORMAT_VERSION: u32 = 1;

    /// The checkpoint bytes of `agent`.
    pub fn encode(agent: &Agent) -> Vec<u8> {
        let payload = postcard::to_stdvec(agent).expect("an agent always serializes");
        let mut bytes = Vec::with_capacity(HEADER_LEN + payload.len() + CHECKSUM_LEN);
        bytes.extend_from_slice(&MAGIC);
        bytes.extend_from_slice(&Self::FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&(agent.params().hidden_units as u32).to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&payload);
        let crc = crc32fast::hash(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        bytes
    }

    /// Restores an agent from checkpoint bytes, refusing anything truncated,
    /// altered, of another version, or (when `expected_hidden_units` is given) of
    /// another net size.
    pub fn decode(
        bytes: &[u8],
        expected_hidden_units: Option<usize>,
    ) -> Result<Agent, SnapshotError> {
        let truncated = |expected| SnapshotError::Truncated {
            len: bytes.len(),
            expected,
        };
        if bytes.len() < HEADER_LEN + CHECKSUM_LEN {
            return Err(truncated(HEADER_LEN + CHECKSUM_LEN));
        }
        let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
        let magic: [u8; 4] = bytes[0..4].try_into().expect("4 bytes");
        if magic != MAGIC {
            return Err(SnapshotError::BadMagic { found: magic });
        }
        let version = word(4);
        if version != Self::FORMAT_VERSION {
            return Err(SnapshotError::Version {
                found: version,
                expected: Self::FORMAT_VERSION,
            });
        }
        let hidden_units = word(8) as usize;
        let payload_len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
        let total = usize::try_from(payload_len)
            .ok()
            .and_then(|n| n.checked_add(HEADER_LEN + CHECKSUM_LEN))
            .ok_or_else(|| truncated(usize::MAX))?;
        if bytes.len() != total {
            return Err(truncated(total));
        }
        let body = &bytes[..total - CHECKSUM_LEN];
        let found = word(total - CHECKSUM_LEN);
        let computed = crc32fast::hash(body);
        if found != computed {
            return Err(SnapshotError::Checksum { found, computed });
        }
        if let Some(expected) = expected_hidden_units {
            if expected != hidden_units {
                return Err(SnapshotError::HiddenUnits {
                    found: hidden_units,
                    expected,
                });
            }
        }
        let agent: Agent = postcard::from_bytes(&body[HEADER_LEN..])
            .map_err(|e| SnapshotError::Payload(e.to_string()))?;
        if agent.params().hidden_units != hidden_units || !agent.is_consistent() {
            return Err(SnapshotError::Payload(format!(
                "header says {hidden_units} hidden units; the payload's nets are not of that size"
            )));
        }
        Ok(agent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmc_agent::{AgentId, AgentOutput, AgentParams, Mode};

    fn paper_agent(seed: u64, id: AgentId) -> Agent {
        Agent::for_trial(&AgentParams::default(), seed, id)
    }

    /// A force signal like the baseline's: 12 |cos| plus a little ripple.
    fn run(agent: &mut Agent, ticks: std::ops::Range<u64>, mode: Mode) -> Vec<AgentOutput> {
        ticks
            .map(|k| {
                let t = k as f64 * 0.01;
                let force =
                    12.0 * (0.5 * std::f64::consts::PI * t).cos().abs() + 0.3 * (7.0 * t).sin();
                agent.step(force, mode)
            })
            .collect()
    }

    #[test]
    fn checkpoint_restores_bit_exactly_and_continues_identically() {
        let mut agent = paper_agent(11, AgentId::Two);
        run(&mut agent, 0..1234, Mode::Learning);
        let bytes = Snapshot::encode(&agent);
        let mut restored = Snapshot::decode(&bytes, Some(10)).unwrap();
        assert_eq!(restored, agent);
        let a = run(&mut agent, 1234..3000, Mode::Learning);
        let b = run(&mut restored, 1234..3000, Mode::Learning);
        let bits =
            |v: &[AgentOutput]| -> Vec<u64> { v.iter().map(|o| o.dx_mm.to_bits()).collect() };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(Snapshot::encode(&agent), Snapshot::encode(&restored));
    }

    #[test]
    fn checkpoint_refuses_truncated_corrupt_foreign_and_mismatched_bytes() {
        let mut agent = paper_agent(1, AgentId::One);
        run(&mut agent, 0..10, Mode::Learning);
        let bytes = Snapshot::encode(&agent);

        let err = Snapshot::decode(&bytes[..bytes.len() - 1], None).unwrap_err();
        assert!(matches!(err, SnapshotError::Truncated { .. }), "{err}");
        let err = Snapshot::decode(&bytes[..10], None).unwrap_err();
        assert!(matches!(err, SnapshotError::Truncated { .. }), "{err}");

        let mut flipped = bytes.clone();
        flipped[40] ^= 0x10;
        let err = Snapshot::decode(&flipped, None).unwrap_err();
        assert!(matches!(err, SnapshotError::Checksum { .. }), "{err}");

        let mut foreign = bytes.clone();
        foreign[0] = b'X';
        assert!(matches!(
            Snapshot::decode(&foreign, None),
            Err(SnapshotError::BadMagic { .. })
        ));

        let mut other_version = bytes.clone();
        other_version[4] = 9;
        assert!(matches!(
            Snapshot::decode(&other_version, None),
            Err(SnapshotError::Version { found: 9, .. })
        ));

        let err = Snapshot::decode(&bytes, Some(12)).unwrap_err();
        assert_eq!(
            err,
            SnapshotError::HiddenUnits {
                found: 10,
                expected: 12
            }
        );
    }
}
