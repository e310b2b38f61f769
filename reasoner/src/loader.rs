//! Loading the Reasoner's language model: one path for the command line and `ar-reasoner`.

use ipc_schema::WeightChoice;
use llm::{Llm, LlmError, WeightFormat};
use std::path::{Path, PathBuf};

/// The default model file: the SmolLM2-135M-Instruct GGUF that `models fetch` installs.
pub fn default_model_path() -> PathBuf {
    model_fetch::default_cache_dir().join(model_fetch::SMOLLM2_GGUF.name)
}

/// The fixed weight format `choice` names, or `None` for `auto`.
pub fn weight_format(choice: WeightChoice) -> Option<WeightFormat> {
    match choice {
        WeightChoice::Auto => None,
        WeightChoice::AsShipped => Some(WeightFormat::AsShipped),
        WeightChoice::Q8_0 => Some(WeightFormat::Q8_0),
        WeightChoice::F32 => Some(WeightFormat::F32),
    }
}

/// The LLM at `path` in the format `choice` names; `auto` times Q8_0 and f32 on this CPU (a
/// few seconds) and keeps the faster, saying which in the log.
pub fn load_llm(path: &Path, choice: WeightChoice) -> Result<Llm, LlmError> {
    if let Some(format) = weight_format(choice) {
        return Llm::load_with(path, format);
    }
    let (llm, timings) = Llm::load_fastest(path)?;
    tracing::info!(
        "weights: {:?} chosen on this CPU ({})",
        llm.format(),
        timings
            .iter()
            .map(|(f, s)| format!("{f:?} {:.0} ms", s * 1e3))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(llm)
}

/// Everything wrong with loading a Reasoner.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("language model {path}: {source}")]
    Model {
        path: PathBuf,
        #[source]
        source: LlmError,
    },
    #[error("the embedder and intent model in {dir}: {source}{hint}", hint = fetch_hint(source))]
    Understanding {
        dir: PathBuf,
        #[source]
        source: intent::IntentError,
    },
    #[error("the LLM's weight must be a finite number >= 0, got {0}")]
    LlmWeight(f64),
    #[error("preparing the Reasoner: {0}")]
    Reasoner(#[from] crate::ReasonerError),
}

/// The fix, unless the cause already names it.
fn fetch_hint(cause: &intent::IntentError) -> &'static str {
    if cause.to_string().contains("models fetch") {
        ""
    } else {
        " (run `actor-reasoner models fetch`)"
    }
}

/// What a Reasoner is made of: the one description the command line and the services fill.
#[derive(Clone, Debug)]
pub struct ReasonerSpec {
    /// A llama, qwen2 or gemma3 GGUF; `None`: the fetched default model.
    pub model: Option<PathBuf>,
    pub mode: crate::ReasonerMode,
    /// The weight of the LLM's own answers against the evidence; `None`: by model size.
    pub llm_weight: Option<f64>,
    /// A trained intent model; `None`: the shipped corpus's (trained once and cached).
    pub intent_model: Option<PathBuf>,
    pub weights: WeightChoice,
    /// Continue from the cached prompt prefix (and check earlier messages as drafts).
    pub reuse_prefix: bool,
    pub draft_messages: bool,
    /// Who writes the eHMI message.
    pub ehmi: ipc_schema::EhmiSource,
    /// The population the humans come from, for the style observer.
    pub humans: ipc_schema::HumanPopulation,
}

impl ReasonerSpec {
    /// The default model in deployment mode, every speed-up on.
    pub fn deployment() -> Self {
        Self {
            model: None,
            mode: crate::ReasonerMode::Deployment,
            llm_weight: None,
            intent_model: None,
            weights: WeightChoice::default(),
            reuse_prefix: true,
            draft_messages: true,
            ehmi: ipc_schema::EhmiSource::Model,
            humans: ipc_schema::HumanPopulation::Reference,
        }
    }

    pub fn model_path(&self) -> PathBuf {
        self.model.clone().unwrap_or_else(default_model_path)
    }
}

/// The embedder and intent model: `intent_model` when given, else the shipped corpus's.
pub fn load_understanding(intent_model: Option<&Path>) -> Result<intent::Understanding, LoadError> {
    let dir = model_fetch::default_cache_dir();
    let understanding_error = |source| LoadError::Understanding {
        dir: dir.clone(),
        source,
    };
    let model = intent_model
        .map(|path| intent::IntentModel::load(path, embedder::EMBEDDING_DIM))
        .transpose()
        .map_err(understanding_error)?;
    intent::Understanding::load_default(&dir, model).map_err(understanding_error)
}

/// A Reasoner as `spec` says.
pub fn load_reasoner(spec: &ReasonerSpec) -> Result<crate::Reasoner, LoadError> {
    let understanding = load_understanding(spec.intent_model.as_deref())?;
    load_reasoner_with(spec, understanding)
}

/// [`load_reasoner`] with the words' understanding already at hand.
pub fn load_reasoner_with(
    spec: &ReasonerSpec,
    understanding: intent::Understanding,
) -> Result<crate::Reasoner, LoadError> {
    if let Some(w) = spec.llm_weight
        && !(w.is_finite() && w >= 0.0)
    {
        return Err(LoadError::LlmWeight(w));
    }
    let path = spec.model_path();
    let llm = load_llm(&path, spec.weights).map_err(|source| LoadError::Model {
        path: path.clone(),
        source,
    })?;
    let config = crate::ReasonerConfig {
        mode: spec.mode,
        llm_weight: spec.llm_weight,
        reuse_prefix: spec.reuse_prefix,
        draft_messages: spec.draft_messages,
        ehmi: spec.ehmi,
        ..crate::ReasonerConfig::default()
    };
    Ok(crate::Reasoner::new(
        llm,
        Some(understanding),
        config,
        crate::ObserverConfig::for_humans(spec.humans),
    )?)
}
