//! Motion: the DMP, the hand-crafted Bézier reference kick and (later) the kick engine.

pub mod bezier;
pub mod demo_io;
pub mod dmp;
pub mod dmp_kick;
pub mod kick_engine;
pub mod kick_run;
pub mod quintic;

pub use dmp::{Demonstration, DerivativeSource, Dmp, DmpExecution, DmpSettings, Integrator};
