//! GeoNetworking (EN 302 636-4-1) and BTP-B (EN 302 636-5-1) headers in front of a CAM, as an
//! OBU forwards it: Basic header, unsecured Common header, single-hop broadcast extended
//! header with the sender's long position vector, BTP-B to port 2001 (CAM). Written here from
//! the standards' byte layouts so the simulated radio can send what a real one receives;
//! decoding stays `c-its-parser`'s, which cross-checks this encoder in the tests.

use super::cam::CamReport;

/// GeoNetworking protocol version of EN 302 636-4-1 v1.3.1 and later.
const GN_VERSION: u8 = 1;
/// Basic header "next header": common header, unsecured.
const NEXT_AFTER_BASIC_COMMON: u8 = 1;
/// Common header "next header": BTP-B.
const NEXT_AFTER_COMMON_BTP_B: u8 = 2;
/// Header type TSB (5), subtype single-hop broadcast (0).
const HEADER_TYPE_SHB: u8 = 0x50;
/// Lifetime 1 s: multiplier 1, base 1 s.
const LIFETIME_1_S: u8 = (1 << 2) | 1;
/// BTP-B destination port of CAMs (ETSI TS 103 248).
pub const CAM_PORT: u16 = 2001;
const BASIC_BYTES: usize = 4;
const COMMON_BYTES: usize = 8;
const SHB_BYTES: usize = 28;
const BTP_B_BYTES: usize = 4;

/// `cam` (UPER bytes of `report`) behind GeoNetworking SHB and BTP-B headers.
pub fn wrap_cam(cam: &[u8], report: &CamReport, its_ms: u64) -> Vec<u8> {
    let payload_len = (BTP_B_BYTES + cam.len()) as u16;
    let mut out =
        Vec::with_capacity(BASIC_BYTES + COMMON_BYTES + SHB_BYTES + BTP_B_BYTES + cam.len());
    // Basic header.
    out.extend_from_slice(&[
        (GN_VERSION << 4) | NEXT_AFTER_BASIC_COMMON,
        0,
        LIFETIME_1_S,
        1,
    ]);
    // Common header: BTP-B next, SHB, traffic class 2, mobile, payload length, max hop 1.
    out.extend_from_slice(&[NEXT_AFTER_COMMON_BTP_B << 4, HEADER_TYPE_SHB, 0x02, 0x80]);
    out.extend_from_slice(&payload_len.to_be_bytes());
    out.extend_from_slice(&[1, 0]);
    // SHB: long position vector. GN address: manual bit 0, station type, reserved, and a
    // 48-bit id made from the station id (locally administered).
    let address_head: u16 = (u16::from(report.station_type) & 0x1f) << 10;
    out.extend_from_slice(&address_head.to_be_bytes());
    out.extend_from_slice(&[0x02, 0x00]);
    out.extend_from_slice(&report.station_id.to_be_bytes());
    out.extend_from_slice(&((its_ms % (1u64 << 32)) as u32).to_be_bytes());
    out.extend_from_slice(&((report.latitude_deg * 1e7).round() as i32).to_be_bytes());
    out.extend_from_slice(&((report.longitude_deg * 1e7).round() as i32).to_be_bytes());
    // Position accuracy indicator 0, speed in 0.01 m/s (15-bit signed).
    let speed = (report.speed_mps.unwrap_or(0.0) * 100.0)
        .round()
        .clamp(0.0, 16_383.0) as u16;
    out.extend_from_slice(&(speed & 0x7fff).to_be_bytes());
    let heading = (report.heading_deg.unwrap_or(0.0) * 10.0)
        .round()
        .clamp(0.0, 3_599.0) as u16;
    out.extend_from_slice(&heading.to_be_bytes());
    out.extend_from_slice(&[0, 0, 0, 0]);
    // BTP-B: destination port, destination port info.
    out.extend_from_slice(&CAM_PORT.to_be_bytes());
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(cam);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cam::{self, STATION_TYPE_PASSENGER_CAR, TurnSignal};
    use crate::{GateLimits, HeaderMode, Packet, PacketGate, generation_delta_time};

    const NOW: u64 = 700_000_000_000;

    fn report() -> CamReport {
        CamReport {
            station_id: 0x0102_0304,
            station_type: STATION_TYPE_PASSENGER_CAR,
            generation_delta_time_ms: generation_delta_time(NOW),
            latitude_deg: 31.2856,
            longitude_deg: 121.2148,
            heading_deg: Some(12.5),
            speed_mps: Some(6.5),
            longitudinal_accel_mps2: Some(0.5),
            length_m: 4.0,
            width_m: 2.0,
            turn_signal: Some(TurnSignal::Right),
        }
    }

    #[test]
    fn the_parser_reads_our_headers() {
        let bare = cam::encode(&report()).expect("encode");
        let wrapped = wrap_cam(&bare, &report(), NOW);
        let decoded = cam::decode(&wrapped, c_its_parser::Headers::GnBtp).expect("GN + BTP");
        assert_eq!(
            decoded,
            cam::decode(&bare, c_its_parser::Headers::None).expect("bare")
        );
    }

    #[test]
    fn the_gate_takes_both_framings_in_auto_mode() {
        let bare = cam::encode(&report()).expect("encode");
        let wrapped = wrap_cam(&bare, &report(), NOW);
        let mut auto = PacketGate::new(GateLimits::default(), HeaderMode::Auto);
        assert!(matches!(auto.admit(&wrapped, NOW), Ok(Packet::Cam { .. })));
        let mut gn = PacketGate::new(GateLimits::default(), HeaderMode::GnBtp);
        assert!(matches!(gn.admit(&wrapped, NOW), Ok(Packet::Cam { .. })));
        let mut none = PacketGate::new(GateLimits::default(), HeaderMode::None);
        assert!(
            none.admit(&wrapped, NOW).is_err(),
            "bare mode refuses headers"
        );
    }
}
