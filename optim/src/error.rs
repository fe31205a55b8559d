//! Typed errors of the optimisers.

/// What can go wrong while optimising.
#[derive(Debug, thiserror::Error)]
pub enum OptimError {
    /// Bad construction arguments (n = 0, σ ≤ 0, NaN in x0, inverted bounds, …).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// `tell` got the wrong number of values.
    #[error("tell expects {expected} values (one per asked solution), got {got}")]
    WrongCount {
        /// Population size asked.
        expected: usize,
        /// Values received.
        got: usize,
    },
    /// `tell` without a preceding `ask`.
    #[error("tell called without a pending ask")]
    NoPendingAsk,
    /// The objective returned NaN and the NaN policy is `Error`.
    #[error("objective returned NaN for solution {index} of generation {generation} (NaN policy: error)")]
    NanFitness {
        /// Index in the population.
        index: usize,
        /// Generation.
        generation: usize,
    },
    /// The internal state became non-finite (e.g. an overflowing covariance).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// Reading or writing a checkpoint failed.
    #[error("{path}: {message}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// Result alias.
pub type Result<T, E = OptimError> = std::result::Result<T, E>;
