//! Balance: the ZMP preview controller (and, to come, the ZMP estimator).

pub mod preview;

pub use preview::{PreviewController, PreviewGains};
