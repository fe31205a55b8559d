//! Balance: the ZMP estimator and the LQR preview controller.

pub mod preview;
pub mod zmp;

pub use preview::{PreviewController, PreviewGains};
