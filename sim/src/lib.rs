//! nao-kick's simulated NAO: the Rapier world, actuators and their model effects, kinematics,
//! the motor model, balance and the kick motion.
#![warn(missing_docs)]

pub mod balance;
pub mod config;
pub mod effects;
pub mod error;
pub mod gap;
pub mod io;
pub mod joints;
pub mod kinematics;
pub mod motion;
pub mod motor;
pub mod robot;
pub mod scenarios;
pub mod trace;
pub mod world;

pub use config::WorldConfig;
pub use error::{Result, SimError};
pub use joints::{Joint, JointArray, NUM_JOINTS};
pub use world::{Fall, Sensors, World};
