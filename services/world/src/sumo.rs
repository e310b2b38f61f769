//! `ar-world` with SUMO's humans (`[world] sumo_config`): each step SUMO moves everyone
//! (co-simulation's [`cosim::CosimRun`]), the radio sends the humans' CAMs and the AV's own
//! state as for the simulator's humans, and actuation's acceleration moves the AV in SUMO.

use crate::{EpisodeSummary, Seen, Stage};
use cosim::{CosimPlan, CosimRun, SumoInstall};
use sim::AvCommand;
use stack::service::ServiceError;
use std::path::Path;
use std::time::Instant;

/// Every vehicle's departure is delayed by up to this (SUMO's `--random-depart-offset`), as
/// `cosim` does by default.
const DEPART_OFFSET_S: f64 = 6.0;
/// How long (SUMO time) the AV may take to depart.
const AV_WAIT_S: f64 = 60.0;

impl Stage<'_> {
    /// One episode of SUMO's humans through the stack; `None` when the process is asked to
    /// stop.
    pub(crate) fn play_sumo(
        &mut self,
        episode: u64,
        install: &SumoInstall,
        sumo_config: &Path,
    ) -> Result<Option<EpisodeSummary>, ServiceError> {
        let w = &self.config.world;
        let plan = CosimPlan {
            sumo_config: sumo_config.to_path_buf(),
            av_id: w.sumo_av.clone(),
            kind: Some(self.config.map.scenario),
            seed: w.seed,
            depart_offset_s: DEPART_OFFSET_S,
            world: self.world_config.clone(),
            work_dir: std::env::temp_dir().join(format!("ar-world-sumo-{}", std::process::id())),
            av_wait_s: AV_WAIT_S,
            every_pet: false,
        };
        let failed =
            |e: cosim::CosimError| ServiceError::Setup(format!("SUMO episode {episode}: {e}"));
        let mut run = CosimRun::start(install, &plan, episode).map_err(failed)?;
        if !self.wait_for_stack(episode, run.world())? {
            return Ok(None);
        }
        let started = Instant::now();
        let mut seen = Seen {
            last_actuation_at: Some(Instant::now()),
            ..Seen::default()
        };
        let mut next_step = Instant::now() + self.step;
        while !run.done() {
            if !self.pace(run.world(), &mut next_step, &mut seen)? {
                return Ok(None);
            }
            run.step(AvCommand::Acceleration(seen.applied_mps2))
                .map_err(failed)?;
            if self.supervision.tick() {
                let av = run.world().av();
                self.supervision.status(&format!(
                    "SUMO episode {episode}: t {:.1} s, AV {:.1} m/s at s {:.1} m, {} human(s)",
                    run.world().time_s(),
                    av.speed_mps,
                    av.s_m,
                    run.world().vehicles().len() - 1
                ));
            }
        }
        let done = run.finish("stack").map_err(failed)?;
        Ok(Some(EpisodeSummary {
            record: done.record,
            ehmi_messages: seen.ehmi_messages,
            actuation_status_counts: seen.status_counts,
            steps_without_actuation: seen.steps_without_actuation,
            ecu_braking_steps: seen.ecu_braking_steps,
            wall_s: started.elapsed().as_secs_f64(),
        }))
    }
}
