//! The motor model, the recorded-data format and motor identification.

pub mod chain;
pub mod data;
pub mod identify;
pub mod model;

pub use data::Recording;
pub use model::{Discretisation, MotorParams};
