//! The actor-critic as candle tensors: what the update differentiates. Its variables carry
//! the names `sim::learned` reads, so a trained network moves between the two by name.

use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{Linear, VarBuilder, VarMap};
use sim::learned::{ACTIONS, ActorCritic, Dense, Mlp, OBSERVATION_DIM};

pub struct TrainedNet {
    pub vars: VarMap,
    actor: [Linear; 3],
    critic: [Linear; 3],
}

fn head(vb: VarBuilder, hidden: usize, outputs: usize) -> candle_core::Result<[Linear; 3]> {
    Ok([
        candle_nn::linear(OBSERVATION_DIM, hidden, vb.pp("0"))?,
        candle_nn::linear(hidden, hidden, vb.pp("1"))?,
        candle_nn::linear(hidden, outputs, vb.pp("2"))?,
    ])
}

fn run(layers: &[Linear; 3], x: &Tensor) -> candle_core::Result<Tensor> {
    let h = layers[0].forward(x)?.tanh()?;
    let h = layers[1].forward(&h)?.tanh()?;
    layers[2].forward(&h)
}

impl TrainedNet {
    /// A fresh network, its weights drawn by candle's default initialisation.
    pub fn new(hidden: usize) -> candle_core::Result<Self> {
        let vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
        let actor = head(vb.pp("actor"), hidden, ACTIONS.len())?;
        let critic = head(vb.pp("critic"), hidden, 1)?;
        // Small last-layer weights: a near-uniform first policy and a near-zero first value.
        for (name, var) in vars.data().lock().map_err(poisoned)?.iter() {
            if name.ends_with(".2.weight") {
                var.set(&(var.as_tensor() * 0.01)?)?;
            }
        }
        Ok(Self {
            vars,
            actor,
            critic,
        })
    }

    /// Action logits `[batch, 3]` and values `[batch]` for observations `[batch, dim]`.
    pub fn forward(&self, observations: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let logits = run(&self.actor, observations)?;
        let values = run(&self.critic, observations)?.squeeze(1)?;
        Ok((logits, values))
    }

    pub fn trainable(&self) -> Vec<Var> {
        self.vars.all_vars()
    }

    /// The same weights as the plain-Rust network the simulator acts with.
    pub fn to_plain(&self) -> candle_core::Result<ActorCritic> {
        let data = self.vars.data().lock().map_err(poisoned)?;
        let layer = |prefix: String| -> candle_core::Result<Dense> {
            let get = |name: String| {
                data.get(&name)
                    .map(|v| v.as_tensor().clone())
                    .ok_or_else(|| candle_core::Error::Msg(format!("no variable {name}")))
            };
            let weight = get(format!("{prefix}.weight"))?;
            let (outputs, inputs) = weight.dims2()?;
            Ok(Dense {
                inputs,
                outputs,
                weight: weight.flatten_all()?.to_vec1()?,
                bias: get(format!("{prefix}.bias"))?.to_vec1()?,
            })
        };
        let mlp = |head: &str| -> candle_core::Result<Mlp> {
            Ok(Mlp {
                layers: [
                    layer(format!("{head}.0"))?,
                    layer(format!("{head}.1"))?,
                    layer(format!("{head}.2"))?,
                ],
            })
        };
        Ok(ActorCritic {
            actor: mlp("actor")?,
            critic: mlp("critic")?,
        })
    }
}

fn poisoned<T>(_: std::sync::PoisonError<T>) -> candle_core::Error {
    candle_core::Error::Msg("the network's variables were poisoned by a panicked thread".into())
}
