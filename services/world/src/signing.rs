//! The simulated radio's signatures, for perception's secured mode: an authority from
//! `world.sign_with` and one ticket per vehicle, derived from it. A CAM carries the whole
//! ticket at most once a second and names it by digest in between (ETSI TS 103 097's
//! practice); instructions carry it always.

use std::collections::HashMap;
use std::time::{Duration, Instant};
use v2v::security::{Authority, PSID_INSTRUCTION, Ticket};

/// How often a station's CAM carries its whole ticket.
const CERTIFICATE_PERIOD: Duration = Duration::from_secs(1);
pub struct Signing {
    authority: Authority,
    tickets: HashMap<u32, (Ticket, Option<Instant>)>,
}

impl Signing {
    /// The simulated fleet's authority of the secret in `path`.
    pub fn open(path: &std::path::Path) -> Result<Self, String> {
        let secret = Authority::read_secret(path)?;
        let authority = Authority::simulated_fleet(&secret)
            .ok_or_else(|| format!("{}: not a P-256 secret", path.display()))?;
        Ok(Self {
            authority,
            tickets: HashMap::new(),
        })
    }

    fn ticket(&mut self, station: u32) -> Option<&mut (Ticket, Option<Instant>)> {
        if !self.tickets.contains_key(&station) {
            let ticket = self.authority.ticket_for_station(station)?;
            self.tickets.insert(station, (ticket, None));
        }
        self.tickets.get_mut(&station)
    }

    /// `unsecured` (a GeoNetworking CAM of `station`) secured.
    pub fn cam(&mut self, station: u32, unsecured: &[u8], its_ms: u64) -> Option<Vec<u8>> {
        let (ticket, last_certificate) = self.ticket(station)?;
        let with_certificate = last_certificate.is_none_or(|t| t.elapsed() >= CERTIFICATE_PERIOD);
        if with_certificate {
            *last_certificate = Some(Instant::now());
        }
        ticket.secure_gn(unsecured, its_ms * 1_000, with_certificate)
    }

    /// An instruction message of `station`, signed.
    pub fn instruction(&mut self, station: u32, message: &[u8], its_ms: u64) -> Option<Vec<u8>> {
        let (ticket, _) = self.ticket(station)?;
        Some(ticket.sign(message, PSID_INSTRUCTION, its_ms * 1_000, true))
    }
}
