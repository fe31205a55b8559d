//! The gap workflow: where simulation and measured data disagree, which effect the model lacks,
//! the model with it added, and how much the gap shrinks (issue 10, after the way the paper found
//! its 30 ms dead time and PT2 lag).
//!
//! Steps, for joint data ([`joints::analyse`]) and ball data ([`ball::analyse`]):
//! 1. simulate the recorded commands through the model under test ([`model::ModelFile`]);
//! 2. calibrate the parameters the model already has on the training trials (every
//!    `heldout_every`-th trial is held out): per joint T, D and a symmetric V_max, one dead time
//!    for the whole robot when the model has one;
//! 3. localise the residual (per joint and per condition: transients, reversals, steady state,
//!    high velocity, direction, offset, proportional) — [`features`];
//! 4. fit every catalogue effect to every joint whose residual is above the noise floor; accept
//!    the best one per joint only when it is significant on the training trials (BIC with the
//!    sample count corrected for the residual's autocorrelation) *and* it shrinks the joint's
//!    held-out error by a clear margin; repeat until nothing more helps;
//!    then, with the multibody term ([`multibody`]), replay the found effects on the model's robot and
//!    judge each joint again on the term of that robot: where two candidates explain a joint
//!    nearly equally (play and dry friction), each is replayed and the one with the lower held-out
//!    error stays; a candidate that passed the BIC test but shrank the held-out error to only
//!    `second_look_ratio` is replayed and judged again by every test;
//! 5. write the model with the found effects;
//! 6. report: `report.json` (fixed shape, [`Report`]), plus what the CLI turns into report.md and
//!    plots.
//!
//! A joint's symmetric velocity limit is its calibrated V_max, so a `velocity_limit` candidate is
//! a finding only when its two directions differ by more than 15 %.
//!
//! Test data come from two sources that the workflow sees only as CSV: the simulated robot
//! ([`synth`], scored by [`bench`]) and a cascade-servo generator that shares no code with the
//! simulator ([`independent`]).

pub mod ball;
pub mod bench;
pub mod features;
pub mod fit;
pub mod independent;
pub mod joints;
pub mod model;
pub mod multibody;
pub mod replayfit;
pub mod screen;
pub mod synth;

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// An error pair: on the training trials and on the held-out trials (degrees for joints, metres
/// for the ball).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rmse {
    /// RMSE on the training trials.
    pub rmse: f64,
    /// RMSE on the held-out trials.
    pub heldout_rmse: f64,
}

/// Calibrated motor parameters of one joint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointCalibration {
    /// Time constant, s.
    #[serde(rename = "T_s")]
    pub t_s: f64,
    /// Damping.
    #[serde(rename = "D")]
    pub d: f64,
    /// Symmetric velocity limit, rad/s.
    pub v_max_rad_s: f64,
}

/// The calibration: the robot-wide dead time (null when the model has none) and per-joint motor
/// parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Robot-wide dead time, s.
    pub delay_s: Option<f64>,
    /// Per joint.
    pub joints: BTreeMap<String, JointCalibration>,
    /// The model's multibody term per joint (absent when it is off, and for the ball).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub multibody: Option<BTreeMap<String, multibody::MultibodyJoint>>,
    /// Joints in the data that were not analysed, with the reason (`screen`; absent when every
    /// joint was analysed). Such a joint is not calibrated; one left out for its readings makes
    /// the report `unexplained`, one the model has no motor for does not.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub left_out: BTreeMap<String, String>,
}

/// A missing effect the workflow found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Finding {
    /// Catalogue name.
    pub effect: String,
    /// Joints it was found on (empty for the ball).
    pub joints: Vec<String>,
    /// Fitted parameters (the median over the joints), SI units.
    pub params: BTreeMap<String, f64>,
    /// Held-out RMSE of these joints before the effect was added.
    pub heldout_rmse_before: f64,
    /// Held-out RMSE of these joints with it.
    pub heldout_rmse_after: f64,
    /// One line of evidence.
    pub evidence: String,
}

/// `report.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// `"joints"` or `"ball"`.
    pub channel: String,
    /// The input model, before calibration.
    pub baseline: Rmse,
    /// What calibration set.
    pub calibration: Calibration,
    /// Missing effects, in the order they were accepted.
    pub findings: Vec<Finding>,
    /// The output model.
    #[serde(rename = "final")]
    pub final_: Rmse,
    /// Whether a residual remains that no candidate explains.
    pub unexplained: bool,
    /// The output model's file name (beside report.json).
    pub model_out: String,
}

/// How far a finding must lower the training BIC by default ([`GapOptions::bic_threshold`]);
/// calibration's extra V_max start must lower it as far to be kept.
pub const BIC_THRESHOLD: f64 = 10.0;

/// The held-out RMSE ratio an effect must reach (`GapOptions::heldout_ratio`'s default).
pub const HELDOUT_RATIO: f64 = 0.7;

/// Settings of the search.
#[derive(Clone, Debug)]
pub struct GapOptions {
    /// Every n-th trial (n-1, 2n-1, … in file order) is held out.
    pub heldout_every: usize,
    /// Seed of the fits.
    pub seed: u64,
    /// Worker threads (joints are analysed in parallel; the result does not depend on it).
    pub threads: usize,
    /// Largest number of effects added to one joint.
    pub max_effects_per_joint: usize,
    /// An effect must lower the training BIC by more than this.
    pub bic_threshold: f64,
    /// … and shrink the joint's held-out RMSE to at most this fraction.
    pub heldout_ratio: f64,
    /// … and by at least this much, degrees: smaller gaps are below what
    /// the workflow names (the encoder's step is 0.1°; unmodelled load sag and joint coupling of a
    /// hung-up leg are of that order). A dead time shifts every motion and nothing at rest, so
    /// its second look takes its gain over the held-out samples where the joint moves; a
    /// one-sided velocity limit's, over those where it moves towards its slower side.
    pub min_gain: f64,
    /// A joint whose calibrated held-out RMSE is below this (degrees) is at the noise floor and
    /// not searched. (The ball channel uses a fixed 2 mm for both margins.)
    pub floor: f64,
    /// Add the model's multibody term (`gap::multibody`) to the joint models.
    pub multibody: bool,
    /// A candidate that passes the BIC test but shrinks the held-out RMSE only to this fraction
    /// (above `heldout_ratio`) gets a second look: the multibody term is recomputed from the
    /// model's robot with the candidate switched on, and the candidate is judged again by every
    /// test (`gap::joints`). The term of a robot without the effect can hide part of it.
    pub second_look_ratio: f64,
    /// A joint found with a dead time of its own is also replayed on the final robot (the
    /// model's robot with the effects found, every servo of the joint's limb, recorded or not,
    /// fitted to the training readings through replays, `gap::replayfit`); when that follows
    /// the training readings closer than the joint's chain model does, the replay's errors are
    /// the joint's final ones.
    pub delay_on_robot: bool,
}

impl Default for GapOptions {
    fn default() -> Self {
        GapOptions {
            heldout_every: 3,
            seed: 1,
            threads: 2,
            max_effects_per_joint: 2,
            bic_threshold: BIC_THRESHOLD,
            heldout_ratio: HELDOUT_RATIO,
            min_gain: 0.08,
            floor: 0.1,
            multibody: true,
            second_look_ratio: 0.9,
            delay_on_robot: true,
        }
    }
}
