//! Shared builders for the memory tests (included with `mod common;`).
#![allow(dead_code)]

use ipc_schema::{DrivingStyle, HvIntent, MetaAction, ScenarioKind};
use memory_index::{Experience, NewRecord, Provenance, ScenarioFeatures};

pub const DIM: usize = 16;

/// Deterministic xorshift.
pub struct Gen(pub u64);

impl Gen {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    pub fn unit(&mut self) -> f32 {
        (self.next() % 1_000_000) as f32 / 1_000_000.0
    }
    pub fn pick<T: Copy>(&mut self, items: &[T]) -> T {
        items[(self.next() % items.len() as u64) as usize]
    }
}

/// A unit embedding determined by `seed`.
pub fn embedding(seed: u64) -> Vec<f32> {
    let mut g = Gen(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let mut v: Vec<f32> = (0..DIM).map(|_| g.unit() - 0.5).collect();
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.iter_mut().for_each(|x| *x /= n);
    v
}

pub fn record(g: &mut Gen, scenario: ScenarioKind, quantised: bool) -> NewRecord {
    let q = |x: f32| if quantised { x.round() } else { x };
    let intent = g.pick(&[HvIntent::Yield, HvIntent::Rush, HvIntent::Unknown]);
    let style = g.pick(DrivingStyle::ALL);
    let instruction = g
        .pick(&["I will yield", "I will go first", "", "after you"])
        .to_string();
    let ehmi = g.pick(&["I will go first", "I will yield"]).to_string();
    // None: a record as schema 1 kept it.
    let said_intent = g.pick(&[None, Some(HvIntent::Rush), Some(HvIntent::Unknown)]);
    let experience = Experience {
        intent,
        style,
        instruction,
        said_intent,
        ehmi,
    };
    let text_seed = experience
        .text()
        .bytes()
        .fold(7u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64));
    NewRecord {
        block_style: style,
        features: ScenarioFeatures([
            memory_index::features::instruction_sign(intent),
            q(g.unit() * 80.0 - 10.0),
            q(g.unit() * 40.0 - 20.0),
            q(g.unit() * 60.0 - 30.0),
            q(g.unit() * 10.0 - 5.0),
        ]),
        embedding: embedding(text_seed),
        experience,
        action: g.pick(&[MetaAction::Idle, MetaAction::Faster, MetaAction::Slower]),
        provenance: Provenance {
            scenario,
            episode_seed: g.next(),
            step: (g.next() % 200) as u32,
            model_tag: "test".into(),
            reflection: None,
        },
    }
}

pub fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ar-memory-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}
