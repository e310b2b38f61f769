//! What a human driver says to the AV, over UDP. No V2X standard carries free text, so this is
//! a small versioned message of our own (all integers big-endian):
//!
//! | bytes | field |
//! |---|---|
//! | 4 | magic `ARHV` |
//! | 1 | version (1) |
//! | 1 | reserved, 0 |
//! | 2 | text length in bytes (at most [`MAX_TEXT_BYTES`]) |
//! | 4 | sender station id (the CAM station id of the vehicle whose driver spoke) |
//! | 4 | sequence number, per sender, increasing |
//! | 8 | spoken at: TimestampIts, milliseconds since 2004-01-01T00:00:00 UTC (TAI) |
//! | n | UTF-8 text |
//! | 4 | CRC-32 (IEEE) of every byte before it |

pub const MAGIC: &[u8; 4] = b"ARHV";
pub const VERSION: u8 = 1;
/// The payload type's capacity ([`ipc_schema::InstructionText`]).
pub const MAX_TEXT_BYTES: usize = 256;
const HEADER_BYTES: usize = 24;
const CRC_BYTES: usize = 4;
/// The largest valid message.
pub const MAX_MESSAGE_BYTES: usize = HEADER_BYTES + MAX_TEXT_BYTES + CRC_BYTES;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InstructionMessage {
    pub sender_station_id: u32,
    pub sequence: u32,
    pub spoken_at_its_ms: u64,
    pub text: String,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InstructionError {
    #[error("{len} bytes is too short for an instruction message (at least {min})")]
    TooShort { len: usize, min: usize },
    #[error("not an instruction message (magic {found:02x?})")]
    BadMagic { found: [u8; 4] },
    #[error("instruction message version {0} is not supported (this build reads 1)")]
    UnsupportedVersion(u8),
    #[error("text of {len} bytes exceeds {max}")]
    TextTooLong { len: usize, max: usize },
    #[error("message is {found} bytes, its header says {expected}")]
    LengthMismatch { found: usize, expected: usize },
    #[error("checksum mismatch (corrupted in transit)")]
    BadChecksum,
    #[error("text is not valid UTF-8")]
    InvalidUtf8,
    #[error("text contains control characters")]
    ControlCharacters,
}

impl InstructionMessage {
    pub fn encode(&self) -> Result<Vec<u8>, InstructionError> {
        let text = self.text.as_bytes();
        if text.len() > MAX_TEXT_BYTES {
            return Err(InstructionError::TextTooLong {
                len: text.len(),
                max: MAX_TEXT_BYTES,
            });
        }
        let mut out = Vec::with_capacity(HEADER_BYTES + text.len() + CRC_BYTES);
        out.extend_from_slice(MAGIC);
        out.push(VERSION);
        out.push(0);
        out.extend_from_slice(&(text.len() as u16).to_be_bytes());
        out.extend_from_slice(&self.sender_station_id.to_be_bytes());
        out.extend_from_slice(&self.sequence.to_be_bytes());
        out.extend_from_slice(&self.spoken_at_its_ms.to_be_bytes());
        out.extend_from_slice(text);
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_be_bytes());
        Ok(out)
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, InstructionError> {
        let min = HEADER_BYTES + CRC_BYTES;
        if bytes.len() < min {
            return Err(InstructionError::TooShort {
                len: bytes.len(),
                min,
            });
        }
        let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if &magic != MAGIC {
            return Err(InstructionError::BadMagic { found: magic });
        }
        if bytes[4] != VERSION {
            return Err(InstructionError::UnsupportedVersion(bytes[4]));
        }
        let text_len = usize::from(u16::from_be_bytes([bytes[6], bytes[7]]));
        if text_len > MAX_TEXT_BYTES {
            return Err(InstructionError::TextTooLong {
                len: text_len,
                max: MAX_TEXT_BYTES,
            });
        }
        let expected = HEADER_BYTES + text_len + CRC_BYTES;
        if bytes.len() != expected {
            return Err(InstructionError::LengthMismatch {
                found: bytes.len(),
                expected,
            });
        }
        let (body, crc) = bytes.split_at(expected - CRC_BYTES);
        if crc32fast::hash(body).to_be_bytes() != crc {
            return Err(InstructionError::BadChecksum);
        }
        let be_u32 = |at: usize| {
            u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
        };
        let mut stamp = [0u8; 8];
        stamp.copy_from_slice(&bytes[16..24]);
        let text = std::str::from_utf8(&body[HEADER_BYTES..])
            .map_err(|_| InstructionError::InvalidUtf8)?;
        if text.chars().any(char::is_control) {
            return Err(InstructionError::ControlCharacters);
        }
        Ok(Self {
            sender_station_id: be_u32(8),
            sequence: be_u32(12),
            spoken_at_its_ms: u64::from_be_bytes(stamp),
            text: text.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message() -> InstructionMessage {
        InstructionMessage {
            sender_station_id: 7,
            sequence: 3,
            spoken_at_its_ms: 700_000_000_123,
            text: "Après vous — go ahead".to_string(),
        }
    }

    #[test]
    fn round_trip() {
        let bytes = message().encode().expect("encode");
        assert_eq!(InstructionMessage::decode(&bytes), Ok(message()));
    }

    #[test]
    fn every_corruption_is_named() {
        let bytes = message().encode().expect("encode");
        assert!(matches!(
            InstructionMessage::decode(&bytes[..10]),
            Err(InstructionError::TooShort { .. })
        ));
        let mut flipped = bytes.clone();
        flipped[30] ^= 0x01;
        assert_eq!(
            InstructionMessage::decode(&flipped),
            Err(InstructionError::BadChecksum)
        );
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            InstructionMessage::decode(&longer),
            Err(InstructionError::LengthMismatch { .. })
        ));
        let mut version = bytes.clone();
        version[4] = 9;
        assert_eq!(
            InstructionMessage::decode(&version),
            Err(InstructionError::UnsupportedVersion(9))
        );
        let too_long = InstructionMessage {
            text: "x".repeat(MAX_TEXT_BYTES + 1),
            ..message()
        };
        assert!(too_long.encode().is_err());
    }

    #[test]
    fn control_characters_are_refused() {
        let m = InstructionMessage {
            text: "go\u{1b}[2J".to_string(),
            ..message()
        };
        let bytes = m.encode().expect("encode");
        assert_eq!(
            InstructionMessage::decode(&bytes),
            Err(InstructionError::ControlCharacters)
        );
    }
}
