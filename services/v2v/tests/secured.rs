//! Secured mode end to end inside the gate: tickets and authorities made here with real P-256
//! keys, packets encoded by `v2v::security` and decoded by the `geonetworking` crate, every
//! forgery dropped and counted.

use stack::config::{GateLimits, HeaderMode};
use v2v::cam::{self, CamReport, STATION_TYPE_PASSENGER_CAR, TurnSignal};
use v2v::instruction::InstructionMessage;
use v2v::security::{Authority, PSID_INSTRUCTION, Ticket, TrustStore, Unverified};
use v2v::{Dropped, Packet, PacketGate, generation_delta_time};

const NOW: u64 = 700_000_000_000;
const START_S: u32 = (NOW / 1_000) as u32 - 3_600;

fn secret(n: u8) -> [u8; 32] {
    let mut s = [7u8; 32];
    s[31] = n;
    s
}

fn authority(n: u8) -> Authority {
    Authority::new(&secret(n), "test-root", START_S, 24).expect("authority")
}

fn ticket(authority: &Authority, n: u8) -> Ticket {
    authority
        .issue(&secret(100 + n), START_S, 24)
        .expect("ticket")
}

fn report(station: u32, its_ms: u64) -> CamReport {
    CamReport {
        station_id: station,
        station_type: STATION_TYPE_PASSENGER_CAR,
        generation_delta_time_ms: generation_delta_time(its_ms),
        latitude_deg: 31.2856,
        longitude_deg: 121.2148,
        heading_deg: Some(90.0),
        speed_mps: Some(5.0),
        longitudinal_accel_mps2: Some(0.0),
        length_m: 4.0,
        width_m: 2.0,
        turn_signal: Some(TurnSignal::None),
    }
}

/// Station `station`'s CAM generated at `its_ms`, secured by `ticket`.
fn signed_cam(ticket: &Ticket, station: u32, its_ms: u64, with_certificate: bool) -> Vec<u8> {
    let r = report(station, its_ms);
    let bare = cam::encode(&r).expect("encode");
    let unsecured = v2v::gn::wrap_cam(&bare, &r, its_ms);
    ticket
        .secure_gn(&unsecured, its_ms * 1_000, with_certificate)
        .expect("secure")
}

fn said(station: u32, sequence: u32, its_ms: u64) -> Vec<u8> {
    InstructionMessage {
        sender_station_id: station,
        sequence,
        spoken_at_its_ms: its_ms,
        text: "after you".into(),
    }
    .encode()
    .expect("encode")
}

fn signed_said(ticket: &Ticket, station: u32, sequence: u32, its_ms: u64) -> Vec<u8> {
    ticket.sign(
        &said(station, sequence, its_ms),
        PSID_INSTRUCTION,
        its_ms * 1_000,
        true,
    )
}

fn gate(trusted: &[&Authority]) -> PacketGate {
    let mut store = TrustStore::default();
    for a in trusted {
        store.trust(a.certificate()).expect("trust");
    }
    PacketGate::new(GateLimits::default(), HeaderMode::Auto).secured(store)
}

fn unverified(result: Result<Packet, Dropped>) -> Option<Unverified> {
    match result {
        Err(Dropped::Unverified(why)) => Some(why),
        _ => None,
    }
}

#[test]
fn a_signed_cam_passes_as_its_unsecured_self() {
    let root = authority(1);
    let t = ticket(&root, 1);
    let mut g = gate(&[&root]);
    match g.admit(&signed_cam(&t, 7, NOW - 20, true), NOW) {
        Ok(Packet::Cam { report: r, age_ms }) => {
            let expected = cam::decode(
                &cam::encode(&report(7, NOW - 20)).expect("encode"),
                c_its_parser::Headers::None,
            )
            .expect("decode");
            assert_eq!(r, expected);
            assert_eq!(age_ms, 20);
        }
        other => panic!("{other:?}"),
    }
    // Once its certificate was seen, the ticket may sign by digest alone.
    assert!(
        g.admit(&signed_cam(&t, 7, NOW + 80, false), NOW + 100)
            .is_ok()
    );
    assert_eq!(g.counters.cams, 2);
}

#[test]
fn a_wrongly_signed_cam_is_dropped_and_counted() {
    let root = authority(1);
    let t = ticket(&root, 1);
    let mut g = gate(&[&root]);
    let good = signed_cam(&t, 7, NOW, true);
    // A bit flipped in the signature, and one in the CAM it covers.
    let mut bad_signature = good.clone();
    let last = bad_signature.len() - 1;
    bad_signature[last] ^= 0x01;
    assert_eq!(
        unverified(g.admit(&bad_signature, NOW)),
        Some(Unverified::BadSignature)
    );
    let mut changed_cam = good.clone();
    changed_cam[60] ^= 0x10;
    assert!(unverified(g.admit(&changed_cam, NOW)).is_some());
    assert_eq!(g.counters.unverified, 2);
    assert_eq!(g.counters.cams, 0);
    assert!(g.admit(&good, NOW).is_ok(), "the real one still passes");
}

#[test]
fn unsigned_packets_do_not_pass_in_secured_mode() {
    let root = authority(1);
    let mut g = gate(&[&root]);
    let r = report(7, NOW);
    let bare = cam::encode(&r).expect("encode");
    let unsecured_gn = v2v::gn::wrap_cam(&bare, &r, NOW);
    for packet in [bare, unsecured_gn, said(7, 1, NOW)] {
        assert_eq!(
            unverified(g.admit(&packet, NOW)),
            Some(Unverified::NotSigned)
        );
    }
    assert_eq!(g.counters.unsigned, 3);
}

#[test]
fn tickets_of_other_authorities_unknown_digests_and_expired_tickets_are_refused() {
    let root = authority(1);
    let stranger = authority(2);
    let mut g = gate(&[&root]);
    let foreign = ticket(&stranger, 1);
    assert!(matches!(
        unverified(g.admit(&signed_cam(&foreign, 7, NOW, true), NOW)),
        Some(Unverified::UntrustedIssuer(_))
    ));
    let unseen = ticket(&root, 2);
    assert!(matches!(
        unverified(g.admit(&signed_cam(&unseen, 8, NOW, false), NOW)),
        Some(Unverified::UnknownSigner(_))
    ));
    let expired = root
        .issue(&secret(120), START_S - 100_000, 1)
        .expect("ticket");
    assert_eq!(
        unverified(g.admit(&signed_cam(&expired, 9, NOW, true), NOW)),
        Some(Unverified::TicketNotValid)
    );
}

#[test]
fn a_recording_replayed_one_wrap_later_is_stale() {
    let root = authority(1);
    let t = ticket(&root, 1);
    let mut g = gate(&[&root]);
    let recorded = signed_cam(&t, 7, NOW, true);
    assert!(g.admit(&recorded, NOW).is_ok());
    // 65.536 s later its generationDeltaTime reads as new; its signed time does not.
    let later = NOW + 65_536;
    assert!(matches!(
        g.admit(&recorded, later),
        Err(Dropped::Stale {
            what: "signed CAM",
            ..
        })
    ));
}

#[test]
fn only_the_ticket_that_signs_a_stations_cams_speaks_for_it() {
    let root = authority(1);
    let (real, forger) = (ticket(&root, 1), ticket(&root, 2));
    let mut g = gate(&[&root]);
    assert!(g.admit(&signed_cam(&real, 7, NOW, true), NOW).is_ok());
    assert!(matches!(
        g.admit(&signed_said(&real, 7, 1, NOW), NOW),
        Ok(Packet::Instruction(_))
    ));
    // A trusted ticket, but not station 7's: neither its words nor its CAMs count as 7's.
    assert!(matches!(
        g.admit(&signed_said(&forger, 7, 2, NOW + 1), NOW + 1),
        Err(Dropped::Spoofed { station: 7 })
    ));
    assert!(matches!(
        g.admit(&signed_cam(&forger, 7, NOW + 50, true), NOW + 50),
        Err(Dropped::Spoofed { station: 7 })
    ));
    // A speaker with no signed CAM at all is no one.
    assert!(matches!(
        g.admit(&signed_said(&forger, 9, 1, NOW + 60), NOW + 60),
        Err(Dropped::Spoofed { station: 9 })
    ));
    assert_eq!(g.counters.unverified, 3);
}

#[test]
fn a_trust_store_file_is_read_and_bad_lines_are_named() {
    let dir = std::env::temp_dir().join(format!("v2v-trust-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let hex = v2v::security::hex(authority(1).certificate());
    let good = dir.join("good.trust");
    std::fs::write(&good, format!("# the test root\n{hex}\n")).expect("write");
    assert_eq!(TrustStore::load(&good).expect("loads").authorities(), 1);
    let bad = dir.join("bad.trust");
    std::fs::write(&bad, format!("{hex}\nzz12\n")).expect("write");
    let e = TrustStore::load(&bad)
        .expect_err("line 2 is not hex")
        .to_string();
    assert!(e.contains("line 2"), "{e}");
    let empty = dir.join("empty.trust");
    std::fs::write(&empty, "# nothing\n").expect("write");
    assert!(TrustStore::load(&empty).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
