//! Black-box optimisers over ℝⁿ with an ask/tell core: CMA-ES (pycma defaults), PI^BB and PI²,
//! plus parallel evaluation, seeding and checkpoints. Knows nothing of robots.
#![warn(missing_docs)]

pub mod bbob;
pub mod cmaes;
pub mod error;
pub mod eval;
pub mod io;
pub mod pi2;
pub mod pibb;
pub mod runner;
pub mod seed;
mod serde_f64;

pub use cmaes::{CmaEs, CmaOptions, NanPolicy, ParamSet, Params, StopReason};
pub use error::{OptimError, Result};
