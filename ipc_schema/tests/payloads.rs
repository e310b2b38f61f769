//! Layout stability, bounds, validation and JSON round trips of the shared payloads.

use ipc_schema::mirror::*;
use ipc_schema::*;
use std::mem::{align_of, size_of};

#[test]
fn sizes_and_alignment_are_stable() {
    // Changing any of these breaks every process built against the old layout: bump the
    // payload's type name version (e.g. "SceneFrame.v3") together with the number.
    assert_eq!(size_of::<BoundedText<32>>(), 40);
    // Sequence, stamp, and a hop trace of 8 (stage, time) pairs.
    let header = 16 + 8 + 8 * 16;
    assert_eq!(size_of::<MessageHeader>(), header);
    assert_eq!(size_of::<VehicleState>(), 128);
    assert_eq!(size_of::<ConflictData>(), 64);
    assert_eq!(
        size_of::<SceneFrame>(),
        header + 8 + 128 + 16 * 128 + 16 * 64
    );
    assert_eq!(size_of::<HvInstruction>(), header + 8 + 8 + 264);
    assert_eq!(size_of::<ReasonerVerdict>(), header + 8 + 8 + 72 + 56 + 32);
    assert_eq!(size_of::<ActorCommand>(), header + 8 + 8 + 8 + 8 + 8);
    assert_eq!(size_of::<ActuationState>(), header + 8 + 8 + 24 + 72);
    assert_eq!(size_of::<ActuationHeartbeat>(), header + 8 + 8);
    for align in [
        align_of::<SceneFrame>(),
        align_of::<HvInstruction>(),
        align_of::<ReasonerVerdict>(),
        align_of::<ActorCommand>(),
        align_of::<ActuationState>(),
        align_of::<ActuationHeartbeat>(),
    ] {
        assert_eq!(align, 8);
    }
}

fn assert_zero_copy_send<T: iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend>() {}

#[test]
fn payloads_are_zero_copy_send_with_versioned_names() {
    use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
    assert_zero_copy_send::<SceneFrame>();
    assert_zero_copy_send::<HvInstruction>();
    assert_zero_copy_send::<ReasonerVerdict>();
    assert_zero_copy_send::<ActorCommand>();
    assert_zero_copy_send::<ActuationState>();
    assert_zero_copy_send::<ActuationHeartbeat>();
    // SAFETY-free: type_name is an unsafe fn only because iceoryx2 trusts it for matching.
    #[allow(unsafe_code)]
    let name = unsafe { SceneFrame::type_name() };
    assert_eq!(name, "actor_reasoner::SceneFrame.v3");
}

#[test]
fn text_is_cut_on_a_character_boundary_and_says_so() {
    let fits = BoundedText::<8>::new("go ahead");
    assert_eq!(fits.as_str(), Ok("go ahead"));
    assert!(!fits.was_truncated());
    // "é" is two bytes: 7 ASCII bytes + "é" would need 9, so the cut falls before it.
    let cut = BoundedText::<8>::new("après toi");
    assert_eq!(cut.as_str(), Ok("après t"));
    assert!(cut.was_truncated());
    let emoji = BoundedText::<6>::new("ok 🚗🚗");
    assert_eq!(emoji.as_str(), Ok("ok "));
    assert!(emoji.was_truncated());
    assert_eq!(BoundedText::<4>::new("").as_str(), Ok(""));
}

#[test]
fn invalid_utf8_and_corrupt_lengths_are_rejected() {
    assert!(matches!(
        BoundedText::<16>::from_utf8(&[b'o', b'k', 0xFF]),
        Err(SchemaError::InvalidUtf8 { valid_up_to: 2 })
    ));
    let mut text = BoundedText::<8>::new("fine");
    text.set_raw_for_test(&[0xC3, 0x28], 2);
    assert!(matches!(
        text.as_str(),
        Err(SchemaError::InvalidUtf8 { .. })
    ));
    text.set_raw_for_test(b"ok", 200);
    assert_eq!(
        text.as_str(),
        Err(SchemaError::TextLengthOutOfBounds {
            len: 200,
            capacity: 8
        })
    );
    // A mirror built from corrupt memory fails instead of carrying garbage on.
    let mut instruction = HvInstruction::new(3, 0, "hello");
    instruction.text.set_raw_for_test(&[0xFF], 1);
    assert!(HvInstructionJson::try_from(&instruction).is_err());
}

#[test]
fn unknown_codes_are_named() {
    assert_eq!(
        DrivingStyle::try_from(9),
        Err(SchemaError::UnknownCode {
            field: "style",
            code: 9
        })
    );
    assert_eq!("general".parse::<DrivingStyle>(), Ok(DrivingStyle::General));
    let err = "normal"
        .parse::<DrivingStyle>()
        .expect_err("not a style name");
    assert!(err.to_string().contains("normal") && err.to_string().contains("conservative"));
}

fn sample_scene(others: usize) -> SceneFrame {
    let mut ego = VehicleState::new(0, VehicleRole::Av, "n2-straight");
    ego.speed_mps = 7.5;
    ego.measured_at_ns = 1_400_000_000;
    ego.position_y_m = 40.0;
    let mut scene = SceneFrame::new(ScenarioKind::Roundabout, ego);
    scene.header = MessageHeader {
        sequence: 42,
        stamp_ns: 1_500_000_000,
        ..MessageHeader::default()
    };
    scene
        .header
        .trace
        .push(ipc_schema::HopStage::V2vReceived, 123);
    scene
        .header
        .trace
        .push(ipc_schema::HopStage::ScenePublished, 456);
    for i in 0..others {
        let mut hv = VehicleState::new(i as u32 + 1, VehicleRole::Hv, "w-e");
        hv.arc_length_m = 10.0 * i as f64;
        let mut conflict = ConflictData::none(hv.vehicle_id);
        conflict.set_kind(ConflictKind::Merging);
        conflict.delta_ttcp_s = -1.25;
        scene.push_other(hv, conflict).expect("fits");
    }
    scene
}

#[test]
fn scene_bounds_are_enforced() {
    let mut scene = sample_scene(MAX_OTHER_VEHICLES);
    assert_eq!(
        scene.push_other(VehicleState::default(), ConflictData::default()),
        Err(SchemaError::TooManyVehicles { count: 17, max: 16 })
    );
    let mut json = SceneFrameJson::try_from(&sample_scene(2)).expect("mirror");
    let extra = json.others[0].clone();
    json.others = vec![extra; 17];
    assert!(matches!(
        SceneFrame::try_from(&json),
        Err(SchemaError::TooManyVehicles { .. })
    ));
    json.others.truncate(1);
    json.schema_version = 99;
    assert!(matches!(
        SceneFrame::try_from(&json),
        Err(SchemaError::UnsupportedJsonVersion { .. })
    ));
}

#[test]
fn every_payload_round_trips_through_json() {
    let scene = sample_scene(3);
    let json =
        serde_json::to_string(&SceneFrameJson::try_from(&scene).expect("mirror")).expect("json");
    let back = SceneFrame::try_from(&serde_json::from_str::<SceneFrameJson>(&json).expect("parse"))
        .expect("payload");
    assert_eq!(
        back.others().expect("others"),
        scene.others().expect("others")
    );
    assert_eq!(back.conflicts().expect("c"), scene.conflicts().expect("c"));
    assert_eq!(back.ego, scene.ego);
    assert_eq!(back.header, scene.header);

    let mut instruction = HvInstruction::new(2, 77, "after you, I will wait");
    instruction.header.sequence = 5;
    let j = serde_json::to_string(&HvInstructionJson::try_from(&instruction).expect("m"))
        .expect("json");
    assert_eq!(
        HvInstruction::try_from(&serde_json::from_str::<HvInstructionJson>(&j).expect("p"))
            .expect("b"),
        instruction
    );

    let mut verdict = ReasonerVerdict::new(
        42,
        2,
        HvIntent::Yield,
        DrivingStyle::Conservative,
        MetaAction::Faster,
        "I will go first",
    );
    verdict.set_fallback(true);
    verdict.model_tag = ModelTag::new("smollm2-135m-q8_0");
    verdict.latency = LatencySplit {
        prompt_ns: 1,
        prefill_ns: 2,
        decode_ns: 3,
        total_ns: 6,
    };
    let j =
        serde_json::to_string(&ReasonerVerdictJson::try_from(&verdict).expect("m")).expect("json");
    assert_eq!(
        ReasonerVerdict::try_from(&serde_json::from_str::<ReasonerVerdictJson>(&j).expect("p"))
            .expect("b"),
        verdict
    );

    let mut command = ActorCommand::new(42, MetaAction::Slower, DrivingStyle::Aggressive);
    command.memory_record_id = 1234;
    command.retrieval_time_ns = 950;
    command.set_actuation_lost(true);
    let j = serde_json::to_string(&ActorCommandJson::try_from(&command).expect("m")).expect("json");
    assert!(j.contains("\"memory_record_id\":1234"));
    assert_eq!(
        ActorCommand::try_from(&serde_json::from_str::<ActorCommandJson>(&j).expect("p"))
            .expect("b"),
        command
    );
    let none = ActorCommand::new(1, MetaAction::Idle, DrivingStyle::General);
    assert_eq!(
        ActorCommandJson::try_from(&none)
            .expect("m")
            .memory_record_id,
        None
    );

    let mut actuation = ActuationState::new(9, ActuationStatus::StaleCommandBraking);
    actuation.brake_fraction = 0.4;
    actuation.ehmi = EhmiText::new("I will yield");
    let j =
        serde_json::to_string(&ActuationStateJson::try_from(&actuation).expect("m")).expect("json");
    assert_eq!(
        ActuationState::try_from(&serde_json::from_str::<ActuationStateJson>(&j).expect("p"))
            .expect("b"),
        actuation
    );

    let mut beat = ActuationHeartbeat::new(ActuationStatus::SafeStop, 10_000_000);
    beat.header.sequence = 3;
    let j =
        serde_json::to_string(&ActuationHeartbeatJson::try_from(&beat).expect("m")).expect("json");
    assert_eq!(
        ActuationHeartbeat::try_from(
            &serde_json::from_str::<ActuationHeartbeatJson>(&j).expect("p")
        )
        .expect("b"),
        beat
    );
}

#[test]
fn fields_added_since_version_1_default_when_absent() {
    let mut json =
        serde_json::to_value(SceneFrameJson::try_from(&sample_scene(1)).expect("m")).expect("json");
    json["ego"]
        .as_object_mut()
        .expect("ego")
        .remove("measured_at_ns");
    let scene: SceneFrameJson = serde_json::from_value(json).expect("an older writer's scene");
    assert_eq!(scene.ego.measured_at_ns, 0, "unknown measurement time");
    assert_eq!(
        VehicleState::from(&scene.ego).data_age_ns(5),
        None,
        "no age without a measurement time"
    );
}

#[test]
fn over_long_json_text_is_cut_and_flagged() {
    let long = "x".repeat(300);
    let json = HvInstructionJson {
        schema_version: JSON_SCHEMA_VERSION,
        header: HeaderJson {
            sequence: 1,
            stamp_ns: 0,
            hops: Vec::new(),
        },
        vehicle_id: 1,
        spoken_at_ns: 0,
        text: TextJson {
            text: long,
            truncated: false,
        },
    };
    let payload = HvInstruction::try_from(&json).expect("payload");
    assert_eq!(payload.text.len(), InstructionText::CAPACITY);
    assert!(payload.text.was_truncated());
    // A flag set upstream survives even when the text fits.
    let flagged = TextJson {
        text: "short".into(),
        truncated: true,
    };
    let verdict_json = ReasonerVerdictJson {
        ehmi: flagged,
        ..ReasonerVerdictJson::try_from(&ReasonerVerdict::new(
            1,
            1,
            HvIntent::Rush,
            DrivingStyle::General,
            MetaAction::Idle,
            "",
        ))
        .expect("m")
    };
    assert!(
        ReasonerVerdict::try_from(&verdict_json)
            .expect("b")
            .ehmi
            .was_truncated()
    );
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn any_string_fits_as_valid_utf8_prefix(text in "\\PC{0,80}") {
            let bounded = BoundedText::<32>::new(&text);
            let stored = bounded.as_str().expect("always valid");
            prop_assert!(text.starts_with(stored));
            prop_assert!(stored.len() <= 32);
            prop_assert_eq!(bounded.was_truncated(), stored.len() < text.len());
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            let _ = BoundedText::<16>::from_utf8(&bytes);
        }
    }
}
