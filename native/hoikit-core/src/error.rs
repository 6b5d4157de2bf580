//! One error type for everything that reads user files: it always names the file and the problem.
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{file}: {msg}")]
    Invalid { file: String, msg: String },
    #[error("{file}: {source}")]
    Io { file: String, source: std::io::Error },
}

impl ModelError {
    pub fn invalid(file: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        ModelError::Invalid { file: file.as_ref().display().to_string(), msg: msg.into() }
    }
    pub fn io(file: impl AsRef<Path>, source: std::io::Error) -> Self {
        ModelError::Io { file: file.as_ref().display().to_string(), source }
    }
}

pub type Result<T> = std::result::Result<T, ModelError>;
