//! The embedder and the intent model together, loaded once: what reads a human's words.

use crate::{
    DEFAULT_CORPUS, IntentError, IntentModel, IntentTraining, default_model_file_name, parse_corpus,
};
use embedder::Embedder;

/// Instruction understanding: the embedder and the trained intent model.
pub struct Understanding {
    pub embedder: Embedder,
    pub model: IntentModel,
}

impl Understanding {
    /// The embedder from the model cache and the intent model of the shipped corpus, or
    /// `model` when one is given. The shipped model is trained once (about half a minute on
    /// two cores) and kept in the cache under a key of the corpus and the training settings;
    /// training is deterministic, so the kept model is the one training would give. A cache
    /// that cannot be read or written only costs the training.
    pub fn load_default(
        cache_dir: &std::path::Path,
        model: Option<IntentModel>,
    ) -> Result<Self, IntentError> {
        let embedder = Embedder::load(&cache_dir.join(model_fetch::MINILM_DIR))?;
        let model = match model {
            Some(m) => m,
            None => {
                let training = IntentTraining::default();
                let kept = cache_dir.join(default_model_file_name(&training));
                match IntentModel::load(&kept, embedder.dim()) {
                    Ok(m) => m,
                    Err(_) => {
                        let corpus = parse_corpus(DEFAULT_CORPUS)?;
                        let m = IntentModel::train(&embedder, &corpus, &training)?;
                        if let Err(e) = m.save(&kept) {
                            tracing::warn!("intent model not kept for the next start: {e}");
                        }
                        m
                    }
                }
            }
        };
        Ok(Self { embedder, model })
    }
}
