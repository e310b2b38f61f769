//! The launcher's error: what failed, naming the process, file or flag, with the cause.

/// Everything that can stop a launch, a demo or a profile.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A request that cannot be carried out as given, or a service that failed.
    #[error("{0}")]
    Failed(String),
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    /// Writing to the output the caller gave.
    #[error("writing the output: {0}")]
    Output(#[from] std::io::Error),
    #[error(transparent)]
    Config(#[from] stack::config::ConfigError),
    #[error("shared memory: {0}")]
    Ipc(#[from] stack::ipc::IpcError),
    #[error(transparent)]
    Evaluation(#[from] evaluation::EvalError),
    #[error(transparent)]
    Fetch(#[from] model_fetch::FetchError),
    #[error(transparent)]
    Memory(#[from] memory_index::StoreError),
    #[error(transparent)]
    Load(#[from] reasoner::loader::LoadError),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Encounter(#[from] sim::script::ScriptError),
}

pub type Result<T, E = LaunchError> = std::result::Result<T, E>;

/// Names what an I/O operation was doing when it failed.
pub trait Context<T> {
    fn context(self, what: &str) -> Result<T>;
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T> Context<T> for std::io::Result<T> {
    fn context(self, what: &str) -> Result<T> {
        self.map_err(|source| LaunchError::Io {
            what: what.to_string(),
            source,
        })
    }

    fn with_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|source| LaunchError::Io {
            what: what(),
            source,
        })
    }
}

/// Returns a [`LaunchError::Failed`] with a formatted message.
macro_rules! bail {
    ($($message:tt)*) => {
        return Err($crate::error::LaunchError::Failed(format!($($message)*)))
    };
}
pub(crate) use bail;
