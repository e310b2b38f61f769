//! What the scene stream says about each human, in the terms the prompt uses: who reaches the
//! conflict point first and by how much, what the human did over the last seconds, whether it
//! stopped, and the style observer's reading of its motion.
//!
//! The Reasoner process sees scene frames only, so everything here is built from them (no map:
//! the observer runs without stop-line distances, as on the vehicle).

use crate::observer::{Observation, ObserverConfig, StyleBelief, StyleObserver};
use ipc_schema::{ConflictKind, ScenarioKind, SceneFrame, SchemaError, TTCP_NEVER_S};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// How far back "the last seconds" reach.
pub const HISTORY_WINDOW_S: f64 = 2.0;
/// Below this a vehicle counts as stopped.
pub const STOPPED_SPEED_MPS: f64 = 0.5;
/// A human not seen for this long is forgotten.
const FORGET_AFTER_S: f64 = 5.0;
/// Scene stamps further apart than this are not one stream (no acceleration is inferred).
const MAX_STEP_S: f64 = 1.0;

/// The conflict between the AV and the human, as the prompt states it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConflictView {
    pub kind: ConflictKind,
    pub av_distance_m: f64,
    pub hv_distance_m: f64,
    /// `None` when the vehicle would never arrive at its current speed.
    pub av_ttcp_s: Option<f64>,
    pub hv_ttcp_s: Option<f64>,
}

impl ConflictView {
    /// Seconds by which the human arrives before the AV (negative: after it); `None` when
    /// either never arrives.
    pub fn hv_lead_s(&self) -> Option<f64> {
        Some(self.av_ttcp_s? - self.hv_ttcp_s?)
    }
}

/// Everything the Reasoner is told about one human in one scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneEvidence {
    pub scenario: ScenarioKind,
    pub scene_sequence: u64,
    pub hv_vehicle_id: u32,
    pub av_speed_mps: f64,
    pub hv_speed_mps: f64,
    /// `None` when the two paths do not meet (or the conflict is behind both).
    pub conflict: Option<ConflictView>,
    /// Seconds of history behind the figures below (up to [`HISTORY_WINDOW_S`]).
    pub history_s: f64,
    /// Speed now minus speed at the start of the history.
    pub hv_speed_change_mps: f64,
    /// Whether the human was stopped at any time in the history.
    pub hv_stopped_recently: bool,
    /// How long the human has been stopped, up to now (0 when moving).
    pub hv_stopped_for_s: f64,
    /// The observer's belief, once its motion has told anything.
    pub motion: Option<StyleBelief>,
    /// Steps of motion evidence behind [`SceneEvidence::motion`].
    pub motion_steps: u32,
}

#[derive(Clone, Debug)]
struct Sample {
    time_s: f64,
    speed_mps: f64,
}

#[derive(Clone, Debug)]
struct HvTrack {
    id: u32,
    observer: StyleObserver,
    history: VecDeque<Sample>,
    informative_steps: u32,
    last_seen_s: f64,
}

/// Per-human history and style observers, fed every scene frame.
#[derive(Clone, Debug)]
pub struct EvidenceTracker {
    config: ObserverConfig,
    tracks: Vec<HvTrack>,
    previous: Option<SceneFrame>,
}

fn stamp_s(scene: &SceneFrame) -> f64 {
    scene.header.stamp_ns as f64 * 1e-9
}

fn finite_ttcp(t: f64) -> Option<f64> {
    (t.is_finite() && t < TTCP_NEVER_S).then_some(t)
}

impl EvidenceTracker {
    pub fn new(config: ObserverConfig) -> Self {
        Self {
            config,
            tracks: Vec::new(),
            previous: None,
        }
    }

    pub fn config(&self) -> &ObserverConfig {
        &self.config
    }

    /// Takes in the next scene frame. Frames out of order (stamp not after the last) are
    /// ignored rather than corrupting the history.
    pub fn observe(&mut self, scene: &SceneFrame) -> Result<(), SchemaError> {
        let now_s = stamp_s(scene);
        let others = scene.others()?;
        if let Some(previous) = self.previous {
            let dt = now_s - stamp_s(&previous);
            if dt <= 0.0 {
                return Ok(());
            }
            if dt <= MAX_STEP_S {
                let before = previous.others()?;
                for (i, hv_before) in before.iter().enumerate() {
                    let Some(hv_now) = others.iter().find(|o| o.vehicle_id == hv_before.vehicle_id)
                    else {
                        continue;
                    };
                    let accel = (hv_now.speed_mps - hv_before.speed_mps) / dt;
                    let Some(obs) = Observation::from_scene(&previous, i, accel, None, None)?
                    else {
                        continue;
                    };
                    let track = self.track_mut(hv_before.vehicle_id);
                    let before_update = track.observer.posterior();
                    track.observer.update(&obs);
                    if track.observer.posterior() != before_update {
                        track.informative_steps += 1;
                    }
                }
            }
        }
        for hv in others {
            let track = self.track_mut(hv.vehicle_id);
            track.last_seen_s = now_s;
            track.history.push_back(Sample {
                time_s: now_s,
                speed_mps: hv.speed_mps,
            });
            while track
                .history
                .front()
                .is_some_and(|s| now_s - s.time_s > HISTORY_WINDOW_S + 1e-9)
            {
                track.history.pop_front();
            }
        }
        self.tracks
            .retain(|t| now_s - t.last_seen_s <= FORGET_AFTER_S);
        self.previous = Some(*scene);
        Ok(())
    }

    fn track_mut(&mut self, id: u32) -> &mut HvTrack {
        let index = match self.tracks.iter().position(|t| t.id == id) {
            Some(index) => index,
            None => {
                self.tracks.push(HvTrack {
                    id,
                    observer: StyleObserver::new(self.config.clone()),
                    history: VecDeque::new(),
                    informative_steps: 0,
                    last_seen_s: f64::NEG_INFINITY,
                });
                self.tracks.len() - 1
            }
        };
        &mut self.tracks[index]
    }

    /// The observer's belief about human `id`, if it has seen it.
    pub fn belief(&self, id: u32) -> Option<StyleBelief> {
        self.tracks
            .iter()
            .find(|t| t.id == id)
            .map(|t| t.observer.belief())
    }

    /// The evidence about human `hv_vehicle_id` in the last observed scene.
    pub fn evidence(&self, hv_vehicle_id: u32) -> Result<Option<SceneEvidence>, SchemaError> {
        let Some(scene) = &self.previous else {
            return Ok(None);
        };
        let others = scene.others()?;
        let conflicts = scene.conflicts()?;
        let Some(index) = others.iter().position(|o| o.vehicle_id == hv_vehicle_id) else {
            return Ok(None);
        };
        let hv = &others[index];
        let c = &conflicts[index];
        let kind = c.kind()?;
        let passed = c.ego_distance_to_conflict_m < 0.0 && c.other_distance_to_conflict_m < 0.0;
        let conflict = (kind != ConflictKind::None && !passed).then(|| ConflictView {
            kind,
            av_distance_m: c.ego_distance_to_conflict_m,
            hv_distance_m: c.other_distance_to_conflict_m,
            av_ttcp_s: finite_ttcp(c.ego_ttcp_s),
            hv_ttcp_s: finite_ttcp(c.other_ttcp_s),
        });
        let track = self.tracks.iter().find(|t| t.id == hv_vehicle_id);
        let (history_s, speed_change, stopped_recently, stopped_for_s) = match track {
            Some(t) => {
                let first = t.history.front();
                let last = t.history.back();
                let history_s = match (first, last) {
                    (Some(a), Some(b)) => b.time_s - a.time_s,
                    _ => 0.0,
                };
                let change = match first {
                    Some(a) => hv.speed_mps - a.speed_mps,
                    None => 0.0,
                };
                let stopped_recently = t.history.iter().any(|s| s.speed_mps < STOPPED_SPEED_MPS);
                let now_s = stamp_s(scene);
                let stopped_for_s = if hv.speed_mps < STOPPED_SPEED_MPS {
                    let since = t
                        .history
                        .iter()
                        .rev()
                        .take_while(|s| s.speed_mps < STOPPED_SPEED_MPS)
                        .last()
                        .map_or(now_s, |s| s.time_s);
                    now_s - since
                } else {
                    0.0
                };
                (history_s, change, stopped_recently, stopped_for_s)
            }
            None => (0.0, 0.0, hv.speed_mps < STOPPED_SPEED_MPS, 0.0),
        };
        let informative = track.map_or(0, |t| t.informative_steps);
        Ok(Some(SceneEvidence {
            scenario: scene.scenario()?,
            scene_sequence: scene.header.sequence,
            hv_vehicle_id,
            av_speed_mps: scene.ego.speed_mps,
            hv_speed_mps: hv.speed_mps,
            conflict,
            history_s,
            hv_speed_change_mps: speed_change,
            hv_stopped_recently: stopped_recently,
            hv_stopped_for_s: stopped_for_s,
            motion: track
                .filter(|_| informative > 0)
                .map(|t| t.observer.belief()),
            motion_steps: informative,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cases::{CaseVehicle, SceneCase};

    fn case(hv_speeds: Vec<f64>) -> SceneCase {
        SceneCase {
            id: "t".into(),
            scenario: ScenarioKind::Intersection,
            av: CaseVehicle {
                distance_m: 20.0,
                speeds_mps: vec![7.0],
            },
            hv: CaseVehicle {
                distance_m: 18.0,
                speeds_mps: hv_speeds,
            },
            instruction: None,
            label: None,
            note: String::new(),
        }
    }

    fn track(frames: &[SceneFrame]) -> SceneEvidence {
        let mut t = EvidenceTracker::new(ObserverConfig::default());
        for f in frames {
            t.observe(f).expect("observe");
        }
        t.evidence(1).expect("ok").expect("human 1 seen")
    }

    #[test]
    fn history_tells_speed_change_stops_and_who_is_first() {
        let slowing: Vec<f64> = (0..20).map(|i| (6.0 - 0.4 * i as f64).max(0.0)).collect();
        let e = track(&case(slowing).frames());
        assert!(e.hv_speed_change_mps < -5.0, "{e:?}");
        assert!(e.hv_stopped_recently && e.hv_stopped_for_s > 0.0, "{e:?}");
        let c = e.conflict.expect("crossing");
        assert_eq!(c.hv_ttcp_s, None, "a stopped human never arrives");
        let steady = track(&case(vec![9.0; 20]).frames());
        assert!(steady.hv_speed_change_mps.abs() < 1e-9);
        assert!(!steady.hv_stopped_recently);
        let lead = steady
            .conflict
            .expect("crossing")
            .hv_lead_s()
            .expect("both arrive");
        assert!((lead - (20.0 / 7.0 - 18.0 / 9.0)).abs() < 1e-6, "{lead}");
        assert!((steady.history_s - 1.9).abs() < 1e-6);
    }

    #[test]
    fn frames_out_of_order_are_ignored() {
        let frames = case(vec![9.0; 10]).frames();
        let mut t = EvidenceTracker::new(ObserverConfig::default());
        for f in &frames {
            t.observe(f).expect("observe");
        }
        let before = t.evidence(1).expect("ok");
        t.observe(&frames[2]).expect("old frame is not an error");
        assert_eq!(t.evidence(1).expect("ok"), before);
        assert!(t.evidence(99).expect("ok").is_none());
    }
}
