//! Signing: the COER encodings of an explicit certificate and of signed data, written here
//! from the IEEE 1609.2 layouts (the simulator's radio and the tests sign with them; a real
//! vehicle gets its tickets from its PKI).

use super::{
    BASIC_BYTES, BASIC_NEXT_COMMON, BASIC_NEXT_SECURED, PSID_CAM, PSID_INSTRUCTION, hashed_id8,
    signature_input,
};
use p256::ecdsa::signature::Signer as _;
use p256::ecdsa::{Signature, SigningKey, VerifyingKey};

fn push_length(out: &mut Vec<u8>, len: usize) {
    if len < 128 {
        out.push(len as u8);
    } else {
        let bytes = len.to_be_bytes();
        let first = bytes
            .iter()
            .position(|b| *b != 0)
            .unwrap_or(bytes.len() - 1);
        out.push(0x80 | (bytes.len() - first) as u8);
        out.extend_from_slice(&bytes[first..]);
    }
}

/// An unsigned integer without bounds (Psid, a SEQUENCE OF's quantity): length, then bytes.
fn push_unbounded(out: &mut Vec<u8>, value: u64) {
    let bytes = value.to_be_bytes();
    let first = bytes
        .iter()
        .position(|b| *b != 0)
        .unwrap_or(bytes.len() - 1);
    push_length(out, bytes.len() - first);
    out.extend_from_slice(&bytes[first..]);
}

/// EccP256CurvePoint, compressed-y-0 or compressed-y-1.
fn push_compressed_point(out: &mut Vec<u8>, key: &VerifyingKey) {
    let point = key.to_encoded_point(true);
    let bytes = point.as_bytes();
    out.push(if bytes[0] == 0x03 { 0x83 } else { 0x82 });
    out.extend_from_slice(&bytes[1..]);
}

/// Signature ecdsaNistP256Signature, r as x-only.
fn push_signature(out: &mut Vec<u8>, signature: &Signature) {
    let (r, s) = signature.split_bytes();
    out.extend_from_slice(&[0x80, 0x80]);
    out.extend_from_slice(&r);
    out.extend_from_slice(&s);
}

/// Who issued a certificate.
enum Issuer<'a> {
    SelfSigned,
    Authority(&'a Authority),
}

/// An explicit certificate: `name` (None: id none), valid from `start_its_s` for `hours`,
/// permitting `psids` (None: no appPermissions), for `key`, signed by `issuer`.
fn certificate(
    issuer: &Issuer<'_>,
    signing_key: &SigningKey,
    name: Option<&str>,
    start_its_s: u32,
    hours: u16,
    psids: Option<&[u64]>,
    key: &VerifyingKey,
) -> Vec<u8> {
    let mut tbs = Vec::with_capacity(96);
    // Preamble: no extension; of the seven optional fields only appPermissions (the third).
    tbs.push(if psids.is_some() { 0x10 } else { 0x00 });
    match name {
        Some(name) => {
            tbs.push(0x81);
            push_length(&mut tbs, name.len());
            tbs.extend_from_slice(name.as_bytes());
        }
        None => tbs.push(0x83),
    }
    tbs.extend_from_slice(&[0, 0, 0]); // cracaId
    tbs.extend_from_slice(&[0, 0]); // crlSeries
    tbs.extend_from_slice(&start_its_s.to_be_bytes());
    tbs.push(0x84); // Duration: hours
    tbs.extend_from_slice(&hours.to_be_bytes());
    if let Some(psids) = psids {
        push_unbounded(&mut tbs, psids.len() as u64);
        for psid in psids {
            tbs.push(0x00); // PsidSsp preamble: no ssp
            push_unbounded(&mut tbs, *psid);
        }
    }
    tbs.extend_from_slice(&[0x80, 0x80]); // verificationKey, ecdsaNistP256
    push_compressed_point(&mut tbs, key);

    let mut out = vec![0x80, 0x03, 0x00]; // signature present; version 3; explicit
    let issuer_certificate: &[u8] = match issuer {
        Issuer::SelfSigned => {
            out.extend_from_slice(&[0x81, 0x00]); // self, sha256
            &[]
        }
        Issuer::Authority(a) => {
            out.push(0x80); // sha256AndDigest
            out.extend_from_slice(&a.digest);
            &a.certificate
        }
    };
    out.extend_from_slice(&tbs);
    let signature: Signature = signing_key.sign(&signature_input(&tbs, issuer_certificate));
    push_signature(&mut out, &signature);
    out
}

/// A certificate authority: issues tickets (the simulator's radio, the tests; a real vehicle
/// gets its tickets from its PKI).
pub struct Authority {
    key: SigningKey,
    certificate: Vec<u8>,
    digest: [u8; 8],
}

/// The simulated fleet's authority and tickets are valid from 2024-01-01 (ITS seconds) for
/// 65 535 hours (to mid-2031): fixed, so its certificate follows from its secret alone and a
/// trust store written once stays right.
const FLEET_VALID_FROM_ITS_S: u32 = 631_152_000;
const FLEET_VALID_HOURS: u16 = u16::MAX;

impl Authority {
    /// The simulated fleet's authority of `secret` (the simulator's radio, and the trust store
    /// `actor-reasoner credentials v2v` writes for it).
    pub fn simulated_fleet(secret: &[u8; 32]) -> Option<Self> {
        Self::new(
            secret,
            "ar-world",
            FLEET_VALID_FROM_ITS_S,
            FLEET_VALID_HOURS,
        )
    }

    /// A self-signed authority from a 32-byte secret (a P-256 scalar), valid from
    /// `start_its_s` for `hours`.
    pub fn new(secret: &[u8; 32], name: &str, start_its_s: u32, hours: u16) -> Option<Self> {
        let key = SigningKey::from_bytes(secret.into()).ok()?;
        let certificate = certificate(
            &Issuer::SelfSigned,
            &key,
            Some(name),
            start_its_s,
            hours,
            None,
            key.verifying_key(),
        );
        Some(Self {
            digest: hashed_id8(&certificate),
            key,
            certificate,
        })
    }

    /// The secret in `path`: 64 hex digits (as `actor-reasoner credentials v2v` writes it).
    pub fn read_secret(path: &std::path::Path) -> Result<[u8; 32], String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        super::from_hex(text.trim())
            .and_then(|bytes| <[u8; 32]>::try_from(bytes).ok())
            .ok_or_else(|| format!("{}: not 64 hex digits", path.display()))
    }

    /// A ticket for `station` whose key is derived from this authority's: one secret signs a
    /// whole simulated fleet (the simulator's radio; a real vehicle holds its own key).
    pub fn ticket_for_station(&self, station: u32) -> Option<Ticket> {
        use sha2::Digest;
        let mut hasher = sha2::Sha256::new();
        hasher.update(self.key.to_bytes());
        hasher.update(station.to_be_bytes());
        let secret: [u8; 32] = hasher.finalize().into();
        self.issue(&secret, FLEET_VALID_FROM_ITS_S, FLEET_VALID_HOURS)
    }

    /// Its certificate (COER), for a trust store.
    pub fn certificate(&self) -> &[u8] {
        &self.certificate
    }

    /// A ticket for CAMs and instructions for the key of `secret`.
    pub fn issue(&self, secret: &[u8; 32], start_its_s: u32, hours: u16) -> Option<Ticket> {
        let key = SigningKey::from_bytes(secret.into()).ok()?;
        let certificate = certificate(
            &Issuer::Authority(self),
            &self.key,
            None,
            start_its_s,
            hours,
            Some(&[PSID_CAM, PSID_INSTRUCTION]),
            key.verifying_key(),
        );
        Some(Ticket {
            digest: hashed_id8(&certificate),
            key,
            certificate,
        })
    }
}

/// A station's authorization ticket and its key: signs what the station sends.
pub struct Ticket {
    key: SigningKey,
    certificate: Vec<u8>,
    digest: [u8; 8],
}

impl Ticket {
    pub fn digest(&self) -> [u8; 8] {
        self.digest
    }

    /// A signed `Ieee1609Dot2Data` carrying `payload` under `psid`, generated at
    /// `generated_its_us`; the signer given by its whole certificate or by its digest.
    pub fn sign(
        &self,
        payload: &[u8],
        psid: u64,
        generated_its_us: u64,
        with_certificate: bool,
    ) -> Vec<u8> {
        let mut tbs = Vec::with_capacity(payload.len() + 24);
        tbs.push(0x40); // SignedDataPayload: data present
        tbs.extend_from_slice(&[0x03, 0x80]); // Ieee1609Dot2Data v3, unsecuredData
        push_length(&mut tbs, payload.len());
        tbs.extend_from_slice(payload);
        tbs.push(0x40); // HeaderInfo: generationTime present
        push_unbounded(&mut tbs, psid);
        tbs.extend_from_slice(&generated_its_us.to_be_bytes());
        let signature: Signature = self.key.sign(&signature_input(&tbs, &self.certificate));
        let mut out = Vec::with_capacity(tbs.len() + self.certificate.len() + 80);
        out.extend_from_slice(&[0x03, 0x81, 0x00]); // v3, signedData, sha256
        out.extend_from_slice(&tbs);
        if with_certificate {
            out.extend_from_slice(&[0x81, 0x01, 0x01]); // certificate, one of them
            out.extend_from_slice(&self.certificate);
        } else {
            out.push(0x80); // digest
            out.extend_from_slice(&self.digest);
        }
        push_signature(&mut out, &signature);
        out
    }

    /// An unsecured GeoNetworking packet (as `crate::gn::wrap_cam` makes) secured: the Basic
    /// header says so, and the rest becomes the signed payload.
    pub fn secure_gn(
        &self,
        unsecured: &[u8],
        generated_its_us: u64,
        with_certificate: bool,
    ) -> Option<Vec<u8>> {
        if unsecured.len() < BASIC_BYTES || unsecured[0] & 0x0f != BASIC_NEXT_COMMON {
            return None;
        }
        let mut out = unsecured[..BASIC_BYTES].to_vec();
        out[0] = (out[0] & 0xf0) | BASIC_NEXT_SECURED;
        out.extend(self.sign(
            &unsecured[BASIC_BYTES..],
            PSID_CAM,
            generated_its_us,
            with_certificate,
        ));
        Some(out)
    }
}
