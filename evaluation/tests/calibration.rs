//! Maximum-entropy IRL recovers the weights of simulated humans.

use evaluation::observer_eval::run_observed_episode;
use ipc_schema::{DrivingStyle, HumanPopulation, ScenarioKind};
use reasoner::ObserverConfig;
use reasoner::calibration::{CalibrationSettings, TrajectoryStep, calibrate, reference_ratio};
use sim::{BaselineKind, EpisodeKind, WorldConfig};

const TRUE_BETA: f64 = 3.0;

fn trajectories(style: DrivingStyle, episodes: u64) -> Vec<TrajectoryStep> {
    trajectories_in(style, episodes, ScenarioKind::ALL)
}

fn trajectories_in(
    style: DrivingStyle,
    episodes: u64,
    scenarios: &[ScenarioKind],
) -> Vec<TrajectoryStep> {
    let config = WorldConfig {
        human_rationality: Some(TRUE_BETA),
        ..WorldConfig::default()
    };
    recorded(&config, style, episodes, scenarios)
}

/// Every human step of `episodes` naive-AV episodes per scenario with one human of `style`.
fn recorded(
    config: &WorldConfig,
    style: DrivingStyle,
    episodes: u64,
    scenarios: &[ScenarioKind],
) -> Vec<TrajectoryStep> {
    let observer = ObserverConfig::default();
    let mut steps = Vec::new();
    for scenario in scenarios {
        for episode in 0..episodes {
            let kind = EpisodeKind {
                scenario: *scenario,
                hv_count: 1,
                style: Some(style),
            };
            let (tracker, _) = run_observed_episode(
                kind,
                BaselineKind::Naive,
                5,
                episode,
                config,
                &observer,
                true,
            )
            .expect("episode");
            steps.extend(tracker.recorded.map(|r| r.into_steps()).unwrap_or_default());
        }
    }
    steps
}

#[test]
fn calibration_recovers_the_reference_weights() {
    let game = WorldConfig::default().game;
    for style in DrivingStyle::ALL {
        let steps = trajectories(*style, 80);
        let settings = CalibrationSettings {
            horizon_s: game.horizon_s,
            dt_s: 0.1,
            target_speed_mps: game.style(*style).target_speed_mps,
            max_decel_mps2: 4.0,
            accel_noise_mps2: 0.3,
            iterations: 400,
        };
        let fit = calibrate(
            &steps,
            &settings,
            game.style(*style).weights.destination_distance,
        )
        .expect("data");
        let truth = reference_ratio(&game, *style);
        eprintln!(
            "{style}: {} steps used; safety ratio {:.2} (reference {:.2}), braking distance {:.1} m, beta {:.2} (true {TRUE_BETA})",
            fit.steps_used,
            fit.safety_ratio,
            truth,
            fit.braking_distance_m,
            fit.beta_at_reference_scale
        );
        assert!(fit.steps_used > 500);
        // The braking distance (what decides behaviour) within 25 % for every style.
        assert!(
            (fit.safety_ratio / truth - 1.0).abs() < 0.25,
            "{style}: ratio {} vs {truth}",
            fit.safety_ratio
        );
        // Rationality within 15 % where humans decide at short range. Conservative humans
        // decide 51 m out, where their belief that a conservative AV would brake matters and
        // the fit, which uses what the AV actually did, reads the difference as noise: its
        // beta comes out about half the truth (a known limit of this fit, stated in the docs).
        if *style != DrivingStyle::Conservative {
            assert!(
                (fit.beta_at_reference_scale / TRUE_BETA - 1.0).abs() < 0.15,
                "{style}: beta {}",
                fit.beta_at_reference_scale
            );
        } else {
            assert!(
                fit.beta_at_reference_scale > 0.3 * TRUE_BETA
                    && fit.beta_at_reference_scale < TRUE_BETA
            );
        }
    }
}

#[test]
fn calibration_recovers_the_mixed_populations_median_weights() {
    // Each mixed human has its own weights, strength and reaction time: the recording pairs
    // the state a human decided in with what it did a reaction time later, and what each of
    // the game's actions would have had it do (the simulator's truth).
    let config = WorldConfig {
        humans: HumanPopulation::Mixed,
        ..WorldConfig::default()
    };
    for style in DrivingStyle::ALL {
        let steps = recorded(&config, *style, 240, ScenarioKind::ALL);
        assert!(steps.iter().any(|s| s.options_realised_mps2.is_some()));
        let spreads = config.mixed_population.spreads(*style);
        let settings = CalibrationSettings {
            horizon_s: config.game.horizon_s,
            dt_s: config.dt_s,
            target_speed_mps: spreads.target_speed_mps.centre(),
            max_decel_mps2: 4.0,
            accel_noise_mps2: 0.3,
            iterations: 400,
        };
        let w_dest = config.game.style(*style).weights.destination_distance;
        let fit = calibrate(&steps, &settings, w_dest).expect("data");
        // The population's median ratio is the reference's (its factors have median 1).
        let median = reference_ratio(&config.game, *style);
        eprintln!(
            "mixed {style}: {} steps used; ratio {:.2} (median {median:.2}), beta {:.2} (median {})",
            fit.steps_used,
            fit.safety_ratio,
            fit.beta_at_reference_scale,
            spreads.rationality.centre()
        );
        assert!(fit.steps_used > 500, "{style}: {}", fit.steps_used);
        let (ratio, beta) = (
            fit.safety_ratio / median,
            fit.beta_at_reference_scale / spreads.rationality.centre(),
        );
        // Pooling humans of different weights, and fitting against what the AV did rather
        // than what each human expected of it, reads part of the spread as noise: beta comes
        // out low, and for conservative humans, who decide 50 m out where that expectation
        // matters most, low by a factor of four and the ratio a third high (as for the
        // reference's conservative humans above, more so). Ignoring the humans' reaction time
        // and strength put the aggressive ratio a third low and the conservative one five times
        // high, with beta a seventieth of the truth.
        if *style == DrivingStyle::Conservative {
            assert!(
                (1.0..1.45).contains(&ratio),
                "{style}: ratio {ratio} of the median"
            );
            assert!(
                (0.15..1.0).contains(&beta),
                "{style}: beta {beta} of the median"
            );
        } else {
            assert!(
                (ratio - 1.0).abs() < 0.15,
                "{style}: ratio {ratio} of the median"
            );
            assert!(
                (0.4..1.2).contains(&beta),
                "{style}: beta {beta} of the median"
            );
        }
    }
}
