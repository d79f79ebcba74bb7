//! [`ScenarioError`]: why a scenario file could not be loaded.

use std::path::PathBuf;

/// Why a scenario could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read the scenario: {source}")]
    Read {
        /// The scenario file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML, has an unknown key, a missing field or a value
    /// of the wrong type (the message carries the line, column and key).
    #[error("{file}: {message}")]
    Parse {
        /// The scenario file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A field has a value the model cannot use.
    #[error("{file}: field `{field}`: {message}")]
    Invalid {
        /// The scenario file.
        file: PathBuf,
        /// The dotted field name, e.g. `potential.sigma_nu`.
        field: String,
        /// What is wrong.
        message: String,
    },
}
