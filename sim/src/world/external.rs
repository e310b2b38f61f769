//! A world whose vehicles another simulator moves (co-simulation with SUMO): the policies,
//! the metrics and the scene frames work on it as on the simulator's own, while the humans'
//! model, their speech and the collision check stay with the other simulator.

use super::{CollisionEvent, SpeechState, World};
use crate::config::WorldConfig;
use crate::rng::Rng;
use std::sync::Arc;
use world_model::scenario::Scenario;
use world_model::scene::Vehicle;

impl World {
    /// A world of `vehicles` (the AV first) on `scenario`, moved from outside through
    /// [`World::sync_external`]; nobody in it speaks.
    pub fn external(
        scenario: Arc<Scenario>,
        config: WorldConfig,
        vehicles: Vec<Vehicle>,
    ) -> Result<World, super::SimError> {
        if !(config.dt_s > 0.0 && config.dt_s.is_finite()) {
            return Err(super::SimError::BadConfig(format!(
                "dt_s must be positive, got {}",
                config.dt_s
            )));
        }
        let mut world = World {
            scenario,
            config,
            vehicles: Vec::new(),
            step: 0,
            speech: Vec::new(),
            speech_source: Box::new(crate::speech::Silent),
            speech_rng: Rng::seed_from_u64(0),
            choice_rng: Rng::seed_from_u64(0),
            new_instructions: Vec::new(),
            new_collisions: Vec::new(),
            hv_accel_buffer: Vec::new(),
            counterfactual_accels_mps2: None,
            mixed: Vec::new(),
            entering_at_s: Vec::new(),
            scripts: Vec::new(),
        };
        world.replace_vehicles(vehicles);
        Ok(world)
    }

    /// The state one step (`dt_s`) later: every vehicle, each at the index it had before and
    /// new ones after them, on `scenario` (whose routes may have grown), with the
    /// collisions the other simulator detected in that step.
    pub fn sync_external(
        &mut self,
        scenario: Arc<Scenario>,
        vehicles: Vec<Vehicle>,
        collisions: Vec<CollisionEvent>,
    ) {
        self.scenario = scenario;
        self.replace_vehicles(vehicles);
        self.new_instructions.clear();
        self.new_collisions = collisions;
        self.step += 1;
    }

    fn replace_vehicles(&mut self, vehicles: Vec<Vehicle>) {
        let n = vehicles.len();
        self.vehicles = vehicles;
        self.speech.resize(n, SpeechState::default());
        self.hv_accel_buffer.resize(n, 0.0);
        self.mixed.resize(n, None);
        self.entering_at_s.resize(n, None);
        self.scripts.resize(n, None);
    }
}
