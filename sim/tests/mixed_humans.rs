//! The `mixed` population in the world: seeded, styles that show early, speech several seconds
//! before the conflict (and sometimes never), and silence when the humans are made silent.

use ipc_schema::{DrivingStyle, HumanPopulation, ScenarioKind};
use sim::{BaselineKind, EpisodeKind, World, WorldConfig};

fn mixed() -> WorldConfig {
    WorldConfig {
        humans: HumanPopulation::Mixed,
        ..WorldConfig::default()
    }
}

fn kind(scenario: ScenarioKind, style: Option<DrivingStyle>) -> EpisodeKind {
    EpisodeKind {
        scenario,
        hv_count: 1,
        style,
    }
}

/// What one episode showed of human 1: (time of its first words, time it reached the conflict
/// point with the AV, its speed at the start and 3 s later).
#[derive(Default)]
struct Seen {
    first_words_s: Option<f64>,
    conflict_s_m: Option<f64>,
    reached_s: Option<f64>,
    start_speed_mps: Option<f64>,
    speed_at_3s_mps: Option<f64>,
}

fn watch(kind: EpisodeKind, policy: BaselineKind, seed: u64, episode: u64) -> Seen {
    let mut seen = Seen::default();
    let config = mixed();
    let mut hook = |world: &World| {
        let t = world.time_s();
        let human = &world.vehicles()[1];
        seen.start_speed_mps.get_or_insert(human.speed_mps);
        if (t - 3.0).abs() < 1e-6 {
            seen.speed_at_3s_mps = Some(human.speed_mps);
        }
        if let Some(c) = world.active_conflict(1, 0) {
            seen.conflict_s_m.get_or_insert(c.point.s_first);
        }
        if seen.first_words_s.is_none() && !world.new_instructions().is_empty() {
            seen.first_words_s = Some(t);
        }
        if let (None, Some(s)) = (seen.reached_s, seen.conflict_s_m)
            && human.s_m >= s
        {
            seen.reached_s = Some(t);
        }
    };
    sim::run_baseline_episode_observed(
        kind,
        policy,
        seed,
        episode,
        &config,
        true,
        false,
        Some(&mut hook),
    )
    .expect("episode runs");
    seen
}

#[test]
fn mixed_episodes_are_deterministic_for_a_seed_and_differ_from_the_reference() {
    let run = |config: &WorldConfig, episode| {
        let out = sim::run_baseline_episode(
            kind(ScenarioKind::Intersection, None),
            BaselineKind::Idm,
            4,
            episode,
            config,
            false,
            true,
        )
        .expect("run");
        serde_json::to_string(&out.trajectory).expect("json")
    };
    for episode in 0..5 {
        assert_eq!(run(&mixed(), episode), run(&mixed(), episode));
        assert_ne!(
            run(&mixed(), episode),
            run(&WorldConfig::default(), episode)
        );
    }
}

#[test]
fn humans_speak_seconds_before_the_conflict_and_some_never_do() {
    let mut leads = Vec::new();
    let (mut humans, mut silent) = (0, 0);
    for scenario in ScenarioKind::ALL {
        for episode in 0..100 {
            let seen = watch(kind(*scenario, None), BaselineKind::Idm, 31, episode);
            humans += 1;
            match (seen.first_words_s, seen.reached_s) {
                (None, _) => silent += 1,
                (Some(said), Some(reached)) => leads.push(reached - said),
                (Some(_), None) => {}
            }
        }
    }
    leads.sort_by(f64::total_cmp);
    let median = leads[leads.len() / 2];
    assert!(
        median >= 3.0,
        "median first words {median:.2} s before the conflict"
    );
    let silent_share = silent as f64 / humans as f64;
    eprintln!(
        "first words a median {median:.2} s before the conflict point ({} humans who spoke and reached it); {silent} of {humans} never spoke",
        leads.len()
    );
    assert!(
        (0.1..0.5).contains(&silent_share),
        "{silent} of {humans} humans never spoke"
    );
}

#[test]
fn styles_show_in_the_first_three_seconds() {
    // Far from the AV every human speeds up to its target: how hard, and to what, is its style.
    let mean_gain = |style| {
        let gains: Vec<f64> = (0..150)
            .filter_map(|episode| {
                let seen = watch(
                    kind(ScenarioKind::Intersection, Some(style)),
                    BaselineKind::Naive,
                    8,
                    episode,
                );
                Some(seen.speed_at_3s_mps? - seen.start_speed_mps?)
            })
            .collect();
        gains.iter().sum::<f64>() / gains.len() as f64
    };
    let aggressive = mean_gain(DrivingStyle::Aggressive);
    let general = mean_gain(DrivingStyle::General);
    let conservative = mean_gain(DrivingStyle::Conservative);
    eprintln!(
        "speed gained in the first 3 s: aggressive {aggressive:.2}, general {general:.2}, conservative {conservative:.2} m/s"
    );
    assert!(
        aggressive > general + 0.3 && general > conservative + 0.3,
        "speed gained in 3 s: aggressive {aggressive:.2}, general {general:.2}, conservative {conservative:.2} m/s"
    );
}

#[test]
fn silent_humans_of_the_mixed_population_say_nothing() {
    let config = mixed();
    for episode in 0..30 {
        let spec = sim::EpisodeSpec::draw(
            kind(ScenarioKind::Roundabout, None),
            sim::episode_seed(2, episode),
        )
        .expect("spec");
        let mut world =
            World::new(&spec, config.clone(), Box::new(sim::speech::Silent)).expect("world");
        for _ in 0..200 {
            world.step(sim::AvCommand::Meta(ipc_schema::MetaAction::Idle));
            assert!(world.new_instructions().is_empty());
        }
    }
}

/// The Bayes ceiling replays sampled humans beside each mixed human without touching the
/// world: episodes are the same with it and without, and its posterior is seeded.
#[test]
fn the_bayes_ceiling_changes_no_episode_and_is_seeded() {
    let with_ceiling = WorldConfig {
        keep_counterfactuals: true,
        ..mixed()
    };
    for scenario in ScenarioKind::ALL {
        for episode in 0..5 {
            let run = |config: &WorldConfig| {
                let mut posteriors = Vec::new();
                let mut hook = |world: &World| posteriors.push(world.bayes_style_posterior(1));
                let run = sim::run_baseline_episode_observed(
                    kind(*scenario, None),
                    BaselineKind::Idm,
                    41,
                    episode,
                    config,
                    false,
                    false,
                    Some(&mut hook),
                )
                .expect("episode");
                (run.record, posteriors)
            };
            let (plain, none) = run(&mixed());
            let (kept, posteriors) = run(&with_ceiling);
            assert_eq!(plain, kept, "{scenario} episode {episode}");
            assert!(none.iter().all(Option::is_none));
            assert!(posteriors.iter().flatten().count() > 10);
            assert_eq!(run(&with_ceiling).1, posteriors);
        }
    }
}
