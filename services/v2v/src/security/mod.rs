//! Signed V2V after ETSI TS 103 097 (the IEEE 1609.2 profile for C-ITS), as far as a trust
//! store on the vehicle allows: ECDSA over NIST P-256 with SHA-256 (RustCrypto `p256`).
//!
//! - A CAM comes as a secured GeoNetworking packet: the Basic header says "secured packet",
//!   an `Ieee1609Dot2Data` of `signedData` follows, and its payload is the Common header, the
//!   extended header, BTP-B and the CAM.
//! - An instruction comes as a bare signed `Ieee1609Dot2Data` whose payload is the stack's own
//!   instruction message (`crate::instruction`), under [`PSID_INSTRUCTION`].
//! - The signer is an authorization ticket (a certificate, in the packet or named by its
//!   HashedId8 once it was seen) issued by an authority in the [`TrustStore`]; its signature
//!   over the ticket is checked, its validity period and its permissions (PSIDs).
//! - The signed generation time (microseconds, TAI since 2004) gives the age: a recording
//!   replayed one generationDeltaTime wrap (65.5 s) later is stale here.
//!
//! Not covered: revocation (no CRL is read), implicit certificates, P-384 and Brainpool
//! curves, encrypted packets, a chain longer than ticket and issuer. The data input to each
//! signature is as IEEE 1609.2 5.3.1 gives it: SHA-256(COER(tbsData)) || SHA-256(COER(signer's
//! certificate)), or of the empty string for a self-signed authority.
//!
//! Encoding is written here from the COER layouts (for the simulator and the tests); decoding
//! is the `geonetworking` crate's, which cross-checks this encoder in the tests.

mod sign;

pub use sign::{Authority, Ticket};

use geonetworking::Decode;
use geonetworking::ieee1609dot2 as dot2;
use p256::ecdsa::signature::Verifier as _;
use p256::ecdsa::{Signature, VerifyingKey};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::Path;

/// ITS-AID of the CA basic service (ETSI TS 102 965): CAMs.
pub const PSID_CAM: u64 = 36;
/// The stack's own instruction messages: a PSID from the range ETSI TS 102 965 leaves for
/// testing and private use (no registered service carries free text).
pub const PSID_INSTRUCTION: u64 = 0x20_40_9F;
/// Tickets remembered by digest at most.
const MAX_KNOWN_TICKETS: usize = 1_024;
/// Microseconds per millisecond.
const US_PER_MS: u64 = 1_000;
/// GeoNetworking Basic header: version 1, next header "secured packet" (EN 302 636-4-1).
pub(crate) const BASIC_NEXT_SECURED: u8 = 2;
pub(crate) const BASIC_NEXT_COMMON: u8 = 1;
pub(crate) const BASIC_BYTES: usize = 4;

/// Why a packet could not be believed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unverified {
    #[error("not signed")]
    NotSigned,
    #[error("malformed secured header: {0}")]
    Malformed(String),
    #[error("signed with {0}, not ECDSA P-256 with SHA-256")]
    UnsupportedAlgorithm(String),
    #[error("signer ticket {0} unknown (no certificate seen for it)")]
    UnknownSigner(String),
    #[error("ticket issued by {0}, which the trust store does not hold")]
    UntrustedIssuer(String),
    #[error("the issuer's signature on the ticket does not verify")]
    BadTicketSignature,
    #[error("ticket not valid now")]
    TicketNotValid,
    #[error("ticket does not permit PSID {0}")]
    NotPermitted(u64),
    #[error("signed for PSID {found}, expected {expected}")]
    WrongPsid { found: u64, expected: u64 },
    #[error("no generation time in the signed header")]
    NoGenerationTime,
    #[error("signature does not verify")]
    BadSignature,
}

/// What a verified packet says, and who signed it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verified<'a> {
    pub payload: &'a [u8],
    /// The signed generation time, TimestampIts (TAI milliseconds since 2004).
    pub generated_its_ms: u64,
    /// HashedId8 of the signer's ticket.
    pub signer: [u8; 8],
}

fn sha256_of(bytes: &[u8]) -> [u8; 32] {
    Sha256::digest(bytes).into()
}

/// HashedId8 of a COER-encoded certificate: the low-order eight bytes of its SHA-256.
pub fn hashed_id8(certificate: &[u8]) -> [u8; 8] {
    let hash = sha256_of(certificate);
    let mut id = [0u8; 8];
    id.copy_from_slice(&hash[24..]);
    id
}

/// Bytes as lower-case hex (certificates in a trust store, secrets, digests in errors).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hex digits as bytes; `None` for an odd count or a non-hex digit.
pub fn from_hex(text: &str) -> Option<Vec<u8>> {
    if !text.len().is_multiple_of(2) {
        return None;
    }
    (0..text.len())
        .step_by(2)
        .map(|i| {
            text.get(i..i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
        })
        .collect()
}

/// IEEE 1609.2 5.3.1: SHA-256(data) || SHA-256(signer's certificate, or nothing).
pub(crate) fn signature_input(data: &[u8], signer_certificate: &[u8]) -> [u8; 64] {
    let mut input = [0u8; 64];
    input[..32].copy_from_slice(&sha256_of(data));
    input[32..].copy_from_slice(&sha256_of(signer_certificate));
    input
}

fn verifying_key(point: &dot2::EccP256CurvePoint<'_>) -> Result<VerifyingKey, Unverified> {
    let sec1: Vec<u8> = match point {
        dot2::EccP256CurvePoint::CompressedY0(x) => [&[0x02], *x].concat(),
        dot2::EccP256CurvePoint::CompressedY1(x) => [&[0x03], *x].concat(),
        dot2::EccP256CurvePoint::UncompressedP256(p) => [&[0x04], p.x, p.y].concat(),
        _ => {
            return Err(Unverified::Malformed(
                "verification key is not a point".into(),
            ));
        }
    };
    VerifyingKey::from_sec1_bytes(&sec1).map_err(|_| Unverified::Malformed("bad key".into()))
}

/// The signature and its length in the encoding.
fn signature_of(signature: &dot2::Signature<'_>) -> Result<(Signature, usize), Unverified> {
    let dot2::Signature::EcdsaNistP256Signature(dot2::EcdsaP256Signature { r_sig, s_sig }) =
        signature
    else {
        return Err(Unverified::UnsupportedAlgorithm(format!("{signature:?}")));
    };
    let (r, r_len) = match r_sig {
        dot2::EccP256CurvePoint::XOnly(x)
        | dot2::EccP256CurvePoint::CompressedY0(x)
        | dot2::EccP256CurvePoint::CompressedY1(x) => (*x, 33),
        dot2::EccP256CurvePoint::UncompressedP256(p) => (p.x, 65),
        dot2::EccP256CurvePoint::Fill(()) => return Err(Unverified::BadSignature),
    };
    let bytes = [r, *s_sig].concat();
    let signature = Signature::from_slice(&bytes).map_err(|_| Unverified::BadSignature)?;
    Ok((signature, 1 + r_len + s_sig.len()))
}

fn key_of_certificate(certificate: &dot2::Certificate<'_>) -> Result<VerifyingKey, Unverified> {
    match &certificate.to_be_signed.verify_key_indicator {
        dot2::VerificationKeyIndicator::VerificationKey(
            dot2::PublicVerificationKey::EcdsaNistP256(point),
        ) => verifying_key(point),
        other => Err(Unverified::UnsupportedAlgorithm(format!("{other:?}"))),
    }
}

fn duration_s(duration: &dot2::Duration) -> u64 {
    match duration {
        dot2::Duration::Microseconds(n) => u64::from(n.0) / 1_000_000,
        dot2::Duration::Milliseconds(n) => u64::from(n.0) / 1_000,
        dot2::Duration::Seconds(n) => u64::from(n.0),
        dot2::Duration::Minutes(n) => u64::from(n.0) * 60,
        dot2::Duration::Hours(n) => u64::from(n.0) * 3_600,
        dot2::Duration::SixtyHours(n) => u64::from(n.0) * 216_000,
        dot2::Duration::Years(n) => u64::from(n.0) * 31_556_952,
    }
}

/// A ticket known by its digest.
#[derive(Clone, Debug)]
struct KnownTicket {
    key: VerifyingKey,
    certificate: Vec<u8>,
    valid_its_s: (u64, u64),
    psids: Vec<u64>,
}

/// The authorities this vehicle trusts, and the tickets they issued that it has seen.
#[derive(Debug, Default)]
pub struct TrustStore {
    /// HashedId8 → (key, COER certificate).
    authorities: HashMap<[u8; 8], (VerifyingKey, Vec<u8>)>,
    tickets: HashMap<[u8; 8], KnownTicket>,
}

#[derive(Debug, thiserror::Error)]
pub enum TrustStoreError {
    #[error("reading trust store {path}: {source}")]
    Read {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("trust store {path}, line {line}: {detail}")]
    Bad {
        path: std::path::PathBuf,
        line: usize,
        detail: String,
    },
    #[error("trust store {0} holds no authority")]
    Empty(std::path::PathBuf),
}

impl TrustStore {
    /// Trusts the authority of `certificate` (COER).
    pub fn trust(&mut self, certificate: &[u8]) -> Result<(), Unverified> {
        let decoded = dot2::Certificate::decode(certificate)
            .map_err(|e| Unverified::Malformed(format!("{e:?}")))?;
        let key = key_of_certificate(&decoded.decoded)?;
        let raw = &certificate[..decoded.bytes_consumed];
        self.authorities
            .insert(hashed_id8(raw), (key, raw.to_vec()));
        Ok(())
    }

    /// A file of authority certificates, one per line in hex (COER); `#` starts a comment.
    pub fn load(path: &Path) -> Result<Self, TrustStoreError> {
        let text = std::fs::read_to_string(path).map_err(|source| TrustStoreError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let mut store = Self::default();
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let bad = |detail: String| TrustStoreError::Bad {
                path: path.to_path_buf(),
                line: n + 1,
                detail,
            };
            let bytes = from_hex(line).ok_or_else(|| bad("not hex".into()))?;
            store.trust(&bytes).map_err(|e| bad(e.to_string()))?;
        }
        if store.authorities.is_empty() {
            return Err(TrustStoreError::Empty(path.to_path_buf()));
        }
        Ok(store)
    }

    pub fn authorities(&self) -> usize {
        self.authorities.len()
    }

    /// The ticket in a packet, checked against its issuer and remembered.
    fn learn(&mut self, raw: &[u8], now_its_s: u64) -> Result<[u8; 8], Unverified> {
        let digest = hashed_id8(raw);
        if self.tickets.contains_key(&digest) {
            return Ok(digest);
        }
        let certificate = dot2::Certificate::decode(raw)
            .map_err(|e| Unverified::Malformed(format!("{e:?}")))?
            .decoded;
        let dot2::IssuerIdentifier::Sha256AndDigest(issuer) = &certificate.issuer else {
            return Err(Unverified::UntrustedIssuer(format!(
                "{:?}",
                certificate.issuer
            )));
        };
        let (issuer_key, issuer_certificate) = self
            .authorities
            .get(issuer.0)
            .ok_or_else(|| Unverified::UntrustedIssuer(hex(issuer.0)))?;
        let signature = certificate
            .signature
            .as_ref()
            .ok_or(Unverified::BadTicketSignature)?;
        let (signature, signature_len) = signature_of(signature)?;
        // version, type, issuer (choice + HashedId8), after the one-byte preamble.
        let tbs = raw
            .get(3 + 9..raw.len().saturating_sub(signature_len))
            .ok_or_else(|| Unverified::Malformed("ticket too short".into()))?;
        issuer_key
            .verify(&signature_input(tbs, issuer_certificate), &signature)
            .map_err(|_| Unverified::BadTicketSignature)?;
        let tbs = &certificate.to_be_signed;
        let start = u64::from(tbs.validity_period.start.0);
        let valid_its_s = (start, start + duration_s(&tbs.validity_period.duration));
        if !(valid_its_s.0..=valid_its_s.1).contains(&now_its_s) {
            return Err(Unverified::TicketNotValid);
        }
        let psids = tbs
            .app_permissions
            .as_ref()
            .map(|p| p.0.iter().map(|ps| ps.psid.0 as u64).collect())
            .unwrap_or_default();
        if self.tickets.len() >= MAX_KNOWN_TICKETS {
            self.tickets.clear();
        }
        self.tickets.insert(
            digest,
            KnownTicket {
                key: key_of_certificate(&certificate)?,
                certificate: raw.to_vec(),
                valid_its_s,
                psids,
            },
        );
        Ok(digest)
    }

    /// The HashedId8 of the ticket that signed, learning a ticket sent whole (it starts at
    /// `signer_at` in `data`).
    fn signer_of(
        &mut self,
        signer: &dot2::SignerIdentifier<'_>,
        data: &[u8],
        signer_at: usize,
        now_its_s: u64,
    ) -> Result<[u8; 8], Unverified> {
        match signer {
            dot2::SignerIdentifier::Digest(d) => {
                <[u8; 8]>::try_from(d.0).map_err(|_| Unverified::Malformed("digest length".into()))
            }
            dot2::SignerIdentifier::Certificate(_) => {
                // certificate choice, quantity (length 1, value 1): then the certificate.
                let rest = data
                    .get(signer_at + 3..)
                    .ok_or_else(|| Unverified::Malformed("no certificate".into()))?;
                let len = dot2::Certificate::decode(rest)
                    .map_err(|e| Unverified::Malformed(format!("{e:?}")))?
                    .bytes_consumed;
                self.learn(&rest[..len], now_its_s)
            }
            dot2::SignerIdentifier::RsSelf(()) => Err(Unverified::UntrustedIssuer("self".into())),
        }
    }

    /// Verifies the signed `Ieee1609Dot2Data` at the start of `data` for `psid` at ITS time
    /// `now_its_ms`.
    pub fn verify<'a>(
        &mut self,
        data: &'a [u8],
        psid: u64,
        now_its_ms: u64,
    ) -> Result<Verified<'a>, Unverified> {
        let malformed = |what: &str| Unverified::Malformed(what.to_string());
        if !data.starts_with(&[0x03, 0x81]) {
            return Err(Unverified::NotSigned);
        }
        let decoded = dot2::Ieee1609Dot2Data::decode(data)
            .map_err(|e| Unverified::Malformed(format!("{e:?}")))?
            .decoded;
        let dot2::Ieee1609Dot2Content::SignedData(signed) = &decoded.content else {
            return Err(Unverified::NotSigned);
        };
        if signed.hash_id != dot2::HashAlgorithm::Sha256 {
            return Err(Unverified::UnsupportedAlgorithm(format!(
                "{:?}",
                signed.hash_id
            )));
        }
        let tbs_at = 3;
        let tbs_len = dot2::ToBeSignedData::decode(&data[tbs_at..])
            .map_err(|e| Unverified::Malformed(format!("{e:?}")))?
            .bytes_consumed;
        let tbs = &data[tbs_at..tbs_at + tbs_len];
        let header = &signed.tbs_data.header_info;
        let found = header.psid.0 as u64;
        if found != psid {
            return Err(Unverified::WrongPsid {
                found,
                expected: psid,
            });
        }
        let generated_us = header
            .generation_time
            .as_ref()
            .ok_or(Unverified::NoGenerationTime)?
            .0;
        let now_its_s = now_its_ms / 1_000;
        let signer = self.signer_of(&signed.signer, data, tbs_at + tbs_len, now_its_s)?;
        let ticket = self
            .tickets
            .get(&signer)
            .ok_or_else(|| Unverified::UnknownSigner(hex(&signer)))?;
        if !(ticket.valid_its_s.0..=ticket.valid_its_s.1).contains(&now_its_s) {
            return Err(Unverified::TicketNotValid);
        }
        if !ticket.psids.contains(&psid) {
            return Err(Unverified::NotPermitted(psid));
        }
        let (signature, _) = signature_of(&signed.signature)?;
        ticket
            .key
            .verify(&signature_input(tbs, &ticket.certificate), &signature)
            .map_err(|_| Unverified::BadSignature)?;
        let payload = decoded
            .data_payload()
            .ok_or_else(|| malformed("no payload"))?;
        Ok(Verified {
            payload,
            generated_its_ms: generated_us / US_PER_MS,
            signer,
        })
    }

    /// A secured GeoNetworking packet verified for CAMs: the unsecured packet it carries
    /// (Basic header back to "common header next") and what was verified.
    pub fn verify_gn<'a>(
        &mut self,
        datagram: &'a [u8],
        now_its_ms: u64,
    ) -> Result<(Vec<u8>, Verified<'a>), Unverified> {
        if datagram.len() < BASIC_BYTES || datagram[0] & 0x0f != BASIC_NEXT_SECURED {
            return Err(Unverified::NotSigned);
        }
        let verified = self.verify(&datagram[BASIC_BYTES..], PSID_CAM, now_its_ms)?;
        let mut unsecured = datagram[..BASIC_BYTES].to_vec();
        unsecured[0] = (unsecured[0] & 0xf0) | BASIC_NEXT_COMMON;
        unsecured.extend_from_slice(verified.payload);
        Ok((unsecured, verified))
    }
}
