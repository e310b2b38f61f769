//! ETSI CAM (EN 302 637-2 v1.4.1, UPER) to and from the few quantities perception uses.
//! Encoding and decoding are `c-its-parser`'s; this module only maps units and ranges.

use c_its_parser::standards::cam_1_4_1::cam_pdu_descriptions as cam;
use c_its_parser::standards::cdd_1_3_1_1::its_container as cdd;
use c_its_parser::{EncodingRules, Headers, ItsMessage};

/// ItsPduHeader protocol version of CAM v1.4.1 and the CAM message id.
const CAM_PROTOCOL_VERSION: u8 = 2;
const CAM_MESSAGE_ID: u8 = 2;
/// StationType `passengerCar`.
pub const STATION_TYPE_PASSENGER_CAR: u8 = 5;
const HEADING_UNAVAILABLE: u16 = 3601;
const SPEED_UNAVAILABLE: u16 = 16383;
const ACCEL_UNAVAILABLE: i16 = 161;
/// ExteriorLights bit positions (CDD).
const LEFT_TURN_SIGNAL_BIT: usize = 2;
const RIGHT_TURN_SIGNAL_BIT: usize = 3;

/// Which turn signal a vehicle shows (the CAM's low-frequency container).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TurnSignal {
    None,
    Left,
    Right,
}

/// What a CAM tells perception about one vehicle, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CamReport {
    pub station_id: u32,
    pub station_type: u8,
    /// TimestampIts modulo 65 536 ms when the CAM's data was taken.
    pub generation_delta_time_ms: u16,
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// Degrees clockwise from north; `None` when the sender had none.
    pub heading_deg: Option<f64>,
    pub speed_mps: Option<f64>,
    pub longitudinal_accel_mps2: Option<f64>,
    pub length_m: f64,
    pub width_m: f64,
    /// `None` when the CAM carried no low-frequency container.
    pub turn_signal: Option<TurnSignal>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CamError {
    #[error("not a decodable ITS message: {0}")]
    Decode(String),
    #[error("an ITS message that is not a CAM")]
    NotCam,
    #[error("a CAM from a road-side unit, without a vehicle container")]
    NoVehicleContainer,
    #[error("CAM field {field} out of range: {value}")]
    OutOfRange { field: &'static str, value: f64 },
    #[error("encoding a CAM: {0}")]
    Encode(String),
}

fn clamp_round(value: f64, scale: f64, min: i64, max: i64) -> i64 {
    ((value * scale).round() as i64).clamp(min, max)
}

// Kept whole: builds the CAM's nested ASN.1 containers in the standard's field order, in one place.
/// UPER bytes of a CAM without GeoNetworking/BTP headers.
pub fn encode(report: &CamReport) -> Result<Vec<u8>, CamError> {
    let position = cdd::ReferencePosition::new(
        cdd::Latitude(clamp_round(report.latitude_deg, 1e7, -900_000_000, 900_000_000) as i32),
        cdd::Longitude(
            clamp_round(report.longitude_deg, 1e7, -1_800_000_000, 1_800_000_000) as i32,
        ),
        cdd::PosConfidenceEllipse::new(
            cdd::SemiAxisLength(50),
            cdd::SemiAxisLength(50),
            cdd::HeadingValue(0),
        ),
        cdd::Altitude::new(
            cdd::AltitudeValue(800_001),
            cdd::AltitudeConfidence::unavailable,
        ),
    );
    let heading = report.heading_deg.map_or(HEADING_UNAVAILABLE, |h| {
        clamp_round(h.rem_euclid(360.0), 10.0, 0, 3599) as u16
    });
    let speed = report.speed_mps.map_or(SPEED_UNAVAILABLE, |s| {
        clamp_round(s, 100.0, 0, 16_382) as u16
    });
    let accel = report
        .longitudinal_accel_mps2
        .map_or(ACCEL_UNAVAILABLE, |a| {
            clamp_round(a, 10.0, -160, 160) as i16
        });
    let high_frequency = cam::BasicVehicleContainerHighFrequency::new(
        cdd::Heading::new(cdd::HeadingValue(heading), cdd::HeadingConfidence(10)),
        cdd::Speed::new(cdd::SpeedValue(speed), cdd::SpeedConfidence(5)),
        cdd::DriveDirection::forward,
        cdd::VehicleLength::new(
            cdd::VehicleLengthValue(clamp_round(report.length_m, 10.0, 1, 1022) as u16),
            cdd::VehicleLengthConfidenceIndication::noTrailerPresent,
        ),
        cdd::VehicleWidth(clamp_round(report.width_m, 10.0, 1, 61) as u8),
        cdd::LongitudinalAcceleration::new(
            cdd::LongitudinalAccelerationValue(accel),
            cdd::AccelerationConfidence(5),
        ),
        cdd::Curvature::new(
            cdd::CurvatureValue(1023),
            cdd::CurvatureConfidence::unavailable,
        ),
        cdd::CurvatureCalculationMode::unavailable,
        cdd::YawRate::new(
            cdd::YawRateValue(32767),
            cdd::YawRateConfidence::unavailable,
        ),
        None,
        None,
        None,
        None,
        None,
        None,
        None,
    );
    let low_frequency = report.turn_signal.map(|signal| {
        let mut lights = cdd::ExteriorLights(Default::default());
        lights
            .0
            .set(LEFT_TURN_SIGNAL_BIT, signal == TurnSignal::Left);
        lights
            .0
            .set(RIGHT_TURN_SIGNAL_BIT, signal == TurnSignal::Right);
        cam::LowFrequencyContainer::basicVehicleContainerLowFrequency(
            cam::BasicVehicleContainerLowFrequency::new(
                cdd::VehicleRole::default,
                lights,
                cdd::PathHistory(Vec::new()),
            ),
        )
    });
    let message = cam::CAM::new(
        cdd::ItsPduHeader::new(
            CAM_PROTOCOL_VERSION,
            CAM_MESSAGE_ID,
            cdd::StationID(report.station_id),
        ),
        cam::CoopAwareness::new(
            cam::GenerationDeltaTime(report.generation_delta_time_ms),
            cam::CamParameters::new(
                cam::BasicContainer::new(cdd::StationType(report.station_type), position),
                cam::HighFrequencyContainer::basicVehicleContainerHighFrequency(high_frequency),
                low_frequency,
                None,
            ),
        ),
    );
    ItsMessage::Cam {
        geonetworking: None,
        transport: None,
        etsi: Box::new(message),
    }
    .encode(EncodingRules::UPER)
    .map_err(CamError::Encode)
}

/// The report of a CAM, with or without GeoNetworking/BTP headers in front of it.
pub fn decode(bytes: &[u8], headers: Headers) -> Result<CamReport, CamError> {
    let message = c_its_parser::de::decode(bytes, headers).map_err(CamError::Decode)?;
    #[allow(unreachable_patterns)]
    let etsi = match message {
        ItsMessage::Cam { etsi, .. } => etsi,
        _ => return Err(CamError::NotCam),
    };
    let parameters = &etsi.cam.cam_parameters;
    #[allow(unreachable_patterns)]
    let hf = match &parameters.high_frequency_container {
        cam::HighFrequencyContainer::basicVehicleContainerHighFrequency(hf) => hf,
        _ => return Err(CamError::NoVehicleContainer),
    };
    let position = &parameters.basic_container.reference_position;
    let latitude_deg = f64::from(position.latitude.0) / 1e7;
    let longitude_deg = f64::from(position.longitude.0) / 1e7;
    if latitude_deg.abs() > 90.0 {
        return Err(CamError::OutOfRange {
            field: "latitude",
            value: latitude_deg,
        });
    }
    if longitude_deg.abs() > 180.0 {
        return Err(CamError::OutOfRange {
            field: "longitude",
            value: longitude_deg,
        });
    }
    let heading = hf.heading.heading_value.0;
    let speed = hf.speed.speed_value.0;
    let accel = hf
        .longitudinal_acceleration
        .longitudinal_acceleration_value
        .0;
    #[allow(unreachable_patterns)]
    let turn_signal = match &parameters.low_frequency_container {
        Some(cam::LowFrequencyContainer::basicVehicleContainerLowFrequency(lf)) => {
            let left = lf
                .exterior_lights
                .0
                .get(LEFT_TURN_SIGNAL_BIT)
                .is_some_and(|b| *b);
            let right = lf
                .exterior_lights
                .0
                .get(RIGHT_TURN_SIGNAL_BIT)
                .is_some_and(|b| *b);
            Some(match (left, right) {
                (true, false) => TurnSignal::Left,
                (false, true) => TurnSignal::Right,
                // Both on is the hazard warning: no turn intention.
                _ => TurnSignal::None,
            })
        }
        _ => None,
    };
    Ok(CamReport {
        station_id: etsi.header.station_id.0,
        station_type: parameters.basic_container.station_type.0,
        generation_delta_time_ms: etsi.cam.generation_delta_time.0,
        latitude_deg,
        longitude_deg,
        heading_deg: (heading < 3600).then(|| f64::from(heading) / 10.0),
        speed_mps: (speed < SPEED_UNAVAILABLE).then(|| f64::from(speed) / 100.0),
        longitudinal_accel_mps2: (accel.abs() <= 160).then(|| f64::from(accel) / 10.0),
        length_m: f64::from(hf.vehicle_length.vehicle_length_value.0) / 10.0,
        width_m: f64::from(hf.vehicle_width.0) / 10.0,
        turn_signal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> CamReport {
        CamReport {
            station_id: 4242,
            station_type: STATION_TYPE_PASSENGER_CAR,
            generation_delta_time_ms: 65_000,
            latitude_deg: 31.285_612_3,
            longitude_deg: 121.214_876_5,
            heading_deg: Some(271.3),
            speed_mps: Some(7.25),
            longitudinal_accel_mps2: Some(-1.5),
            length_m: 4.0,
            width_m: 2.0,
            turn_signal: Some(TurnSignal::Left),
        }
    }

    #[test]
    fn a_cam_round_trips_to_its_resolution() {
        let bytes = encode(&report()).expect("encode");
        let back = decode(&bytes, Headers::None).expect("decode");
        let r = report();
        assert_eq!(back.station_id, r.station_id);
        assert_eq!(back.generation_delta_time_ms, r.generation_delta_time_ms);
        assert!((back.latitude_deg - r.latitude_deg).abs() < 1e-7);
        assert!((back.longitude_deg - r.longitude_deg).abs() < 1e-7);
        assert!((back.heading_deg.expect("heading") - 271.3).abs() < 0.051);
        assert!((back.speed_mps.expect("speed") - 7.25).abs() < 0.006);
        assert!((back.longitudinal_accel_mps2.expect("accel") + 1.5).abs() < 0.051);
        assert_eq!(back.turn_signal, Some(TurnSignal::Left));
        assert!((back.length_m - 4.0).abs() < 1e-9 && (back.width_m - 2.0).abs() < 1e-9);
    }

    #[test]
    fn unavailable_fields_stay_unavailable() {
        let mut r = report();
        r.heading_deg = None;
        r.speed_mps = None;
        r.longitudinal_accel_mps2 = None;
        r.turn_signal = None;
        let back = decode(&encode(&r).expect("encode"), Headers::None).expect("decode");
        assert_eq!(back.heading_deg, None);
        assert_eq!(back.speed_mps, None);
        assert_eq!(back.longitudinal_accel_mps2, None);
        assert_eq!(back.turn_signal, None);
    }

    #[test]
    fn truncated_cams_are_errors() {
        let bytes = encode(&report()).expect("encode");
        for cut in 0..bytes.len() {
            assert!(
                decode(&bytes[..cut], Headers::None).is_err(),
                "cut at {cut}"
            );
        }
    }
}
