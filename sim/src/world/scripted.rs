//! Scripted humans in the world (see `crate::script`): set up from the episode's spec, they
//! drive and speak as their scripts say.

use super::*;
use crate::script::HumanScript;

/// Per vehicle, its human of a mixed population, if it is one.
type MixedHumans = Vec<Option<humans::MixedHuman>>;

/// Per vehicle, the script a human follows (`None` for the AV and for humans a model drives),
/// with the mixed humans drawn for the others; a scripted human's speed limit is its script's
/// top speed, whatever its style's.
pub(super) fn scripts_of(
    spec: &EpisodeSpec,
    vehicles: &mut [Vehicle],
    mixed: MixedHumans,
) -> Result<(Vec<Option<HumanScript>>, MixedHumans), SimError> {
    if spec.av.script.is_some() {
        return Err(SimError::BadConfig(
            "the AV cannot be scripted: only humans follow scripts".into(),
        ));
    }
    let specs: Vec<&VehicleSpec> = std::iter::once(&spec.av)
        .chain(spec.hvs.iter().map(|(v, _)| v))
        .collect();
    let scripts: Vec<Option<HumanScript>> = specs.iter().map(|v| v.script.clone()).collect();
    for ((vehicle, script), vspec) in vehicles.iter_mut().zip(&scripts).zip(&specs) {
        if let Some(script) = script {
            vehicle.speed_limit_mps = script
                .speed
                .iter()
                .map(|p| p.speed_mps)
                .fold(vspec.start_speed_mps, f64::max);
            vehicle.speed_mps = vspec.start_speed_mps;
        }
    }
    let mixed = mixed
        .into_iter()
        .zip(&scripts)
        .map(|(human, script)| if script.is_some() { None } else { human })
        .collect();
    Ok((scripts, mixed))
}

impl World {
    /// What scripted human `v` says in the step just taken.
    pub(super) fn say_scripted(&mut self, v: usize) {
        let dt = self.config.dt_s;
        let before_s = self.time_s() - dt;
        let Some(script) = &self.scripts[v] else {
            return;
        };
        for said in script.said_during(before_s, dt) {
            self.new_instructions.push(InstructionEvent {
                step: self.step,
                time_s: self.time_s(),
                vehicle_id: self.vehicles[v].id,
                intent: said.means,
                text: said.text.clone(),
            });
        }
    }
}
