//! Maximum-entropy IRL recovers the weights of simulated humans.

use evaluation::observer_eval::run_observed_episode;
use ipc_schema::{DrivingStyle, ScenarioKind};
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
                &config,
                &observer,
                true,
            )
            .expect("episode");
            steps.extend(tracker.recorded.unwrap_or_default());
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
