//! The simulated humans' style shows in who goes first: over the same seeded one-on-one
//! encounters, aggressive humans pass the conflict point ahead of the AV more often than
//! general ones, and general ones more often than conservative ones.

use ipc_schema::{DrivingStyle, ScenarioKind};
use sim::metrics::FirstThrough;
use sim::{BaselineKind, EpisodeKind, WorldConfig};

const ENCOUNTERS: u64 = 240;

/// Share of encounters in which the human went through the conflict zone first.
fn human_first_share(scenario: ScenarioKind, style: DrivingStyle, policy: BaselineKind) -> f64 {
    let config = WorldConfig::default();
    let mut human_first = 0;
    let mut decided = 0;
    for episode in 0..ENCOUNTERS {
        let kind = EpisodeKind {
            scenario,
            hv_count: 1,
            style: Some(style),
        };
        // Same seeds for every style: the encounters differ only in the human's style.
        let run = sim::run_baseline_episode(kind, policy, 2026, episode, &config, false, false)
            .expect("episode runs");
        if let Some(first) = run.record.metrics.interactions.first() {
            match first.first_through {
                FirstThrough::Hv => {
                    human_first += 1;
                    decided += 1;
                }
                FirstThrough::Av => decided += 1,
                FirstThrough::Neither => {}
            }
        }
    }
    assert!(
        decided as u64 >= ENCOUNTERS / 2,
        "{scenario} {style}: only {decided} decided encounters"
    );
    human_first as f64 / decided as f64
}

fn check(scenario: ScenarioKind, policy: BaselineKind) {
    let shares: Vec<f64> = DrivingStyle::ALL
        .iter()
        .map(|&style| human_first_share(scenario, style, policy))
        .collect();
    eprintln!(
        "{scenario} vs {}: human first aggressive {:.3}, general {:.3}, conservative {:.3}",
        policy.as_str(),
        shares[0],
        shares[1],
        shares[2]
    );
    assert!(
        shares[0] > shares[1],
        "{scenario}/{}: aggressive {shares:?}",
        policy.as_str()
    );
    assert!(
        shares[1] > shares[2],
        "{scenario}/{}: general vs conservative {shares:?}",
        policy.as_str()
    );
}

#[test]
fn style_orders_who_goes_first_against_a_constant_speed_av() {
    // At the merge a non-reacting AV leaves the order to the start positions for aggressive
    // and general humans alike (both 52 % first), so only the reacting AV is checked there.
    for scenario in [ScenarioKind::Intersection, ScenarioKind::Roundabout] {
        check(scenario, BaselineKind::Naive);
    }
}

#[test]
fn style_orders_who_goes_first_against_the_idm_av() {
    for scenario in ScenarioKind::ALL {
        check(*scenario, BaselineKind::Idm);
    }
}
