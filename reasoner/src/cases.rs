//! Hand-written scenes: a human's recent speeds and what it said, turned into the stream of
//! scene frames the Reasoner would have seen, with a person's labels of intent and style.
//! The labelled set (`data/reasoner/labelled_scenes.json`) measures what the model can do.

use ipc_schema::mirror::SceneFrameJson;
use ipc_schema::{
    ConflictData, ConflictKind, DrivingStyle, HvIntent, MetaAction, ScenarioKind, SceneFrame,
    TTCP_NEVER_S, VehicleRole, VehicleState,
};
use serde::{Deserialize, Serialize};

/// The labelled scenes shipped with the project.
pub const LABELLED_SCENES: &str = include_str!("../../data/reasoner/labelled_scenes.json");

/// Frame interval of the reconstructed stream.
pub const CASE_DT_S: f64 = 0.1;
const MAX_HISTORY: usize = 100;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseVehicle {
    /// Arc length to the conflict point now.
    pub distance_m: f64,
    /// Speeds at 10 Hz, oldest first; the last is now. One value: constant speed.
    pub speeds_mps: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseLabel {
    pub intent: HvIntent,
    pub style: DrivingStyle,
    pub action: MetaAction,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneCase {
    pub id: String,
    pub scenario: ScenarioKind,
    pub av: CaseVehicle,
    pub hv: CaseVehicle,
    #[serde(default)]
    pub instruction: Option<String>,
    #[serde(default)]
    pub label: Option<CaseLabel>,
    #[serde(default)]
    pub note: String,
}

#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    #[error("scene case {id}: {detail}")]
    Invalid { id: String, detail: String },
    #[error("scene cases: {0}")]
    Json(#[from] serde_json::Error),
    #[error("neither a scene frame, a list of frames nor scene cases: {0}")]
    NotAScene(serde_json::Error),
    #[error("scene frame: {0}")]
    Frame(#[from] ipc_schema::SchemaError),
}

/// One stream of frames to reason over: a scene file's frames or one case's reconstruction.
#[derive(Clone, Debug)]
pub struct SceneStream {
    pub id: String,
    /// Oldest first; the Reasoner is asked on the last.
    pub frames: Vec<SceneFrame>,
    pub instruction: Option<String>,
    pub case: Option<SceneCase>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum SceneInput {
    Cases(Vec<SceneCase>),
    Case(Box<SceneCase>),
    Frames(Vec<SceneFrameJson>),
    Frame(Box<SceneFrameJson>),
}

/// The streams in a scene file: a scene frame (JSON mirror), a list of frames oldest first,
/// one scene case or a list of them (cases through the checked parser, so bad values are named).
pub fn read_scene_input(text: &str) -> Result<Vec<SceneStream>, CaseError> {
    let input: SceneInput = serde_json::from_str(text).map_err(CaseError::NotAScene)?;
    let frames = |list: Vec<SceneFrameJson>| -> Result<Vec<SceneFrame>, CaseError> {
        Ok(list
            .iter()
            .map(SceneFrame::try_from)
            .collect::<Result<_, _>>()?)
    };
    let of_frames = |frames: Vec<SceneFrame>| SceneStream {
        id: "scene".into(),
        frames,
        instruction: None,
        case: None,
    };
    let cases = match input {
        SceneInput::Frame(f) => return Ok(vec![of_frames(frames(vec![*f])?)]),
        SceneInput::Frames(list) => return Ok(vec![of_frames(frames(list)?)]),
        SceneInput::Case(c) => vec![*c],
        SceneInput::Cases(cases) => cases,
    };
    Ok(parse_cases(&serde_json::to_string(&cases)?)?
        .into_iter()
        .map(|c| SceneStream {
            id: c.id.clone(),
            frames: c.frames(),
            instruction: c.instruction.clone(),
            case: Some(c),
        })
        .collect())
}

pub fn parse_cases(text: &str) -> Result<Vec<SceneCase>, CaseError> {
    let cases: Vec<SceneCase> = serde_json::from_str(text)?;
    for c in &cases {
        c.check()?;
    }
    Ok(cases)
}

/// The angle between the two approaches, by scenario.
fn approach_angle_rad(s: ScenarioKind) -> (f64, ConflictKind) {
    match s {
        ScenarioKind::Intersection => (std::f64::consts::FRAC_PI_2, ConflictKind::Crossing),
        ScenarioKind::Roundabout => (std::f64::consts::FRAC_PI_4, ConflictKind::Merging),
        ScenarioKind::Merge => (20f64.to_radians(), ConflictKind::Merging),
    }
}

fn ttcp(distance_m: f64, speed_mps: f64) -> f64 {
    if distance_m < 0.0 {
        0.0
    } else if speed_mps > 0.1 {
        distance_m / speed_mps
    } else {
        TTCP_NEVER_S
    }
}

impl SceneCase {
    fn check(&self) -> Result<(), CaseError> {
        let bad = |detail: String| CaseError::Invalid {
            id: self.id.clone(),
            detail,
        };
        for (who, v) in [("av", &self.av), ("hv", &self.hv)] {
            if v.speeds_mps.is_empty() || v.speeds_mps.len() > MAX_HISTORY {
                return Err(bad(format!(
                    "{who}.speeds_mps needs 1 to {MAX_HISTORY} values"
                )));
            }
            if !v.distance_m.is_finite() || v.speeds_mps.iter().any(|s| !s.is_finite() || *s < 0.0)
            {
                return Err(bad(format!(
                    "{who}: distances and speeds must be finite, speeds >= 0"
                )));
            }
        }
        Ok(())
    }

    /// The frames the Reasoner would have seen, oldest first (AV id 0, human id 1).
    pub fn frames(&self) -> Vec<SceneFrame> {
        let n = self.av.speeds_mps.len().max(self.hv.speeds_mps.len());
        let (angle, kind) = approach_angle_rad(self.scenario);
        // Distances back in time: today's distance plus what was driven since.
        let track = |v: &CaseVehicle| -> Vec<(f64, f64)> {
            let speeds: Vec<f64> = (0..n)
                .map(|i| {
                    let offset = n - v.speeds_mps.len();
                    v.speeds_mps[i.saturating_sub(offset).min(v.speeds_mps.len() - 1)]
                })
                .collect();
            let mut out = vec![(0.0, 0.0); n];
            let mut d = v.distance_m;
            for i in (0..n).rev() {
                out[i] = (d, speeds[i]);
                if i > 0 {
                    d += 0.5 * (speeds[i] + speeds[i - 1]) * CASE_DT_S;
                }
            }
            out
        };
        let av = track(&self.av);
        let hv = track(&self.hv);
        (0..n)
            .map(|i| {
                let (d_av, v_av) = av[i];
                let (d_hv, v_hv) = hv[i];
                // The AV drives north towards the conflict point at the origin; the human
                // comes in at `angle` to it.
                let mut ego = VehicleState::new(0, VehicleRole::Av, "av");
                ego.position_y_m = -d_av;
                ego.heading_rad = std::f64::consts::FRAC_PI_2;
                ego.speed_mps = v_av;
                ego.distance_to_destination_m = d_av + 30.0;
                let mut other = VehicleState::new(1, VehicleRole::Hv, "hv");
                let heading = std::f64::consts::FRAC_PI_2 - angle;
                other.position_x_m = -d_hv * heading.cos();
                other.position_y_m = -d_hv * heading.sin();
                other.heading_rad = heading;
                other.speed_mps = v_hv;
                other.distance_to_destination_m = d_hv + 30.0;
                if i > 0 {
                    other.acceleration_mps2 = (v_hv - hv[i - 1].1) / CASE_DT_S;
                }
                let mut conflict = ConflictData::none(1);
                conflict.set_kind(kind);
                conflict.ego_distance_to_conflict_m = d_av;
                conflict.other_distance_to_conflict_m = d_hv;
                conflict.ego_ttcp_s = ttcp(d_av, v_av);
                conflict.other_ttcp_s = ttcp(d_hv, v_hv);
                conflict.delta_ttcp_s = conflict.other_ttcp_s - conflict.ego_ttcp_s;
                let mut frame = SceneFrame::new(self.scenario, ego);
                frame.header.sequence = i as u64;
                frame.header.stamp_ns = (i as f64 * CASE_DT_S * 1e9).round() as u64;
                // One human and no more: push_other cannot fail.
                let _ = frame.push_other(other, conflict);
                frame
            })
            .collect()
    }
}
