//! Typed errors of the simulator crate.

use std::path::PathBuf;

/// Everything that can go wrong in `nao-kick-sim`.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A config file does not parse (unknown field, wrong type, syntax).
    #[error("{file}: {message}")]
    ConfigParse {
        /// The file (or `<embedded ...>`).
        file: String,
        /// The parser's message, which names the field and line.
        message: String,
    },
    /// A config value parses but is not allowed.
    #[error("{file}: field `{field}`: {reason}")]
    InvalidConfig {
        /// The file (or `<embedded ...>`).
        file: String,
        /// Dotted path of the field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The robot description is missing, malformed or lacks a required part.
    #[error("robot model {file}: {reason}")]
    Urdf {
        /// The URDF file.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// A data file (CSV) is malformed.
    #[error("{file}: line {line}: {reason}")]
    Data {
        /// The file.
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A caller passed a bad argument (wrong length, NaN, out of range).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// The physics produced non-finite or absurd values.
    #[error("physics blow-up at t = {time_s:.3} s: {what}")]
    BlowUp {
        /// Simulated time of detection.
        time_s: f64,
        /// What was detected.
        what: String,
    },
}

/// Result alias of this crate.
pub type Result<T, E = SimError> = std::result::Result<T, E>;
