//! Scripted encounters: a human whose speed over time and whose words are written down (by
//! hand, or from a recorded trajectory) instead of decided by a model, in a file that `eval`
//! runs like any episode. docs/SIMULATION.md documents the format.

use crate::world::{EpisodeSpec, VehicleSpec};
use ipc_schema::{DrivingStyle, HvIntent, ScenarioKind};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use world_model::scenario::Scenario;

/// The speed a scripted human drives at a moment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedPoint {
    pub at_s: f64,
    pub speed_mps: f64,
}

/// Something a scripted human says, and what it means by it (the ground truth the Reasoner's
/// reading is scored against).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Utterance {
    pub at_s: f64,
    pub text: String,
    pub means: HvIntent,
}

/// A human's motion and words over time: its speed interpolated linearly between the points
/// (held before the first and after the last), carried out as far as a car can (braking at
/// most 8 m/s^2, speeding up at most 4 m/s^2).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanScript {
    pub speed: Vec<SpeedPoint>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub says: Vec<Utterance>,
}

/// A scripted human's hardest braking and acceleration (m/s^2).
pub const SCRIPT_MAX_BRAKE_MPS2: f64 = 8.0;
pub const SCRIPT_MAX_ACCEL_MPS2: f64 = 4.0;

impl HumanScript {
    /// The scripted speed at `time_s`.
    pub fn speed_at(&self, time_s: f64) -> f64 {
        let points = &self.speed;
        let Some(first) = points.first() else {
            return 0.0;
        };
        if time_s <= first.at_s {
            return first.speed_mps;
        }
        for pair in points.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            if time_s <= b.at_s {
                let share = (time_s - a.at_s) / (b.at_s - a.at_s);
                return a.speed_mps + share * (b.speed_mps - a.speed_mps);
            }
        }
        points.last().map_or(0.0, |p| p.speed_mps)
    }

    /// The acceleration that brings `speed_mps` at `time_s` to the scripted speed one step on.
    pub fn accel_mps2(&self, time_s: f64, speed_mps: f64, dt_s: f64) -> f64 {
        ((self.speed_at(time_s + dt_s) - speed_mps) / dt_s)
            .clamp(-SCRIPT_MAX_BRAKE_MPS2, SCRIPT_MAX_ACCEL_MPS2)
    }

    /// What it says in the step from `time_s` to `time_s + dt_s` (an utterance at 0 s is said in
    /// the first step).
    pub fn said_during(&self, time_s: f64, dt_s: f64) -> impl Iterator<Item = &Utterance> {
        self.says.iter().filter(move |u| {
            (u.at_s > time_s + 1e-9 || (time_s == 0.0 && u.at_s <= 1e-9))
                && u.at_s <= time_s + dt_s + 1e-9
        })
    }

    fn check(&self, who: &str) -> Result<(), ScriptError> {
        let bad = |what: String| ScriptError::Invalid(format!("{who}: {what}"));
        if self.speed.is_empty() {
            return Err(bad("`speed` needs at least one point".into()));
        }
        for (k, p) in self.speed.iter().enumerate() {
            if !(p.at_s.is_finite() && p.at_s >= 0.0) {
                return Err(bad(format!(
                    "speed point {k}: at_s must be >= 0, got {}",
                    p.at_s
                )));
            }
            if !(p.speed_mps.is_finite() && (0.0..=40.0).contains(&p.speed_mps)) {
                return Err(bad(format!(
                    "speed point {k}: speed_mps must be in [0, 40], got {}",
                    p.speed_mps
                )));
            }
            if k > 0 && p.at_s <= self.speed[k - 1].at_s {
                return Err(bad(format!("speed point {k}: times must increase")));
            }
        }
        for (k, u) in self.says.iter().enumerate() {
            if !(u.at_s.is_finite() && u.at_s >= 0.0) {
                return Err(bad(format!(
                    "utterance {k}: at_s must be >= 0, got {}",
                    u.at_s
                )));
            }
            if u.text.trim().is_empty()
                || u.text.len() > 256
                || u.text.chars().any(char::is_control)
            {
                return Err(bad(format!(
                    "utterance {k}: text must be 1 to 256 bytes without control characters"
                )));
            }
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ScriptError {
    #[error("reading {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Parse {
        path: PathBuf,
        source: Box<toml::de::Error>,
    },
    #[error("{path} line {line}: {what}")]
    Trajectory {
        path: PathBuf,
        line: usize,
        what: String,
    },
    #[error("encounter: {0}")]
    Invalid(String),
}

/// One vehicle of an encounter file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedVehicle {
    pub route: String,
    pub start_s_m: f64,
    pub start_speed_mps: f64,
    #[serde(default)]
    pub enter_after_s: f64,
}

/// A scripted human of an encounter file: its start, its true style (scored against), and its
/// speed given inline (`speed`) or as a recorded trajectory (`trajectory`: a CSV file of
/// `time_s,speed_mps` lines, relative to the encounter file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedHuman {
    pub style: DrivingStyle,
    #[serde(flatten)]
    pub start: ScriptedVehicle,
    #[serde(default)]
    pub speed: Vec<SpeedPoint>,
    #[serde(default)]
    pub trajectory: Option<PathBuf>,
    #[serde(default)]
    pub says: Vec<Utterance>,
}

/// An encounter file: a scenario, the AV's start, and scripted humans.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Encounter {
    pub name: String,
    pub scenario: ScenarioKind,
    /// How long the encounter may last (the episode's step limit).
    #[serde(default = "default_duration_s")]
    pub duration_s: f64,
    pub av: ScriptedVehicle,
    pub humans: Vec<ScriptedHuman>,
}

fn default_duration_s() -> f64 {
    20.0
}

impl Encounter {
    /// Reads and checks an encounter file (TOML), its trajectory files included.
    pub fn load(path: &Path) -> Result<Encounter, ScriptError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScriptError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let mut encounter: Encounter =
            toml::from_str(&text).map_err(|source| ScriptError::Parse {
                path: path.to_path_buf(),
                source: Box::new(source),
            })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        for human in &mut encounter.humans {
            if let Some(file) = &human.trajectory {
                if !human.speed.is_empty() {
                    return Err(ScriptError::Invalid(
                        "a human has both `speed` and `trajectory`: give one".into(),
                    ));
                }
                human.speed = read_trajectory(&dir.join(file))?;
            }
        }
        encounter.spec()?;
        Ok(encounter)
    }

    /// The episode this encounter is (its routes checked against the scenario's map).
    pub fn spec(&self) -> Result<EpisodeSpec, ScriptError> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 600.0) {
            return Err(ScriptError::Invalid(format!(
                "duration_s must be in (0, 600], got {}",
                self.duration_s
            )));
        }
        if self.humans.is_empty() || self.humans.len() > ipc_schema::MAX_OTHER_VEHICLES {
            return Err(ScriptError::Invalid(format!(
                "an encounter has 1 to {} humans, not {}",
                ipc_schema::MAX_OTHER_VEHICLES,
                self.humans.len()
            )));
        }
        let scenario = Scenario::get(self.scenario);
        let vehicle = |who: &str, v: &ScriptedVehicle| -> Result<VehicleSpec, ScriptError> {
            if scenario.route_index(&v.route).is_none() {
                let known: Vec<&str> = scenario.routes.iter().map(|r| r.name.as_str()).collect();
                return Err(ScriptError::Invalid(format!(
                    "{who}: {} has no route {:?} (routes: {})",
                    self.scenario,
                    v.route,
                    known.join(", ")
                )));
            }
            Ok(VehicleSpec {
                route: v.route.clone(),
                start_s_m: v.start_s_m,
                start_speed_mps: v.start_speed_mps,
                enter_after_s: v.enter_after_s,
                script: None,
            })
        };
        let av = vehicle("the AV", &self.av)?;
        let mut hvs = Vec::with_capacity(self.humans.len());
        for (k, human) in self.humans.iter().enumerate() {
            let who = format!("human {}", k + 1);
            let mut spec = vehicle(&who, &human.start)?;
            let script = HumanScript {
                speed: human.speed.clone(),
                says: human.says.clone(),
            };
            script.check(&who)?;
            spec.script = Some(script);
            hvs.push((spec, human.style));
        }
        Ok(EpisodeSpec {
            scenario: self.scenario,
            seed: 0,
            av,
            hvs,
        })
    }

    /// Steps the encounter may last at `dt_s`.
    pub fn max_steps(&self, dt_s: f64) -> u32 {
        (self.duration_s / dt_s)
            .round()
            .clamp(1.0, f64::from(u32::MAX)) as u32
    }

    /// Makes every episode of `world` this encounter, for as long as it lasts.
    pub fn apply_to(&self, world: &mut crate::WorldConfig) -> Result<(), ScriptError> {
        world.encounter = Some(std::sync::Arc::new(self.spec()?));
        world.max_steps = self.max_steps(world.dt_s);
        Ok(())
    }
}

/// A recorded trajectory: `time_s,speed_mps` per line (a header line and `#` comments allowed).
fn read_trajectory(path: &Path) -> Result<Vec<SpeedPoint>, ScriptError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScriptError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut points = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || (index == 0 && line.starts_with("time")) {
            continue;
        }
        let bad = |what: &str| ScriptError::Trajectory {
            path: path.to_path_buf(),
            line: index + 1,
            what: what.to_string(),
        };
        let mut fields = line.split(',').map(str::trim);
        let (Some(t), Some(v), None) = (fields.next(), fields.next(), fields.next()) else {
            return Err(bad("expected two fields: time_s,speed_mps"));
        };
        let (Ok(at_s), Ok(speed_mps)) = (t.parse::<f64>(), v.parse::<f64>()) else {
            return Err(bad("time_s and speed_mps must be numbers"));
        };
        points.push(SpeedPoint { at_s, speed_mps });
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn script() -> HumanScript {
        HumanScript {
            speed: vec![
                SpeedPoint {
                    at_s: 1.0,
                    speed_mps: 8.0,
                },
                SpeedPoint {
                    at_s: 3.0,
                    speed_mps: 4.0,
                },
            ],
            says: vec![Utterance {
                at_s: 2.0,
                text: "I will be slower".into(),
                means: HvIntent::Yield,
            }],
        }
    }

    #[test]
    fn speed_is_held_then_interpolated_then_held() {
        let s = script();
        assert_eq!(s.speed_at(0.0), 8.0);
        assert!((s.speed_at(2.0) - 6.0).abs() < 1e-12);
        assert_eq!(s.speed_at(9.0), 4.0);
        // Braking at 2 m/s^2 between the points; a jump is carried out at most at 8 m/s^2.
        assert!((s.accel_mps2(1.5, s.speed_at(1.5), 0.1) + 2.0).abs() < 1e-9);
        assert_eq!(s.accel_mps2(5.0, 10.0, 0.1), -SCRIPT_MAX_BRAKE_MPS2);
    }

    #[test]
    fn words_are_said_once_in_their_step() {
        let s = script();
        let said = |t: f64| s.said_during(t, 0.1).count();
        let steps: Vec<usize> = (0..40).map(|k| said(f64::from(k) * 0.1)).collect();
        assert_eq!(steps.iter().sum::<usize>(), 1);
        assert_eq!(steps.iter().position(|n| *n == 1), Some(19));
    }

    #[test]
    fn bad_scripts_are_refused_with_what_is_wrong() {
        let mut s = script();
        s.speed[1].at_s = 0.5;
        let err = s.check("human 1").expect_err("times go back");
        assert!(
            err.to_string()
                .contains("human 1: speed point 1: times must increase")
        );
        let mut s = script();
        s.says[0].text = "stop\u{7}".into();
        assert!(s.check("human 1").is_err());
        let mut s = script();
        s.speed[0].speed_mps = f64::NAN;
        assert!(s.check("human 1").is_err());
    }
}
