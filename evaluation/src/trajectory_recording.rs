//! What `eval --trajectories` records of each human for `calibrate`: its observations as the
//! style observer gets them, a mixed human's paired with what it did a reaction time later.

use reasoner::calibration::TrajectoryStep;
use reasoner::observer::Observation;
use sim::World;
use std::collections::VecDeque;
use world_model::kinematics;

/// A mixed human's step whose decision is not carried out yet, with what each of the game's
/// actions would have had it decide.
type AwaitedStep = (TrajectoryStep, [f64; 4]);

/// The recorded steps of one episode.
#[derive(Clone, Debug, Default)]
pub struct TrajectoryRecording {
    steps: Vec<TrajectoryStep>,
    /// Per mixed human, its steps waiting for their decisions to be carried out, oldest first.
    awaiting: Vec<(u32, VecDeque<AwaitedStep>)>,
}

impl TrajectoryRecording {
    /// Records human `id`'s observation at `time_s`. A mixed human carries out a decision its
    /// reaction time later: its step waits for that, and is recorded with the acceleration
    /// then realised and what each of the game's actions would have realised (the
    /// simulator's truth); a reference human's decision takes effect at once.
    pub fn record(&mut self, world: &World, obs: &Observation, id: u32, time_s: f64) {
        let Some(index) = world.vehicles().iter().position(|v| v.id == id) else {
            return;
        };
        let vehicle = &world.vehicles()[index];
        let Ok(step) = TrajectoryStep::new(obs, time_s, vehicle.style, world.av().accel_mps2)
        else {
            return;
        };
        let (Some(reaction_steps), Some(options)) = (
            world.reaction_steps(index),
            world.decided_options_mps2(index),
        ) else {
            self.steps.push(step);
            return;
        };
        let k = match self.awaiting.iter().position(|(hv, _)| *hv == id) {
            Some(k) => k,
            None => {
                self.awaiting.push((id, VecDeque::new()));
                self.awaiting.len() - 1
            }
        };
        let queue = &mut self.awaiting[k].1;
        queue.push_back((step, options));
        let dt_s = world.config().dt_s;
        let (speed_mps, limit_mps) = (obs.hv.speed_mps, vehicle.speed_limit_mps);
        while queue.len() > reaction_steps {
            let Some((mut decided, options)) = queue.pop_front() else {
                break;
            };
            // A gap in the observations leaves this decision's outcome unknown.
            let carried_out_at_s = decided.time_s + reaction_steps as f64 * dt_s;
            if (carried_out_at_s - time_s).abs() > 0.5 * dt_s {
                continue;
            }
            decided.realised_accel_mps2 = obs.realised_accel_mps2;
            decided.options_realised_mps2 =
                Some(options.map(|option| {
                    kinematics::realised_accel_mps2(speed_mps, option, limit_mps, dt_s)
                }));
            self.steps.push(decided);
        }
    }

    /// The complete steps (those still waiting for their outcome when the episode ended are
    /// left out).
    pub fn into_steps(self) -> Vec<TrajectoryStep> {
        self.steps
    }
}
