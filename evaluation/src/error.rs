//! The one error type of the evaluation tools: what went wrong, in words that name the input
//! (a flag, a file, a run), with the component's own error as its source.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A request that cannot be carried out as given (a bad flag value, a missing input).
    #[error("{0}")]
    Invalid(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {detail}")]
    File { path: PathBuf, detail: String },
    /// Writing a table or progress to the output the caller gave.
    #[error("writing the output: {0}")]
    Output(#[from] std::io::Error),
    #[error("formatting the report: {0}")]
    Format(#[from] std::fmt::Error),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("plot {path}: {detail}")]
    Plot { path: PathBuf, detail: String },
    #[error(transparent)]
    Episode(#[from] sim::EpisodeError),
    #[error(transparent)]
    Simulation(#[from] sim::world::SimError),
    #[error(transparent)]
    Spec(#[from] sim::episode::SpecError),
    #[error(transparent)]
    Memory(#[from] memory_index::StoreError),
    #[error(transparent)]
    Load(#[from] reasoner::loader::LoadError),
    #[error("the Reasoner: {0}")]
    Reasoner(#[from] reasoner::ReasonerError),
    #[error("the language model: {0}")]
    Llm(#[from] llm::LlmError),
    #[error("the embedder: {0}")]
    Embedder(#[from] embedder::EmbedderError),
    #[error("the intent model: {0}")]
    Intent(#[from] intent::IntentError),
    #[error(transparent)]
    Retrieval(#[from] memory_index::MemoryError),
    #[error("labelled scenes: {0}")]
    Cases(#[from] reasoner::cases::CaseError),
    #[error("payload: {0}")]
    Schema(#[from] ipc_schema::SchemaError),
    #[error(transparent)]
    Train(#[from] crate::TrainError),
}

impl EvalError {
    pub fn invalid(message: impl Into<String>) -> Self {
        EvalError::Invalid(message.into())
    }

    /// An I/O error on `path`.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> EvalError + '_ {
        move |source| EvalError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

pub type Result<T, E = EvalError> = std::result::Result<T, E>;

/// Creates the parent directories of `path` (an output about to be written).
pub fn prepare_output(path: &Path) -> Result<PathBuf> {
    if let Some(parent) = path.parent()
        && !parent.as_os_str().is_empty()
    {
        std::fs::create_dir_all(parent).map_err(EvalError::io(parent))?;
    }
    Ok(path.to_path_buf())
}
