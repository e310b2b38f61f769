//! A learned AV policy: an actor-critic MLP over the scene the Actor sees, its three
//! meta-actions as outputs. `actor-reasoner ppo train` fits it (with candle's autograd, in the
//! `ppo` crate); here it only acts, in plain Rust, so the simulator needs no tensor library.
//!
//! Observation ([`OBSERVATION_DIM`] numbers, each scaled to about [-2, 2]):
//!
//! | index | what | scale |
//! |---|---|---|
//! | 0, 1 | AV speed, acceleration | / 10 m/s, / 4 m/s² |
//! | 2..5 | scenario one-hot (intersection, roundabout, merge) | - |
//! | 5..7 | leader in the AV's lane: present, gap | gap / 50 m |
//! | 7..15 | the opponent (smallest \|delta TTCP\|, as the Actor picks it) | see below |
//! | 15..23 | the next human by \|delta TTCP\| | see below |
//!
//! Per human: present, AV and human distance to the conflict point (/ 50 m), delta TTCP
//! (/ 10 s), AV and human TTCP (/ 10 s), human speed (/ 10 m/s), human acceleration (/ 4 m/s²).
//! What humans say is not observed: reading words is the Reasoner's work, and the paper's PPO
//! baseline drives from motion alone.

use crate::policy::Policy;
use crate::world::{AvCommand, World};
use ipc_schema::{ConflictKind, MetaAction, ScenarioKind};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;

pub const OBSERVATION_DIM: usize = 23;
/// The actions, in the order of the network's outputs.
pub const ACTIONS: [MetaAction; 3] = [MetaAction::Slower, MetaAction::Idle, MetaAction::Faster];
/// The policy decides every this many simulator steps (0.5 s) and holds its action between:
/// one decision to brake takes 2 m/s off, so exploring a yield is a few decisions, not dozens.
pub const DECISION_STEPS: u32 = 5;
/// Written into every policy file, checked on load: a file for other features or another
/// decision interval is refused.
pub const OBSERVATION_VERSION: &str =
    "ar-ppo-observation-2 (23 features, a decision every 5 steps)";
const HUMAN_FEATURES: usize = 8;

/// The policy trained in this repository (`docs/PPO.md` gives the command that rebuilds it).
static SHIPPED: &[u8] = include_bytes!("../policies/ppo.safetensors");

/// What the policy sees of `world`, from the AV's scene frame.
pub fn observe(world: &World) -> [f32; OBSERVATION_DIM] {
    let scene = world.scene_frame(0);
    let mut out = [0.0f32; OBSERVATION_DIM];
    let av = world.av();
    out[0] = (av.speed_mps / 10.0) as f32;
    out[1] = (av.accel_mps2 / 4.0) as f32;
    let scenario_slot = match world.scenario().kind {
        ScenarioKind::Intersection => 2,
        ScenarioKind::Roundabout => 3,
        ScenarioKind::Merge => 4,
    };
    out[scenario_slot] = 1.0;
    if let Some((gap_m, _)) = world.leader_of(0) {
        out[5] = 1.0;
        out[6] = (gap_m / 50.0).clamp(0.0, 2.0) as f32;
    }
    let (Ok(others), Ok(conflicts)) = (scene.others(), scene.conflicts()) else {
        return out;
    };
    let mut ranked: Vec<(f64, usize)> = conflicts
        .iter()
        .enumerate()
        .filter(|(_, c)| {
            c.kind().is_ok_and(|k| k != ConflictKind::None)
                && !(c.ego_distance_to_conflict_m < 0.0 && c.other_distance_to_conflict_m < 0.0)
                && c.delta_ttcp_s.is_finite()
        })
        .map(|(i, c)| (c.delta_ttcp_s.abs(), i))
        .collect();
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for (slot, &(_, i)) in ranked.iter().take(2).enumerate() {
        let (c, hv) = (&conflicts[i], &others[i]);
        let scaled = [
            1.0,
            (c.ego_distance_to_conflict_m / 50.0).clamp(-2.0, 2.0),
            (c.other_distance_to_conflict_m / 50.0).clamp(-2.0, 2.0),
            (c.delta_ttcp_s / 10.0).clamp(-2.0, 2.0),
            (c.ego_ttcp_s / 10.0).clamp(0.0, 2.0),
            (c.other_ttcp_s / 10.0).clamp(0.0, 2.0),
            (hv.speed_mps / 10.0).clamp(-2.0, 2.0),
            (hv.acceleration_mps2 / 4.0).clamp(-2.0, 2.0),
        ];
        let start = 7 + slot * HUMAN_FEATURES;
        for (k, v) in scaled.into_iter().enumerate() {
            out[start + k] = if v.is_finite() { v as f32 } else { 0.0 };
        }
    }
    out
}

#[derive(Debug, thiserror::Error)]
pub enum PolicyFileError {
    #[error("reading {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("writing {path}: {source}")]
    Write {
        path: String,
        source: safetensors::SafeTensorError,
    },
    #[error("not a safetensors policy file")]
    Format(#[from] safetensors::SafeTensorError),
    #[error("policy file is for observation {found:?}, this build observes {expected:?}")]
    Version {
        found: String,
        expected: &'static str,
    },
    #[error("policy file: tensor {name}: {what}")]
    Tensor { name: String, what: String },
}

/// The policy compiled into this build failed to load (a broken build, named as such).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the shipped PPO policy does not load: {0}")]
pub struct ShippedPolicyError(pub String);

/// One dense layer, row-major `[outputs][inputs]` as candle's `Linear` keeps it.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Dense {
    fn apply(&self, x: &[f32], tanh: bool) -> Vec<f32> {
        (0..self.outputs)
            .map(|o| {
                let row = &self.weight[o * self.inputs..(o + 1) * self.inputs];
                let y = self.bias[o] + row.iter().zip(x).map(|(w, v)| w * v).sum::<f32>();
                if tanh { y.tanh() } else { y }
            })
            .collect()
    }
}

/// Two tanh layers and a linear head, for the action logits and for the value alike.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    pub layers: [Dense; 3],
}

impl Mlp {
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let h = self.layers[0].apply(x, true);
        let h = self.layers[1].apply(&h, true);
        self.layers[2].apply(&h, false)
    }
}

/// The actor (action logits) and the critic (state value): the names of their tensors are
/// `{actor,critic}.{0,1,2}.{weight,bias}`, as the trainer's `VarBuilder` prefixes make them.
#[derive(Clone, Debug, PartialEq)]
pub struct ActorCritic {
    pub actor: Mlp,
    pub critic: Mlp,
}

impl ActorCritic {
    pub fn logits(&self, observation: &[f32; OBSERVATION_DIM]) -> [f32; 3] {
        let out = self.actor.forward(observation);
        [out[0], out[1], out[2]]
    }

    pub fn value(&self, observation: &[f32; OBSERVATION_DIM]) -> f32 {
        self.critic.forward(observation)[0]
    }

    /// The policy shipped in the repository.
    pub fn shipped() -> Result<ActorCritic, PolicyFileError> {
        Self::from_bytes(SHIPPED)
    }

    pub fn load(path: &Path) -> Result<ActorCritic, PolicyFileError> {
        let bytes = std::fs::read(path).map_err(|source| PolicyFileError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<ActorCritic, PolicyFileError> {
        let (_, metadata) = SafeTensors::read_metadata(bytes)?;
        let found = metadata
            .metadata()
            .as_ref()
            .and_then(|m| m.get("observation").cloned())
            .unwrap_or_default();
        if found != OBSERVATION_VERSION {
            return Err(PolicyFileError::Version {
                found,
                expected: OBSERVATION_VERSION,
            });
        }
        let tensors = SafeTensors::deserialize(bytes)?;
        let mlp = |head: &str, outputs: usize| -> Result<Mlp, PolicyFileError> {
            let first = dense(&tensors, &format!("{head}.0"), Some(OBSERVATION_DIM))?;
            let second = dense(&tensors, &format!("{head}.1"), Some(first.outputs))?;
            let last = dense(&tensors, &format!("{head}.2"), Some(second.outputs))?;
            if last.outputs != outputs {
                return Err(PolicyFileError::Tensor {
                    name: format!("{head}.2.weight"),
                    what: format!("{} outputs, expected {outputs}", last.outputs),
                });
            }
            Ok(Mlp {
                layers: [first, second, last],
            })
        };
        Ok(ActorCritic {
            actor: mlp("actor", ACTIONS.len())?,
            critic: mlp("critic", 1)?,
        })
    }

    /// Writes the policy as safetensors (f32, with the observation version in the metadata).
    pub fn save(&self, path: &Path) -> Result<(), PolicyFileError> {
        let mut named: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (head, mlp) in [("actor", &self.actor), ("critic", &self.critic)] {
            for (k, layer) in mlp.layers.iter().enumerate() {
                named.push((
                    format!("{head}.{k}.weight"),
                    vec![layer.outputs, layer.inputs],
                    le_bytes(&layer.weight),
                ));
                named.push((
                    format!("{head}.{k}.bias"),
                    vec![layer.outputs],
                    le_bytes(&layer.bias),
                ));
            }
        }
        let views = named
            .iter()
            .map(|(name, shape, data)| {
                TensorView::new(Dtype::F32, shape.clone(), data).map(|view| (name.clone(), view))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let metadata =
            HashMap::from([("observation".to_string(), OBSERVATION_VERSION.to_string())]);
        safetensors::serialize_to_file(views, Some(metadata), path).map_err(|source| {
            PolicyFileError::Write {
                path: path.display().to_string(),
                source,
            }
        })
    }
}

fn le_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn dense(
    tensors: &SafeTensors<'_>,
    prefix: &str,
    inputs: Option<usize>,
) -> Result<Dense, PolicyFileError> {
    let read = |name: String, rank: usize| -> Result<(Vec<usize>, Vec<f32>), PolicyFileError> {
        let bad = |what: String| PolicyFileError::Tensor {
            name: name.clone(),
            what,
        };
        let view = tensors.tensor(&name).map_err(|e| bad(e.to_string()))?;
        if view.dtype() != Dtype::F32 || view.shape().len() != rank {
            return Err(bad(format!(
                "{:?} of shape {:?}, expected f32 of rank {rank}",
                view.dtype(),
                view.shape()
            )));
        }
        let values: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        if values.iter().any(|v| !v.is_finite()) {
            return Err(bad("holds a value that is not a number".into()));
        }
        Ok((view.shape().to_vec(), values))
    };
    let (shape, weight) = read(format!("{prefix}.weight"), 2)?;
    let (bias_shape, bias) = read(format!("{prefix}.bias"), 1)?;
    let (outputs, found_inputs) = (shape[0], shape[1]);
    if inputs.is_some_and(|n| n != found_inputs) || bias_shape[0] != outputs {
        return Err(PolicyFileError::Tensor {
            name: format!("{prefix}.weight"),
            what: format!(
                "shape {shape:?} with bias {bias_shape:?} does not follow the layer before ({inputs:?} inputs)"
            ),
        });
    }
    Ok(Dense {
        inputs: found_inputs,
        outputs,
        weight,
        bias,
    })
}

/// The trained policy driving: its most probable action, decided every [`DECISION_STEPS`].
#[derive(Clone, Debug)]
pub struct LearnedPolicy {
    net: std::sync::Arc<ActorCritic>,
    held: MetaAction,
}

impl LearnedPolicy {
    pub fn new(net: std::sync::Arc<ActorCritic>) -> Self {
        Self {
            net,
            held: MetaAction::Idle,
        }
    }
}

/// Whether the policy decides at this step of the world (else it holds its last action).
pub fn decides_at(world: &World) -> bool {
    world.step_count().is_multiple_of(DECISION_STEPS)
}

/// Index of the largest logit (the first on ties).
pub fn most_probable(logits: &[f32; 3]) -> usize {
    (1..logits.len()).fold(0, |best, k| if logits[k] > logits[best] { k } else { best })
}

impl Policy for LearnedPolicy {
    fn name(&self) -> &'static str {
        "ppo"
    }
    fn act(&mut self, world: &World) -> AvCommand {
        if decides_at(world) {
            self.held = ACTIONS[most_probable(&self.net.logits(&observe(world)))];
        }
        AvCommand::Meta(self.held)
    }
}
