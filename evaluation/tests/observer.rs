//! The style observer: on constructed evidence, on a human who changes its mind, and on
//! simulated humans of each style.

use evaluation::observer_eval::{ObserverScore, run_observed_episode};
use ipc_schema::{DrivingStyle, HvIntent, ScenarioKind, VehicleRole, VehicleState};
use reasoner::{Observation, ObserverConfig, StyleObserver};
use sim::{BaselineKind, EpisodeKind, WorldConfig};
use world_model::geometry::Vec2;

/// A human driving north towards a crossing at the origin, `hv_to_cp` metres short of it, the AV
/// driving east `av_to_cp` metres short of it.
fn crossing(hv_to_cp: f64, av_to_cp: f64, hv_speed: f64, realised: f64) -> Observation {
    let mut hv = VehicleState::new(1, VehicleRole::Hv, "s");
    hv.position_y_m = -hv_to_cp;
    hv.heading_rad = std::f64::consts::FRAC_PI_2;
    hv.speed_mps = hv_speed;
    hv.distance_to_destination_m = hv_to_cp + 100.0;
    let mut av = VehicleState::new(0, VehicleRole::Av, "w");
    av.position_x_m = -av_to_cp;
    av.speed_mps = 6.0;
    av.distance_to_destination_m = av_to_cp + 100.0;
    Observation {
        hv,
        opponent: av,
        hv_distance_to_conflict_m: Some(hv_to_cp),
        opponent_distance_to_conflict_m: Some(av_to_cp),
        conflict_point: Some(Vec2::new(0.0, 0.0)),
        front_to_stop_line_m: None,
        leader: None,
        realised_accel_mps2: realised,
    }
}

#[test]
fn braking_distances_are_the_games() {
    let o = StyleObserver::new(ObserverConfig::default());
    let d: Vec<f64> = DrivingStyle::ALL
        .iter()
        .map(|s| o.braking_distance_m(*s))
        .collect();
    assert!(
        (d[0] - 5.9).abs() < 0.1 && (d[1] - 27.8).abs() < 0.1 && (d[2] - 50.6).abs() < 0.1,
        "{d:?}"
    );
}

#[test]
fn evidence_points_to_the_style_that_explains_it() {
    // Accelerating with the AV 21 m away: only an aggressive human does that.
    let mut o = StyleObserver::new(ObserverConfig::default());
    for _ in 0..10 {
        o.update(&crossing(15.0, 15.0, 5.0, 2.0));
    }
    let b = o.belief();
    assert_eq!(b.style, DrivingStyle::Aggressive, "{b:?}");
    assert!(b.confidence > 0.9);
    // Braking with the AV 42 m away: conservative (a general human would still accelerate).
    let mut o = StyleObserver::new(ObserverConfig::default());
    for _ in 0..10 {
        o.update(&crossing(30.0, 30.0, 5.0, -4.0));
    }
    assert_eq!(
        o.belief().style,
        DrivingStyle::Conservative,
        "{:?}",
        o.belief()
    );
    // Braking with the AV 21 m away: general or conservative, not aggressive.
    let mut o = StyleObserver::new(ObserverConfig::default());
    for _ in 0..10 {
        o.update(&crossing(15.0, 15.0, 5.0, -4.0));
    }
    assert!(o.belief().posterior[0] < 0.05, "{:?}", o.belief());
    // Evidence nobody can tell apart (the same for every style) leaves the default.
    let mut o = StyleObserver::new(ObserverConfig::default());
    let mut far = crossing(90.0, 90.0, 6.0, 2.0);
    far.hv_distance_to_conflict_m = None;
    far.realised_accel_mps2 = 2.0;
    for _ in 0..20 {
        o.update(&far);
    }
    assert_eq!(o.belief().style, DrivingStyle::General);
}

#[test]
fn a_human_who_changes_its_mind_is_followed() {
    let mut o = StyleObserver::new(ObserverConfig::default());
    // Two seconds of conservative yielding...
    for _ in 0..20 {
        o.update(&crossing(30.0, 30.0, 5.0, -4.0));
    }
    assert_eq!(o.belief().style, DrivingStyle::Conservative);
    assert_eq!(o.belief().intent, HvIntent::Yield);
    // ...then it rushes: accelerating with the AV 21 m away.
    let mut steps = 0;
    while o.belief().style != DrivingStyle::Aggressive {
        o.update(&crossing(15.0, 15.0, 5.0, 2.0));
        steps += 1;
        assert!(steps <= 15, "still {:?} after {steps} steps", o.belief());
    }
    eprintln!("switch from conservative to aggressive followed after {steps} steps");
    assert_eq!(o.belief().intent, HvIntent::Rush);
}

fn score(scenario: ScenarioKind, style: DrivingStyle, episodes: u64) -> ObserverScore {
    score_with(
        scenario,
        style,
        episodes,
        77,
        &WorldConfig::default(),
        &[1.0, 2.0, 3.0, 20.0],
    )
}

/// The observer's score over `episodes` IDM episodes of humans of one style.
fn score_with(
    scenario: ScenarioKind,
    style: DrivingStyle,
    episodes: u64,
    seed: u64,
    config: &WorldConfig,
    at_s: &[f64],
) -> ObserverScore {
    let observer = ObserverConfig::default();
    let mut total = ObserverScore::new(at_s);
    for episode in 0..episodes {
        let kind = EpisodeKind {
            scenario,
            hv_count: 1,
            style: Some(style),
        };
        let (tracker, run) = run_observed_episode(
            kind,
            BaselineKind::Idm,
            seed,
            episode,
            config,
            &observer,
            false,
        )
        .expect("episode");
        total.add(&tracker, &run.record);
    }
    total
}

#[test]
fn on_simulated_humans_the_observer_finds_what_behaviour_shows() {
    for scenario in ScenarioKind::ALL {
        let [aggressive, general, conservative] = [
            DrivingStyle::Aggressive,
            DrivingStyle::General,
            DrivingStyle::Conservative,
        ]
        .map(|s| score(*scenario, s, 60));
        eprintln!(
            "{scenario}: style at 3 s / end: aggressive {:.2}/{:.2}, general {:.2}/{:.2}, conservative {:.2}/{:.2}; intent at 3 s {:.2} {:.2} {:.2}",
            aggressive.style_accuracy(2),
            aggressive.style_accuracy(3),
            general.style_accuracy(2),
            general.style_accuracy(3),
            conservative.style_accuracy(2),
            conservative.style_accuracy(3),
            aggressive.intent_accuracy(2),
            general.intent_accuracy(2),
            conservative.intent_accuracy(2),
        );
        // Conservative humans show themselves early (8 m/s, braking at 51 m).
        assert!(conservative.style_accuracy(2) >= 0.95);
        // General is the default and nothing contradicts it before 3 s.
        assert!(general.style_accuracy(2) >= 0.95);
        // Aggressive humans are told apart only once they accelerate with the AV inside a
        // general human's braking distance, which not every encounter comes to; once they do,
        // the evidence stays.
        assert!(
            aggressive.style_accuracy(3) >= 0.3
                && aggressive.style_accuracy(3) > aggressive.style_accuracy(2)
        );
        for s in [&aggressive, &general, &conservative] {
            assert!(
                s.intent_accuracy(2) >= 0.55,
                "{scenario}: intent {:.2}",
                s.intent_accuracy(2)
            );
        }
    }
}

/// The ceiling's replay is faithful: replaying each step under the human's own style gives
/// what it did, so its own style is never ruled out, while conservative humans (8 m/s) are
/// told from the others by their motion alone.
#[test]
fn the_perfect_observer_never_rules_out_the_true_style() {
    let config = WorldConfig {
        keep_counterfactuals: true,
        ..WorldConfig::default()
    };
    for scenario in ScenarioKind::ALL {
        for style in DrivingStyle::ALL {
            let total = score_with(*scenario, *style, 15, 78, &config, &[1.0, 3.0, 20.0]);
            let own_bit = 1usize << style.code();
            for (k, counts) in total.possible_styles.iter().enumerate() {
                let humans: usize = counts.iter().map(|c| c[style.code() as usize]).sum();
                assert!(humans > 0, "{scenario} {style}: nobody scored at {k}");
                for (mask, c) in counts.iter().enumerate() {
                    assert!(
                        mask & own_bit != 0 || c[style.code() as usize] == 0,
                        "{scenario} {style}: own style ruled out (mask {mask:03b})"
                    );
                }
            }
            let best = total.best_style_share(2).expect("counterfactuals kept");
            assert!((0.0..=1.0).contains(&best));
            if *style == DrivingStyle::Conservative {
                assert!(
                    total.identified_share(2).expect("kept") >= 0.5,
                    "{scenario}: conservative pinned down {:?}",
                    total.identified_share(2)
                );
            }
        }
    }
}

/// The score of `observer` over 60 one-human IDM episodes of the mixed population, with the
/// Bayes ceiling kept.
fn mixed_score(scenario: ScenarioKind, observer: &ObserverConfig, at_s: &[f64]) -> ObserverScore {
    mixed_score_of(scenario, 1, 60, observer, at_s)
}

fn mixed_score_of(
    scenario: ScenarioKind,
    hv_count: usize,
    episodes: u64,
    observer: &ObserverConfig,
    at_s: &[f64],
) -> ObserverScore {
    let config = WorldConfig {
        keep_counterfactuals: true,
        humans: ipc_schema::HumanPopulation::Mixed,
        ..WorldConfig::default()
    };
    let mut total = ObserverScore::new(at_s);
    for episode in 0..episodes {
        let kind = EpisodeKind {
            scenario,
            hv_count,
            style: None,
        };
        let (tracker, run) = run_observed_episode(
            kind,
            BaselineKind::Idm,
            79,
            episode,
            &config,
            observer,
            false,
        )
        .expect("episode");
        total.add(&tracker, &run.record);
    }
    total
}

/// On the mixed population: the Bayes-optimal observer (the simulator's humans replayed by
/// sampling the population) names most styles by 3 s, and the Reasoner's observer, sampling
/// the same population from scene frames only, comes close to it on the same encounters; the
/// reference's observer, which assumes every human of a style is the reference's, does not.
#[test]
fn on_mixed_humans_the_sampling_observer_comes_close_to_the_bayes_ceiling() {
    let sampling = ObserverConfig::for_humans(ipc_schema::HumanPopulation::Mixed);
    for scenario in ScenarioKind::ALL {
        let total = mixed_score(*scenario, &sampling, &[1.0, 3.0]);
        let ceiling = total
            .best_style_share(1)
            .expect("the Bayes ceiling is kept");
        let observed = total.style_accuracy(1);
        let reference =
            mixed_score(*scenario, &ObserverConfig::default(), &[3.0]).style_accuracy(0);
        eprintln!(
            "{scenario}: style at 3 s: sampling observer {observed:.3}, reference observer {reference:.3}, ceiling {ceiling:.3}"
        );
        assert_eq!(total.bayes_total[1], 60, "{scenario}: every human scored");
        assert!(ceiling >= 0.85, "{scenario}: ceiling {ceiling:.3}");
        assert!(
            observed >= ceiling - 0.08,
            "{scenario}: observer {observed:.3} against ceiling {ceiling:.3}"
        );
        assert!(
            reference < observed - 0.2,
            "{scenario}: reference observer {reference:.3}"
        );
    }
}

/// Three mixed humans at the roundabout follow one another in a stream: a human braking behind
/// its leader is car following, not caution. The sampling observer, told of the leader as it
/// is told of the stop line, stays close to the Bayes ceiling there (without the leader model
/// it was 17 points below it at 3 s: 77 against 94 % on 300 episodes).
#[test]
fn a_human_behind_a_leader_is_not_taken_for_a_cautious_one() {
    let sampling = ObserverConfig::for_humans(ipc_schema::HumanPopulation::Mixed);
    let total = mixed_score_of(ScenarioKind::Roundabout, 3, 40, &sampling, &[3.0]);
    let ceiling = total
        .best_style_share(0)
        .expect("the Bayes ceiling is kept");
    let observed = total.style_accuracy(0);
    eprintln!(
        "roundabout, 3 humans: style at 3 s: sampling observer {observed:.3}, ceiling {ceiling:.3} ({} humans)",
        total.bayes_total[0]
    );
    assert!(
        total.bayes_total[0] >= 60,
        "{} humans scored",
        total.bayes_total[0]
    );
    assert!(
        observed >= ceiling - 0.05,
        "observer {observed:.3} against ceiling {ceiling:.3}"
    );
}
