//! Running style observers alongside simulated episodes and scoring them against the
//! simulator's ground truth.

use crate::trajectory_recording::TrajectoryRecording;
use ipc_schema::{ConflictData, DrivingStyle, HvIntent, SceneFrame, VehicleState};
use reasoner::observer::{Observation, ObserverConfig, StyleBelief, StyleObserver};
use serde::{Deserialize, Serialize};
use sim::World;
use sim::metrics::{EpisodeRecord, FirstThrough};
use world_model::kinematics::VEHICLE_LENGTH_M;

/// The vehicle a human follows in its lane: (gap to it in m, its speed in m/s).
type Leader = (f64, f64);

/// A scene, each human's distance to its stop line and the vehicle it was following in its
/// lane then.
type PreviousScene = (SceneFrame, Vec<Option<f64>>, Vec<Option<Leader>>);

/// A posterior over [`DrivingStyle::ALL`] and the simulation time it was held at.
type TimedPosterior = (f64, [f64; 3]);

/// One observer per human, fed from scene frames as the Reasoner process would be.
pub struct ObserverRun {
    /// Every observation, when recording (for `calibrate`).
    pub recorded: Option<TrajectoryRecording>,
    observers: Vec<(u32, StyleObserver)>,
    /// The previous scene, each human's distance to its stop line and the vehicle it was
    /// following in its lane then.
    previous: Option<PreviousScene>,
    /// (human id, time since the interaction began, belief after that step)
    pub beliefs: Vec<(u32, f64, StyleBelief)>,
    started_at: Vec<(u32, f64)>,
    /// Per human, for a perfect observer that knows the simulator's humans (when the world
    /// keeps counterfactuals): the styles still possible (bit k: [`DrivingStyle::ALL`]`[k]`),
    /// from the first step on, with the simulation time of each change.
    possible: Vec<(u32, Vec<(f64, u8)>)>,
    /// Per human of a mixed population, for the Bayes-optimal observer that knows the
    /// population (when the world keeps counterfactuals): its posterior after every step, with
    /// the simulation time.
    bayes: Vec<(u32, Vec<TimedPosterior>)>,
}

impl ObserverRun {
    pub fn new(config: &ObserverConfig, world: &World) -> Self {
        Self {
            recorded: None,
            observers: world
                .vehicles()
                .iter()
                .skip(1)
                .map(|v| (v.id, StyleObserver::new(config.clone())))
                .collect(),
            previous: None,
            beliefs: Vec::new(),
            started_at: Vec::new(),
            possible: Vec::new(),
            bayes: Vec::new(),
        }
    }

    /// Notes the Bayes-optimal observer's posterior about every mixed human after the step.
    fn note_bayes(&mut self, world: &World) {
        let time_s = world.time_s();
        for (index, vehicle) in world.vehicles().iter().enumerate().skip(1) {
            let Some(posterior) = world.bayes_style_posterior(index) else {
                continue;
            };
            match self.bayes.iter_mut().find(|(id, _)| *id == vehicle.id) {
                Some((_, history)) => history.push((time_s, posterior)),
                None => self.bayes.push((vehicle.id, vec![(time_s, posterior)])),
            }
        }
    }

    /// The Bayes-optimal observer's posterior about mixed human `id` at `at_s` after its
    /// interaction began; `None` without one or before the interaction.
    pub fn bayes_posterior(&self, id: u32, at_s: f64) -> Option<[f64; 3]> {
        let start = self.started_at.iter().find(|(hv, _)| *hv == id)?.1;
        let (_, history) = self.bayes.iter().find(|(hv, _)| *hv == id)?;
        history
            .iter()
            .rfind(|(t, _)| *t - start <= at_s + 1e-9)
            .map(|(_, posterior)| *posterior)
    }

    /// Rules out every style that would not have produced what each human just did (its
    /// realised acceleration, or a speed above that style's limit).
    fn rule_out(&mut self, world: &World) {
        let Some(counterfactuals) = world.counterfactual_accels_mps2() else {
            return;
        };
        let time_s = world.time_s();
        for (index, vehicle) in world.vehicles().iter().enumerate().skip(1) {
            let (Some(_), Some(accels)) = (vehicle.style, counterfactuals.get(index)) else {
                continue;
            };
            let k = match self.possible.iter().position(|(id, _)| *id == vehicle.id) {
                Some(k) => k,
                None => {
                    self.possible
                        .push((vehicle.id, vec![(f64::NEG_INFINITY, 0b111)]));
                    self.possible.len() - 1
                }
            };
            let history = &mut self.possible[k].1;
            let before = history.last().map_or(0b111, |(_, mask)| *mask);
            let mut mask = before;
            for (bit, style) in DrivingStyle::ALL.iter().enumerate() {
                let limit = world.config().game.style(*style).target_speed_mps;
                let differs = (accels[bit] - vehicle.accel_mps2).abs() > 1e-6
                    || vehicle.speed_mps > limit + 1e-6;
                if differs {
                    mask &= !(1 << bit);
                }
            }
            if mask != before {
                history.push((time_s, mask));
            }
        }
    }

    /// The styles a perfect observer of motion would still hold possible for human `id` at
    /// `at_s` after its interaction began (bit k: [`DrivingStyle::ALL`]`[k]`); `None` when the
    /// world kept no counterfactuals or the interaction never began.
    pub fn possible_styles(&self, id: u32, at_s: f64) -> Option<u8> {
        let start = self.started_at.iter().find(|(hv, _)| *hv == id)?.1;
        let (_, history) = self.possible.iter().find(|(hv, _)| *hv == id)?;
        history
            .iter()
            .rfind(|(t, _)| *t - start <= at_s + 1e-9)
            .map(|(_, mask)| *mask)
    }

    /// Call at the start of the episode and after every step.
    pub fn on_step(&mut self, world: &World) {
        if world.step_count() > 0 {
            self.rule_out(world);
            self.note_bayes(world);
        }
        let scene = world.scene_frame(world.step_count() as u64);
        let time_s = world.time_s();
        if let Some(previous) = self.previous.take()
            && let (Ok(others), Ok(conflicts)) = (previous.0.others(), previous.0.conflicts())
        {
            for (i, hv) in others.iter().enumerate() {
                self.observe_human(world, &previous, i, hv, conflicts, time_s);
            }
        }
        // The simulator knows the map: each human's distance from its front to its stop line,
        // and the vehicle it is following in its lane.
        let (to_line, leaders): (Vec<Option<f64>>, Vec<Option<Leader>>) = scene
            .others()
            .map(|others| {
                others
                    .iter()
                    .map(
                        |hv| match world.vehicles().iter().position(|v| v.id == hv.vehicle_id) {
                            Some(index) => {
                                let v = &world.vehicles()[index];
                                let line = world.scenario().routes[v.route].stop_line_s
                                    - (v.s_m + 0.5 * VEHICLE_LENGTH_M);
                                (Some(line), world.leader_of(index))
                            }
                            None => (None, None),
                        },
                    )
                    .unzip()
            })
            .unwrap_or_default();
        self.previous = Some((scene, to_line, leaders));
    }

    /// Feeds human `i` of the previous scene (`hv`) to its observer, and to the recording,
    /// once its interaction with the AV has begun (noting when it does); nothing when it has
    /// left the world or the scene gives no observation of it.
    fn observe_human(
        &mut self,
        world: &World,
        previous: &PreviousScene,
        i: usize,
        hv: &VehicleState,
        conflicts: &[ConflictData],
        time_s: f64,
    ) {
        let (scene, to_line, leaders) = previous;
        let Some(now) = world
            .vehicles()
            .iter()
            .find(|v| v.id == hv.vehicle_id && v.active)
        else {
            return;
        };
        let leader = leaders.get(i).copied().flatten();
        let Ok(Some(obs)) = Observation::from_scene(scene, i, now.accel_mps2, to_line[i], leader)
        else {
            return;
        };
        // The interaction begins when the human first has a conflict with the AV.
        if conflicts[i]
            .kind()
            .is_ok_and(|k| k != ipc_schema::ConflictKind::None)
            && !self.started_at.iter().any(|(id, _)| *id == hv.vehicle_id)
        {
            self.started_at
                .push((hv.vehicle_id, time_s - world.config().dt_s));
        }
        let Some(start) = self
            .started_at
            .iter()
            .find(|(id, _)| *id == hv.vehicle_id)
            .map(|(_, t)| *t)
        else {
            return;
        };
        if let Some(recording) = self.recorded.as_mut() {
            recording.record(world, &obs, hv.vehicle_id, time_s - world.config().dt_s);
        }
        if let Some((_, observer)) = self
            .observers
            .iter_mut()
            .find(|(id, _)| *id == hv.vehicle_id)
        {
            let belief = observer.update(&obs);
            self.beliefs.push((hv.vehicle_id, time_s - start, belief));
        }
    }
}

impl ObserverRun {
    /// When human `id`'s interaction with the AV began (simulation seconds), if it has.
    pub fn interaction_started_at(&self, id: u32) -> Option<f64> {
        self.started_at
            .iter()
            .find(|(hv, _)| *hv == id)
            .map(|(_, t)| *t)
    }

    /// The belief about human `id` after the last step at or before `at_s`.
    pub fn belief_at(&self, id: u32, at_s: f64) -> Option<&StyleBelief> {
        self.beliefs
            .iter()
            .rfind(|(hv, t, _)| *hv == id && *t <= at_s + 1e-9)
            .map(|(_, _, b)| b)
    }
}

/// Runs one baseline episode with observers on every human; `record` keeps the trajectory
/// steps for calibration.
#[allow(clippy::too_many_arguments)]
pub fn run_observed_episode(
    kind: sim::EpisodeKind,
    policy: sim::BaselineKind,
    run_seed: u64,
    episode: u64,
    world_config: &sim::WorldConfig,
    observer: &ObserverConfig,
    record: bool,
) -> Result<(ObserverRun, sim::EpisodeRun), sim::EpisodeError> {
    run_observed_episode_with(
        kind,
        policy,
        run_seed,
        episode,
        world_config,
        observer,
        record,
        &mut |_, _| {},
    )
}

/// [`run_observed_episode`] that also calls `also` after the observers at every step (to put
/// another reader of the scene, e.g. the Reasoner, beside them).
#[allow(clippy::too_many_arguments)]
pub fn run_observed_episode_with(
    kind: sim::EpisodeKind,
    policy: sim::BaselineKind,
    run_seed: u64,
    episode: u64,
    world_config: &sim::WorldConfig,
    observer: &ObserverConfig,
    record: bool,
    also: &mut dyn FnMut(&World, &ObserverRun),
) -> Result<(ObserverRun, sim::EpisodeRun), sim::EpisodeError> {
    let mut tracker: Option<ObserverRun> = None;
    let mut hook = |world: &World| {
        let run = tracker.get_or_insert_with(|| {
            let mut run = ObserverRun::new(observer, world);
            run.recorded = record.then(TrajectoryRecording::default);
            run
        });
        run.on_step(world);
        also(world, run);
    };
    let run = sim::run_baseline_episode_observed(
        kind,
        policy,
        run_seed,
        episode,
        world_config,
        false,
        false,
        Some(&mut hook),
    )?;
    // The hook runs before the first step, so the tracker always exists.
    let tracker = tracker.unwrap_or_else(|| ObserverRun {
        recorded: None,
        observers: Vec::new(),
        previous: None,
        beliefs: Vec::new(),
        started_at: Vec::new(),
        possible: Vec::new(),
        bayes: Vec::new(),
    });
    Ok((tracker, run))
}

/// Accuracy of the observer at given times since the interaction began.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ObserverScore {
    pub at_s: Vec<f64>,
    pub style_correct: Vec<usize>,
    pub intent_correct: Vec<usize>,
    pub style_total: Vec<usize>,
    pub intent_total: Vec<usize>,
    /// Per time, the humans counted by the set of styles a perfect observer of motion would
    /// still hold possible (index: bit mask over [`DrivingStyle::ALL`]) and their true style
    /// (counted only when the world kept counterfactuals; absent from older files).
    #[serde(default)]
    pub possible_styles: Vec<[[usize; 3]; 8]>,
    /// The same counts split by episode parity (`[even, odd]`), from which the ceiling learns
    /// on one half what it names on the other (absent from older files).
    #[serde(default)]
    pub possible_styles_by_half: Vec<[[[usize; 3]; 8]; 2]>,
    /// Per time, for a mixed population: humans the Bayes-optimal observer that knows the
    /// population scored, named right, and held at 99 % or more on their true style.
    #[serde(default)]
    pub bayes_total: Vec<usize>,
    #[serde(default)]
    pub bayes_correct: Vec<usize>,
    #[serde(default)]
    pub bayes_pinned: Vec<usize>,
}

impl ObserverScore {
    pub fn new(at_s: &[f64]) -> Self {
        Self {
            at_s: at_s.to_vec(),
            style_correct: vec![0; at_s.len()],
            intent_correct: vec![0; at_s.len()],
            style_total: vec![0; at_s.len()],
            intent_total: vec![0; at_s.len()],
            possible_styles: vec![[[0; 3]; 8]; at_s.len()],
            possible_styles_by_half: vec![[[[0; 3]; 8]; 2]; at_s.len()],
            bayes_total: vec![0; at_s.len()],
            bayes_correct: vec![0; at_s.len()],
            bayes_pinned: vec![0; at_s.len()],
        }
    }

    /// Scores one episode: the true style is the simulator's; the true intent is whether the
    /// human went through the conflict before the AV.
    pub fn add(&mut self, run: &ObserverRun, record: &EpisodeRecord) {
        self.add_only(run, record, None);
    }

    /// [`ObserverScore::add`] for the humans of one true style only.
    pub fn add_only(
        &mut self,
        run: &ObserverRun,
        record: &EpisodeRecord,
        only: Option<DrivingStyle>,
    ) {
        for (k, &at) in self.at_s.iter().enumerate() {
            for (hv_index, (_, truth)) in record.spec.hvs.iter().enumerate() {
                if only.is_some_and(|s| s != *truth) {
                    continue;
                }
                let id = hv_index as u32 + 1;
                let Some(belief) = run.belief_at(id, at) else {
                    continue;
                };
                self.style_total[k] += 1;
                self.style_correct[k] += usize::from(belief.style == *truth);
                if let (Some(mask), Some(counts)) =
                    (run.possible_styles(id, at), self.possible_styles.get_mut(k))
                {
                    counts[usize::from(mask & 0b111)][truth.code() as usize] += 1;
                    if let Some(halves) = self.possible_styles_by_half.get_mut(k) {
                        halves[(record.episode % 2) as usize][usize::from(mask & 0b111)]
                            [truth.code() as usize] += 1;
                    }
                }
                if let Some(posterior) = run.bayes_posterior(id, at)
                    && k < self.bayes_total.len()
                {
                    let truth_k = truth.code() as usize;
                    self.bayes_total[k] += 1;
                    self.bayes_correct[k] += usize::from(most_likely(&posterior) == truth_k);
                    self.bayes_pinned[k] += usize::from(posterior[truth_k] >= 0.99);
                }
                let went_first = record
                    .metrics
                    .interactions
                    .iter()
                    .find(|i| i.hv_id == id)
                    .map(|i| i.first_through);
                let true_intent = match went_first {
                    Some(FirstThrough::Hv) => HvIntent::Rush,
                    Some(FirstThrough::Av) => HvIntent::Yield,
                    _ => continue,
                };
                self.intent_total[k] += 1;
                self.intent_correct[k] += usize::from(belief.intent == true_intent);
            }
        }
    }

    pub fn merge(&mut self, other: &ObserverScore) {
        for k in 0..self.at_s.len() {
            self.style_correct[k] += other.style_correct[k];
            self.intent_correct[k] += other.intent_correct[k];
            self.style_total[k] += other.style_total[k];
            self.intent_total[k] += other.intent_total[k];
        }
        let bayes = [
            (&mut self.bayes_total, &other.bayes_total),
            (&mut self.bayes_correct, &other.bayes_correct),
            (&mut self.bayes_pinned, &other.bayes_pinned),
        ];
        for (mine, theirs) in bayes {
            if mine.len() == theirs.len() {
                mine.iter_mut().zip(theirs).for_each(|(m, t)| *m += t);
            }
        }
        if self.possible_styles_by_half.len() == other.possible_styles_by_half.len() {
            for (mine, theirs) in self
                .possible_styles_by_half
                .iter_mut()
                .zip(&other.possible_styles_by_half)
            {
                let (mine, theirs) = (mine.iter_mut().flatten(), theirs.iter().flatten());
                for (m, t) in mine.flatten().zip(theirs.flatten()) {
                    *m += t;
                }
            }
        }
        // Scores read from files written before the ceiling existed have none.
        if self.possible_styles.len() == other.possible_styles.len() {
            for (mine, theirs) in self.possible_styles.iter_mut().zip(&other.possible_styles) {
                for (m, t) in mine.iter_mut().flatten().zip(theirs.iter().flatten()) {
                    *m += t;
                }
            }
        }
    }

    /// The ceiling on style accuracy at `at_s[k]` for any observer of motion. For the
    /// reference's humans: a perfect observer that knows, for each human, the set of styles its
    /// motion is still consistent with, and names for each set the style most often true in
    /// it, learned on the other half of the episodes (even against odd; ties, and sets the
    /// other half never saw, by [`most_likely`]'s rule: general if possible). Learning the
    /// choice on the scored episodes themselves would read the answers: in a set where the
    /// styles are interchangeable (aggressive and general early on) it wins by sample noise
    /// alone, 7 points at the roundabout on 300 episodes. For a mixed population: the
    /// Bayes-optimal observer's share. `None` without counterfactuals.
    pub fn best_style_share(&self, k: usize) -> Option<f64> {
        if let (Some(&total), Some(&correct)) = (self.bayes_total.get(k), self.bayes_correct.get(k))
            && total > 0
        {
            return Some(correct as f64 / total as f64);
        }
        let name = |mask: usize, learned: &[usize; 3]| {
            let score = std::array::from_fn(|s| {
                if mask & (1 << s) == 0 {
                    -1.0
                } else {
                    learned[s] as f64
                }
            });
            most_likely(&score)
        };
        if let Some([even, odd]) = self.possible_styles_by_half.get(k) {
            let total: usize = even.iter().chain(odd).flatten().sum();
            let named: usize = (0..8)
                .map(|mask| even[mask][name(mask, &odd[mask])] + odd[mask][name(mask, &even[mask])])
                .sum();
            if total > 0 {
                return Some(named as f64 / total as f64);
            }
        }
        // Files written before the split: the in-sample choice they were reported with.
        let counts = self.possible_styles.get(k)?;
        let total: usize = counts.iter().flatten().sum();
        let best: usize = counts
            .iter()
            .map(|c| c.iter().copied().max().unwrap_or(0))
            .sum();
        (total > 0).then(|| best as f64 / total as f64)
    }

    /// The share of humans whose style motion alone has pinned down by `at_s[k]` (every other
    /// style ruled out; for a mixed population, 99 % sure of the true style).
    pub fn identified_share(&self, k: usize) -> Option<f64> {
        if let (Some(&total), Some(&pinned)) = (self.bayes_total.get(k), self.bayes_pinned.get(k))
            && total > 0
        {
            return Some(pinned as f64 / total as f64);
        }
        let counts = self.possible_styles.get(k)?;
        let total: usize = counts.iter().flatten().sum();
        let pinned: usize = (0..3).map(|s| counts[1 << s][s]).sum();
        (total > 0).then(|| pinned as f64 / total as f64)
    }

    pub fn style_accuracy(&self, k: usize) -> f64 {
        self.style_correct[k] as f64 / self.style_total[k].max(1) as f64
    }

    pub fn intent_accuracy(&self, k: usize) -> f64 {
        self.intent_correct[k] as f64 / self.intent_total[k].max(1) as f64
    }
}

/// The index of the likeliest style, ties to general (the paper's default block, as the
/// observer's belief).
fn most_likely(posterior: &[f64; 3]) -> usize {
    (0..3).fold(1, |best, k| {
        if posterior[k] > posterior[best] {
            k
        } else {
            best
        }
    })
}

/// Confusion counts of final beliefs: `[truth][estimate]` in [`DrivingStyle::ALL`] order.
pub fn confusion(runs: &[(ObserverRun, EpisodeRecord)], at_s: f64) -> [[usize; 3]; 3] {
    let mut m = [[0usize; 3]; 3];
    for (run, record) in runs {
        for (hv_index, (_, truth)) in record.spec.hvs.iter().enumerate() {
            let id = hv_index as u32 + 1;
            if let Some(b) = run.belief_at(id, at_s) {
                m[truth.code() as usize][b.style.code() as usize] += 1;
            }
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::ObserverScore;

    #[test]
    fn the_ceiling_learns_each_sets_choice_on_the_other_half() {
        let mut score = ObserverScore::new(&[1.0]);
        // {aggressive, general}: a majority that flips between the halves (noise); everyone
        // still consistent with all three styles is conservative in both (a regularity).
        let mut even = [[0usize; 3]; 8];
        let mut odd = [[0usize; 3]; 8];
        even[0b011] = [10, 5, 0];
        odd[0b011] = [4, 6, 0];
        even[0b111] = [0, 0, 8];
        odd[0b111] = [0, 0, 7];
        score.possible_styles_by_half = vec![[even, odd]];
        // Even named by odd's choice (general: 5), odd by even's (aggressive: 4), then 8 + 7.
        let share = score.best_style_share(0).expect("a ceiling");
        assert!((share - 24.0 / 40.0).abs() < 1e-12, "{share}");
        // The in-sample choice (max 14 + 15 of 40) would have read the answers.
        assert!(share < 29.0 / 40.0);
        // A set the other half never saw is named by the tie rule (general when possible).
        let mut only_even = [[0usize; 3]; 8];
        only_even[0b101] = [3, 0, 1];
        score.possible_styles_by_half = vec![[only_even, [[0; 3]; 8]]];
        let share = score.best_style_share(0).expect("a ceiling");
        assert!(
            (share - 3.0 / 4.0).abs() < 1e-12,
            "aggressive first without general: {share}"
        );
    }
}
