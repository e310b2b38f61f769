//! Retrieval against an independent brute-force reference, and the ablation modes.

mod common;

use common::*;
use ipc_schema::{DrivingStyle, EmptyLayerRule, HvIntent, MetaAction, ScenarioKind};
use memory_index::*;

/// The paper's definition, written as plainly as possible: layer 1 = the k nearest records of
/// the block strictly within the radius (ties: earlier record first), layer 2 = the highest
/// cosine among them (ties: the nearer one); with a vote margin, the records within it of the
/// best cosine vote for their actions, each weighted by 1 - distance / radius times how far
/// into the margin its cosine is, (cosine - (best - margin)) / margin (each at least 0.05; ties
/// to the action listed first), and the winning action's highest cosine answers.
fn reference(memory: &Memory, q: &Query, style: Option<DrivingStyle>) -> Option<u64> {
    let cfg = memory.config();
    let mut layer1: Vec<(f32, usize)> = memory
        .records()
        .iter()
        .enumerate()
        .filter(|(_, r)| {
            r.provenance.scenario == q.scenario && style.is_none_or(|s| r.block_style == s)
        })
        .map(|(i, r)| (r.features.distance(&q.features, &cfg.weights), i))
        .filter(|(d, _)| *d < cfg.radius)
        .collect();
    // Records are visited in block order; block order is insertion order.
    layer1.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    layer1.truncate(cfg.max_candidates);
    let cosine = |i: usize| -> f32 {
        let e = memory.embedding(memory.records()[i].experience_index);
        e.iter()
            .zip(q.experience_embedding)
            .map(|(a, b)| a * b)
            .sum()
    };
    let highest = |allowed: &dyn Fn(usize) -> bool| {
        let mut best: Option<(f32, usize)> = None;
        for &(_, i) in &layer1 {
            let cos = cosine(i);
            if allowed(i) && best.is_none_or(|(c, _)| cos > c + 1e-6) {
                best = Some((cos, i));
            }
        }
        best
    };
    let (best_cosine, best) = highest(&|_| true)?;
    if cfg.layer2_vote_margin <= 0.0 {
        return Some(memory.records()[best].id);
    }
    let voting = |i: usize| cosine(i) >= best_cosine - cfg.layer2_vote_margin;
    let actions = [MetaAction::Idle, MetaAction::Faster, MetaAction::Slower];
    let votes = actions.map(|action| {
        layer1
            .iter()
            .filter(|(_, i)| voting(*i) && memory.records()[*i].action == action)
            .map(|(d, i)| {
                let matching =
                    (cosine(*i) - (best_cosine - cfg.layer2_vote_margin)) / cfg.layer2_vote_margin;
                (1.0 - d / cfg.radius).max(0.05) * matching.max(0.05)
            })
            .sum::<f32>()
    });
    let mut winner = 0;
    for k in 1..3 {
        if votes[k] > votes[winner] {
            winner = k;
        }
    }
    let answer =
        highest(&|i| voting(i) && memory.records()[i].action == actions[winner]).map(|(_, i)| i);
    Some(memory.records()[answer.unwrap_or(best)].id)
}

/// The concatenated ablation spelled out: build each [scenario * scale, embedding] vector,
/// normalise, take the highest cosine in the style's block (ties: earlier record).
fn reference_concatenated(memory: &Memory, q: &Query) -> Option<(u64, f32)> {
    let cfg = memory.config();
    let vector = |f: &ScenarioFeatures, e: &[f32]| {
        let mut v: Vec<f32> = f
            .scaled(&cfg.weights)
            .iter()
            .map(|x| x * cfg.concatenated_scenario_scale)
            .collect();
        v.extend_from_slice(e);
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.into_iter().map(|x| x / n).collect::<Vec<f32>>()
    };
    let query = vector(&q.features, q.experience_embedding);
    let mut best: Option<(f32, u64)> = None;
    for r in memory.records() {
        if r.provenance.scenario != q.scenario || r.block_style != q.style {
            continue;
        }
        let v = vector(&r.features, memory.embedding(r.experience_index));
        let cos: f32 = v.iter().zip(&query).map(|(a, b)| a * b).sum();
        if best.is_none_or(|(c, _)| cos > c + 1e-5) {
            best = Some((cos, r.id));
        }
    }
    best.map(|(c, id)| (id, c))
}

fn build(n: usize, quantised: bool, seed: u64) -> Memory {
    let mut g = Gen(seed);
    let mut memory = Memory::new(DIM, RetrievalConfig::default());
    for id in 0..n {
        let scenario = g.pick(ScenarioKind::ALL);
        memory
            .push(id as u64 + 1, record(&mut g, scenario, quantised))
            .expect("push");
    }
    memory.rebuild();
    memory
}

fn check_against_reference(memory: &Memory, seed: u64) {
    let mut g = Gen(seed);
    let mut hits = 0;
    for _ in 0..2000 {
        let scenario = g.pick(ScenarioKind::ALL);
        let probe = record(&mut g, scenario, false);
        let q = Query {
            scenario: probe.provenance.scenario,
            style: probe.block_style,
            features: probe.features,
            experience_embedding: &probe.embedding,
        };
        for (mode, style) in [
            (RetrievalMode::TwoLayer, Some(q.style)),
            (RetrievalMode::NoPartition, None),
        ] {
            let tree = memory.retrieve(&q, mode, false).expect("retrieve");
            let scan = memory.retrieve(&q, mode, true).expect("retrieve");
            assert_eq!(tree, scan, "tree and scan differ");
            assert_eq!(tree.record_id, reference(memory, &q, style));
            hits += usize::from(tree.record_id.is_some());
        }
        let concatenated = memory
            .retrieve(&q, RetrievalMode::Concatenated, false)
            .expect("retrieve");
        match reference_concatenated(memory, &q) {
            None => assert!(concatenated.is_fallback()),
            // Equal up to float summation order: near-ties may pick another record of the
            // same score.
            Some((id, cosine)) => assert!(
                concatenated.record_id == Some(id) || (concatenated.cosine - cosine).abs() < 1e-5,
                "{concatenated:?} vs {id} at {cosine}"
            ),
        }
    }
    assert!(hits > 500, "queries should mostly find memories ({hits})");
}

#[test]
fn retrieval_equals_brute_force_on_random_data() {
    check_against_reference(&build(20_000, false, 11), 5);
}

#[test]
fn retrieval_equals_brute_force_on_structured_data_with_ties() {
    // Integer features: many exact ties in distance, the hard case for tie-breaking.
    check_against_reference(&build(20_000, true, 13), 17);
}

fn one(
    features: [f32; 5],
    style: DrivingStyle,
    action: MetaAction,
    instruction: &str,
    emb_seed: u64,
) -> NewRecord {
    NewRecord {
        block_style: style,
        features: ScenarioFeatures(features),
        experience: Experience {
            intent: HvIntent::Yield,
            style,
            instruction: instruction.into(),
            said_intent: None,
            ehmi: "I will go first".into(),
        },
        embedding: embedding(emb_seed),
        action,
        provenance: Provenance {
            scenario: ScenarioKind::Intersection,
            episode_seed: 1,
            step: 0,
            model_tag: "t".into(),
            reflection: None,
        },
    }
}

#[test]
fn ablation_modes_behave_as_defined() {
    let mut memory = Memory::new(DIM, RetrievalConfig::default());
    // Conservative block: near and matching text says FASTER.
    memory
        .push(
            1,
            one(
                [-1.0, 20.0, 3.0, 5.0, 0.0],
                DrivingStyle::Conservative,
                MetaAction::Faster,
                "I will stop",
                1,
            ),
        )
        .expect("push");
    // General block: nearer still, says SLOWER.
    memory
        .push(
            2,
            one(
                [-1.0, 20.0, 3.0, 4.5, 0.0],
                DrivingStyle::General,
                MetaAction::Slower,
                "I will stop",
                1,
            ),
        )
        .expect("push");
    // Conservative block: also near, other text, IDLE.
    memory
        .push(
            3,
            one(
                [-1.0, 21.0, 3.0, 5.0, 0.0],
                DrivingStyle::Conservative,
                MetaAction::Idle,
                "whatever",
                2,
            ),
        )
        .expect("push");
    memory.rebuild();
    let probe = embedding(1);
    let q = Query {
        scenario: ScenarioKind::Intersection,
        style: DrivingStyle::Conservative,
        features: ScenarioFeatures([-1.0, 20.0, 3.0, 4.6, 0.0]),
        experience_embedding: &probe,
    };
    // Two-layer in the conservative block: records 1 and 3 pass layer 1; 1 matches the text.
    let full = memory
        .retrieve(&q, RetrievalMode::TwoLayer, false)
        .expect("r");
    assert_eq!((full.record_id, full.action), (Some(1), MetaAction::Faster));
    assert_eq!(full.candidates, 2);
    assert!((full.cosine - 1.0).abs() < 1e-5);
    // Without partition the general record (same text, nearer) wins.
    let pooled = memory
        .retrieve(&q, RetrievalMode::NoPartition, false)
        .expect("r");
    assert_eq!(pooled.record_id, Some(2));
    assert_eq!(pooled.block.style, None);
    // Concatenated: one cosine over [scenario, experience] in the style's block.
    let concat = memory
        .retrieve(&q, RetrievalMode::Concatenated, false)
        .expect("r");
    assert_eq!(concat.record_id, Some(1));
    assert_eq!(concat.candidates, 2);
    // Nothing within the radius: the safe fallback, marked as such.
    let far = Query {
        features: ScenarioFeatures([1.0, 90.0, -15.0, 40.0, 3.0]),
        ..q
    };
    let fallback = memory
        .retrieve(&far, RetrievalMode::TwoLayer, false)
        .expect("r");
    assert!(fallback.is_fallback());
    assert_eq!(fallback.action, MetaAction::Slower);
    // An empty block (aggressive) falls back too.
    let empty = Query {
        style: DrivingStyle::Aggressive,
        ..q
    };
    assert!(
        memory
            .retrieve(&empty, RetrievalMode::TwoLayer, false)
            .expect("r")
            .is_fallback()
    );
    // The other empty-layer rule takes the nearest anyway.
    let mut anyway = Memory::new(
        DIM,
        RetrievalConfig {
            empty_rule: EmptyLayerRule::Nearest,
            ..RetrievalConfig::default()
        },
    );
    for r in memory.records() {
        anyway
            .push(
                r.id,
                one(
                    r.features.0,
                    r.block_style,
                    r.action,
                    &r.experience.instruction,
                    if r.id == 3 { 2 } else { 1 },
                ),
            )
            .expect("push");
    }
    anyway.rebuild();
    assert!(
        anyway
            .retrieve(&far, RetrievalMode::TwoLayer, false)
            .expect("r")
            .record_id
            .is_some()
    );
    // `all-styles`: the empty aggressive block borrows from every style's records, within the
    // same radius, and says which block answered; nothing within the radius stays a fallback.
    let mut borrowing = memory.clone();
    borrowing.set_config(RetrievalConfig {
        empty_rule: EmptyLayerRule::AllStyles,
        ..RetrievalConfig::default()
    });
    let borrowed = borrowing
        .retrieve(&empty, RetrievalMode::TwoLayer, false)
        .expect("r");
    assert_eq!(
        (borrowed.record_id, borrowed.block.style),
        (pooled.record_id, None)
    );
    let own = borrowing
        .retrieve(&q, RetrievalMode::TwoLayer, false)
        .expect("r");
    assert_eq!(own, full, "a block that answers is not left");
    let silent = borrowing
        .retrieve(&far, RetrievalMode::TwoLayer, false)
        .expect("r");
    assert!(silent.is_fallback());
    assert_eq!(
        (silent.action, silent.block.style),
        (MetaAction::Slower, None)
    );
}

/// Inside the conflict zone layer 1 matches only states inside it, and a silent memory there
/// drives out of the zone instead of stopping in the human's path.
#[test]
fn inside_the_conflict_zone_only_states_inside_it_answer() {
    let mut memory = Memory::new(DIM, RetrievalConfig::default());
    // The AV stopped at the line, 2 m before the zone (its edge 3 m before the point): SLOWER.
    let waiting = one(
        [-1.0, 5.0, 1.0, -20.0, -8.0],
        DrivingStyle::General,
        MetaAction::Slower,
        "I will stop",
        1,
    );
    memory.push(1, waiting).expect("push");
    memory.rebuild();
    let probe = embedding(1);
    let query = |d: f32| Query {
        scenario: ScenarioKind::Intersection,
        style: DrivingStyle::General,
        features: ScenarioFeatures([-1.0, d, 1.0, -20.0, -8.0]),
        experience_embedding: &probe,
    };
    let before = memory
        .retrieve(&query(4.0), RetrievalMode::TwoLayer, false)
        .expect("r");
    assert_eq!(
        (before.record_id, before.action),
        (Some(1), MetaAction::Slower)
    );
    // 4 m on, inside the zone: the same record is 4 m away by the features, yet no candidate.
    let inside = memory
        .retrieve(&query(1.0), RetrievalMode::TwoLayer, false)
        .expect("r");
    assert!(inside.is_fallback());
    assert_eq!(inside.action, MetaAction::Faster);
    // A record from inside the zone answers there.
    let crossing = one(
        [-1.0, 0.0, 1.0, -20.0, -8.0],
        DrivingStyle::General,
        MetaAction::Idle,
        "I will stop",
        1,
    );
    memory.push(2, crossing).expect("push");
    memory.rebuild();
    let inside = memory
        .retrieve(&query(1.0), RetrievalMode::TwoLayer, false)
        .expect("r");
    assert_eq!(
        (inside.record_id, inside.action),
        (Some(2), MetaAction::Idle)
    );
}

#[test]
fn bad_queries_are_errors_not_panics() {
    let memory = build(100, false, 3);
    let short = vec![0.5f32; DIM - 1];
    let q = Query {
        scenario: ScenarioKind::Merge,
        style: DrivingStyle::General,
        features: ScenarioFeatures([0.0; 5]),
        experience_embedding: &short,
    };
    assert!(matches!(
        memory.retrieve(&q, RetrievalMode::TwoLayer, false),
        Err(MemoryError::DimensionMismatch { .. })
    ));
    let e = embedding(1);
    let nan = Query {
        features: ScenarioFeatures([f32::NAN, 0.0, 0.0, 0.0, 0.0]),
        experience_embedding: &e,
        ..q
    };
    assert!(matches!(
        memory.retrieve(&nan, RetrievalMode::TwoLayer, false),
        Err(MemoryError::BadFeatures(_))
    ));
}

#[test]
fn equal_experiences_share_one_embedding() {
    let memory = build(5_000, false, 21);
    // 3 intents x 3 styles x (silence + 3 instructions x 3 readings) x 2 eHMI texts at most.
    assert!(
        memory.experience_count() <= 180,
        "{}",
        memory.experience_count()
    );
}

#[test]
fn insertion_filter_follows_the_reference_rule() {
    let mut memory = Memory::new(DIM, RetrievalConfig::default());
    let base = one(
        [-1.0, 20.0, 3.0, 5.0, 0.0],
        DrivingStyle::General,
        MetaAction::Faster,
        "I will stop",
        1,
    );
    memory.push(1, base.clone()).expect("push");
    memory.rebuild();
    let policy = InsertionPolicy::default();
    let e = embedding(1);
    let candidate = |features: [f32; 5], action, now: f64, next: f64| insertion::Candidate {
        scenario: ScenarioKind::Intersection,
        block_style: DrivingStyle::General,
        features: Box::leak(Box::new(ScenarioFeatures(features))),
        embedding: &e,
        action,
        delta_ttcp_now_s: now,
        delta_ttcp_next_s: next,
        reflected: false,
    };
    use memory_index::insertion;
    // Tight conflict made tighter: skipped.
    assert_eq!(
        policy.decide(
            &memory,
            &candidate([0.0, 50.0, 2.0, 0.0, 0.0], MetaAction::Idle, 2.0, 1.5)
        ),
        InsertionDecision::SkipTightens
    );
    // Tight conflict loosened: kept.
    assert_eq!(
        policy.decide(
            &memory,
            &candidate([0.0, 50.0, 2.0, 0.0, 0.0], MetaAction::Idle, 2.0, 2.5)
        ),
        InsertionDecision::Keep
    );
    // Loose conflict: kept even if it tightens.
    assert_eq!(
        policy.decide(
            &memory,
            &candidate([0.0, 50.0, 8.0, 0.0, 0.0], MetaAction::Idle, 8.0, 7.0)
        ),
        InsertionDecision::Keep
    );
    // Near-duplicate with the same action: skipped; with another action: kept.
    assert_eq!(
        policy.decide(
            &memory,
            &candidate([-1.0, 21.0, 3.0, 5.0, 0.0], MetaAction::Faster, 8.0, 8.0)
        ),
        InsertionDecision::SkipDuplicate { record_id: 1 }
    );
    assert_eq!(
        policy.decide(
            &memory,
            &candidate([-1.0, 21.0, 3.0, 5.0, 0.0], MetaAction::Slower, 8.0, 8.0)
        ),
        InsertionDecision::Keep
    );
    // A reflected candidate is kept whatever it does to the conflict, and names the
    // unreflected near duplicates it contradicts.
    let reflected = insertion::Candidate {
        reflected: true,
        ..candidate([-1.0, 21.0, 3.0, 5.0, 0.0], MetaAction::Slower, 2.0, 1.0)
    };
    assert_eq!(policy.decide(&memory, &reflected), InsertionDecision::Keep);
    assert_eq!(policy.contradicted_by(&memory, &reflected), vec![1]);
    let agreeing = insertion::Candidate {
        reflected: true,
        ..candidate([-1.0, 21.0, 3.0, 5.0, 0.0], MetaAction::Faster, 2.0, 1.0)
    };
    assert!(policy.contradicted_by(&memory, &agreeing).is_empty());
    // Once a reflected record is stored, an unreflected candidate that contradicts it is
    // skipped, and the reflected record is never named for removal.
    let mut record = one(
        [-1.0, 20.5, 3.0, 5.0, 0.0],
        DrivingStyle::General,
        MetaAction::Slower,
        "I will stop",
        1,
    );
    record.provenance.reflection = Some(memory_index::Reflection {
        original: MetaAction::Faster,
        outcomes: Vec::new(),
    });
    memory.push(2, record).expect("push");
    assert_eq!(
        policy.decide(
            &memory,
            &candidate([-1.0, 21.0, 3.0, 5.0, 0.0], MetaAction::Faster, 8.0, 8.0)
        ),
        InsertionDecision::SkipContradicts { record_id: 2 }
    );
    let faster_reflected = insertion::Candidate {
        reflected: true,
        ..candidate([-1.0, 21.0, 3.0, 5.0, 0.0], MetaAction::Faster, 8.0, 8.0)
    };
    assert!(
        policy
            .contradicted_by(&memory, &faster_reflected)
            .is_empty()
    );
}

#[test]
fn concatenated_retrieval_through_hnsw_finds_the_exact_best_in_99_percent_of_queries() {
    let mut memory = build(6_000, false, 23);
    memory.set_config(RetrievalConfig {
        hnsw_min_block_records: 0,
        ..RetrievalConfig::default()
    });
    let mut g = Gen(29);
    let (mut found, queries) = (0usize, 1000usize);
    for _ in 0..queries {
        let scenario = g.pick(ScenarioKind::ALL);
        let probe = record(&mut g, scenario, false);
        let q = Query {
            scenario: probe.provenance.scenario,
            style: probe.block_style,
            features: probe.features,
            experience_embedding: &probe.embedding,
        };
        let (_, cosine) = reference_concatenated(&memory, &q).expect("a non-empty block");
        let exact = memory
            .retrieve(&q, RetrievalMode::Concatenated, true)
            .expect("exact");
        assert!(
            (exact.cosine - cosine).abs() < 1e-5,
            "{exact:?} vs {cosine}"
        );
        let approximate = memory
            .retrieve(&q, RetrievalMode::Concatenated, false)
            .expect("hnsw");
        assert!(approximate.record_id.is_some());
        assert!(
            approximate.cosine <= cosine + 1e-4,
            "{approximate:?} vs {cosine}"
        );
        found += usize::from(approximate.cosine >= cosine - 1e-5);
    }
    assert!(found * 100 >= queries * 99, "{found} of {queries}");
}

/// `v` moved a fraction `t` towards `other`, as a unit vector.
fn blend(v: &[f32], other: &[f32], t: f32) -> Vec<f32> {
    let mut out: Vec<f32> = v
        .iter()
        .zip(other)
        .map(|(a, b)| (1.0 - t) * a + t * b)
        .collect();
    let n = out.iter().map(|x| x * x).sum::<f32>().sqrt();
    out.iter_mut().for_each(|x| *x /= n);
    out
}

#[test]
fn layer_two_votes_among_records_that_match_about_equally() {
    let query_embedding = embedding(1);
    let build = |margin: f32| {
        let mut memory = Memory::new(
            DIM,
            RetrievalConfig {
                layer2_vote_margin: margin,
                ..RetrievalConfig::default()
            },
        );
        // Three records of the query's situation, phrased otherwise, chose FASTER...
        for (k, words) in ["I will stop", "I'll wait", "go ahead"].iter().enumerate() {
            let mut r = one(
                [-1.0, 20.0 + k as f32 * 0.5, 3.0, 5.0, 0.0],
                DrivingStyle::General,
                MetaAction::Faster,
                words,
                0,
            );
            r.embedding = blend(&query_embedding, &embedding(10 + k as u64), 0.2);
            memory.push(k as u64 + 1, r).expect("push");
        }
        // ...one farther away, phrased exactly as the query, chose SLOWER.
        let mut odd = one(
            [-1.0, 24.0, 3.0, 5.0, 0.0],
            DrivingStyle::General,
            MetaAction::Slower,
            "no problem",
            0,
        );
        odd.embedding = query_embedding.clone();
        memory.push(4, odd).expect("push");
        memory.rebuild();
        memory
    };
    let query = |memory: &Memory| {
        let q = Query {
            scenario: ScenarioKind::Intersection,
            style: DrivingStyle::General,
            features: ScenarioFeatures([-1.0, 20.0, 3.0, 5.0, 0.0]),
            experience_embedding: &query_embedding,
        };
        let found = memory
            .retrieve(&q, RetrievalMode::TwoLayer, false)
            .expect("retrieve");
        assert_eq!(
            found,
            memory
                .retrieve(&q, RetrievalMode::TwoLayer, true)
                .expect("scan")
        );
        assert_eq!(found.record_id, reference(memory, &q, Some(q.style)));
        found
    };
    let reference_rule = query(&build(0.0));
    assert_eq!(
        (reference_rule.record_id, reference_rule.action),
        (Some(4), MetaAction::Slower)
    );
    let voted = query(&build(LAYER2_VOTE_MARGIN));
    assert_eq!(voted.action, MetaAction::Faster, "{voted:?}");
    assert!(voted.cosine > 1.0 - LAYER2_VOTE_MARGIN, "{voted:?}");
}

/// A unit vector at cosine `c` from the first axis.
fn at_cosine(c: f32) -> Vec<f32> {
    let mut v = vec![0.0; DIM];
    v[0] = c;
    v[1] = (1.0 - c * c).sqrt();
    v
}

/// The traced merge standoff: the query's own words in the nearest record (FASTER) against a
/// near-synonym a little farther (SLOWER) and a phrasing that barely makes the margin, farther
/// still (SLOWER). Counted by nearness alone the two SLOWER records outvote the exact match;
/// weighed by how well each phrasing matches, the exact match wins.
#[test]
fn a_phrasing_at_the_edge_of_the_margin_weighs_little() {
    let mut memory = Memory::new(DIM, RetrievalConfig::default());
    let records = [
        ([-1.0, 11.2, 20.0, -8.7, 0.0], MetaAction::Faster, 1.0),
        ([-1.0, 13.8, 20.0, -8.0, 0.2], MetaAction::Slower, 0.988),
        ([-1.0, 9.1, 20.0, -11.6, 0.1], MetaAction::Slower, 0.925),
    ];
    for (k, (features, action, c)) in records.into_iter().enumerate() {
        let words = ["I will stop", "Please, I'll stop", "Right, you go"][k];
        let mut r = one(features, DrivingStyle::General, action, words, 0);
        r.embedding = at_cosine(c);
        memory.push(k as u64 + 1, r).expect("push");
    }
    memory.rebuild();
    let query_embedding = at_cosine(1.0);
    let q = Query {
        scenario: ScenarioKind::Intersection,
        style: DrivingStyle::General,
        features: ScenarioFeatures([-1.0, 11.7, 20.0, -8.2, 0.0]),
        experience_embedding: &query_embedding,
    };
    let found = memory
        .retrieve(&q, RetrievalMode::TwoLayer, false)
        .expect("retrieve");
    assert_eq!(
        (found.record_id, found.action),
        (Some(1), MetaAction::Faster)
    );
    assert_eq!(found.record_id, reference(&memory, &q, Some(q.style)));
    assert_eq!(found.candidates, 3);
}
