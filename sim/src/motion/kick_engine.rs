//! The kick engine: a 100 Hz state machine that shifts the ZMP onto the support foot, swings the
//! kick foot along a kick trajectory (Bézier or DMP, as offsets of the kick ankle in the
//! support-foot frame), brings it back, and shifts the ZMP back between the feet.
//!
//! Each cycle the engine
//! 1. reads the reference ZMP for the coming 50 cycles (a smooth ramp schedule),
//! 2. gets the COM target from the LQR preview controller (Kajita) fed with the estimated ZMP
//!    (balance on), or takes the reference ZMP itself as a quasi-static COM target (balance off),
//! 3. finds the torso position over the support foot that puts the whole-body COM (forward
//!    kinematics of the commanded angles, kick leg included) on that target, by fixed-point
//!    iteration, and
//! 4. solves both legs' IK for the support ankle and the kick ankle, with HipYawPitch = 0.
//!
//! Left and right kicks are mirror images (y negated).

use crate::balance::zmp::{ZmpEstimator, ZmpEstimatorConfig};
use crate::balance::{PreviewController, PreviewGains};
use crate::error::{Result, SimError};
use crate::joints::{Joint, JointArray};
use crate::kinematics::{Kinematics, Side};
use crate::motor::model::MotorParams;
use nalgebra::{Isometry3, Vector2, Vector3};
use std::collections::BTreeMap;

/// Where the kick foot goes: offsets of its ankle from the start, support-foot frame, m.
pub trait KickTrajectory {
    /// Duration, s.
    fn duration(&self) -> f64;
    /// Offset at time t (0 ≤ t ≤ duration), for a right-foot kick.
    fn offset(&self, t: f64) -> Vector3<f64>;
}

impl KickTrajectory for super::bezier::BezierKick {
    fn duration(&self) -> f64 {
        super::bezier::BezierKick::duration(self)
    }
    fn offset(&self, t: f64) -> Vector3<f64> {
        let (p, _) = self.sample(t);
        let (p0, _) = self.sample(0.0);
        p - p0
    }
}

/// Which preview controller balances the kick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PreviewForm {
    /// Kajita's jerk-input cart-table (Qe = 1, R = 1e-6).
    Kajita,
    /// Czarnetzki's ZMP-state form with B-Human's 2015 kick weights (R = Qe = Qx = 0.1); the
    /// estimated ZMP replaces the ZMP state each cycle.
    Czarnetzki,
}

/// Timing and balance settings.
#[derive(Clone, Debug)]
pub struct KickSettings {
    /// ZMP shift onto the support foot, s.
    pub shift_s: f64,
    /// Pause between the shift and the kick, s.
    pub hold_s: f64,
    /// ZMP shift back, s.
    pub return_s: f64,
    /// ZMP target on the support sole, relative to its ankle, written for the left foot (negative
    /// y = inward), m; mirrored for the right foot.
    pub support_zmp: [f64; 2],
    /// How far the torso goes down (knees bend) while on one leg, m, so both legs keep reach.
    pub lowering_m: f64,
    /// Use the preview controller with ZMP feedback (false: quasi-static open loop).
    pub balance: bool,
    /// The preview controller.
    pub controller: PreviewForm,
    /// Gain of the ZMP-error feedback on the COM target (m per m).
    pub feedback_gain: f64,
    /// Low-pass coefficient of that feedback per cycle (0..1].
    pub feedback_filter: f64,
    /// Motor-model parameters for the ZMP estimate (absent joints use the measured angles).
    pub motors: BTreeMap<Joint, MotorParams>,
    /// Estimator settings.
    pub estimator: ZmpEstimatorConfig,
    /// Also run two shadow ZMP estimators (motor-model and measured angles) and measure both
    /// against the contact ZMP and the simulated COM (`nao-kick kick` does; optimisation
    /// episodes leave it off: two extra forward-kinematics passes per cycle).
    pub compare_estimators: bool,
    /// The motor model of the shadow motor-model estimator; configs/motors.toml when empty.
    pub compare_motors: BTreeMap<Joint, MotorParams>,
}

impl Default for KickSettings {
    fn default() -> Self {
        KickSettings {
            shift_s: 1.0,
            hold_s: 0.3,
            return_s: 1.0,
            support_zmp: [0.015, 0.0],
            lowering_m: 0.04,
            balance: true,
            controller: PreviewForm::Kajita,
            feedback_gain: 0.1,
            feedback_filter: 0.1,
            motors: BTreeMap::new(),
            estimator: ZmpEstimatorConfig::default(),
            compare_estimators: false,
            compare_motors: BTreeMap::new(),
        }
    }
}

impl KickSettings {
    /// The defaults, with the ZMP estimator a world config asks for.
    pub fn for_world(cfg: &crate::WorldConfig) -> Self {
        KickSettings {
            estimator: ZmpEstimatorConfig::from_world(cfg),
            motors: if cfg.estimator.balance_with_motor_model {
                crate::motor::model::default_motor_params()
            } else {
                BTreeMap::new()
            },
            ..Default::default()
        }
    }
}

fn smooth(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    0.5 - 0.5 * (std::f64::consts::PI * s).cos()
}

/// A kick in progress.
pub struct KickEngine<'a> {
    kin: &'a Kinematics,
    traj: &'a dyn KickTrajectory,
    settings: KickSettings,
    support: Side,
    kick: Side,
    mirror: f64,
    stand: JointArray,
    kick_start: Vector3<f64>,
    torso: Vector3<f64>,
    torso_z0: f64,
    reference: Vec<Vector2<f64>>,
    preview: [PreviewController; 2],
    estimator: ZmpEstimator,
    cycle: usize,
    t_kick: f64,
    /// Last reference ZMP (support frame).
    pub last_reference: Vector2<f64>,
    /// Last COM target (support frame).
    pub last_com_target: Vector2<f64>,
    /// Last commanded kick-ankle position (support frame).
    pub last_kick_foot: Vector3<f64>,
    feedback: Vector2<f64>,
    /// Cycles in which the IK had to clip a joint at its limit or pull a target into reach.
    pub clamped_cycles: usize,
}

impl<'a> KickEngine<'a> {
    /// Plans a kick with `kick` as the kicking leg, starting from the stand pose `stand` and
    /// the measured angles `measured`.
    pub fn new(
        kin: &'a Kinematics,
        traj: &'a dyn KickTrajectory,
        kick: Side,
        stand: &JointArray,
        measured: &JointArray,
        settings: KickSettings,
    ) -> Result<Self> {
        if !(settings.shift_s > 0.0 && settings.hold_s >= 0.0 && settings.return_s > 0.0)
            || !traj.duration().is_finite()
            || traj.duration() <= 0.0
        {
            return Err(SimError::InvalidInput(
                "kick timing must be positive".into(),
            ));
        }
        let support = if kick == Side::Right {
            Side::Left
        } else {
            Side::Right
        };
        let mirror = if kick == Side::Right { 1.0 } else { -1.0 };
        let a_support = kin.ankle_pose(stand, support);
        let a_kick = kin.ankle_pose(stand, kick);
        let kick_start = (a_support.inverse() * a_kick).translation.vector;
        let torso = a_support.inverse().translation.vector;
        let com0 = a_support.inverse() * nalgebra::Point3::from(kin.com(stand));
        let mid = Vector2::new(com0.x, com0.y);
        let target = Vector2::new(settings.support_zmp[0], mirror * settings.support_zmp[1]);
        let dt = 0.01;
        let t_kick = settings.shift_s + settings.hold_s;
        let total = t_kick + traj.duration() + settings.return_s + 1.0;
        let n = (total / dt).ceil() as usize + 60;
        let reference: Vec<Vector2<f64>> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let back = t_kick + traj.duration();
                let s = if t < back {
                    smooth(t / settings.shift_s)
                } else {
                    1.0 - smooth((t - back) / settings.return_s)
                };
                mid + (target - mid) * s
            })
            .collect();
        let z_c = com0.z + crate::balance::zmp::kin_foot_height();
        let g = match settings.controller {
            PreviewForm::Kajita => PreviewGains::kajita(z_c, dt, 9.81, 1.0, 0.0, 1e-6, 50)?,
            PreviewForm::Czarnetzki => PreviewGains::czarnetzki(z_c, dt, 9.81, 0.1, 0.1, 0.1, 50)?,
        };
        let mut preview = [
            PreviewController::new(g.clone(), mid.x),
            PreviewController::new(g, mid.y),
        ];
        if settings.controller == PreviewForm::Czarnetzki {
            preview[0].x = Vector3::new(mid.x, 0.0, mid.x);
            preview[1].x = Vector3::new(mid.y, 0.0, mid.y);
        }
        let estimator = ZmpEstimator::new(
            settings.estimator.clone(),
            settings.motors.clone(),
            measured,
        );
        Ok(KickEngine {
            kin,
            traj,
            settings,
            support,
            kick,
            mirror,
            stand: *stand,
            kick_start,
            torso,
            torso_z0: torso.z,
            reference,
            preview,
            estimator,
            cycle: 0,
            t_kick,
            last_reference: mid,
            last_com_target: mid,
            last_kick_foot: kick_start,
            clamped_cycles: 0,
            feedback: Vector2::zeros(),
        })
    }

    /// Total duration of the motion, s.
    pub fn duration(&self) -> f64 {
        self.t_kick + self.traj.duration() + self.settings.return_s + 0.5
    }

    /// Whether the motion is over.
    pub fn done(&self) -> bool {
        self.cycle as f64 * 0.01 >= self.duration()
    }

    /// When the kick trajectory starts, s after the motion's start (shift + hold).
    pub fn trajectory_start_s(&self) -> f64 {
        self.t_kick
    }

    /// The support side.
    pub fn support(&self) -> Side {
        self.support
    }

    /// The last ZMP estimate (support frame).
    pub fn estimated_zmp(&self) -> Vector2<f64> {
        self.estimator.zmp
    }

    /// The next joint commands, from the last commands sent and the sensor readings.
    pub fn step(
        &mut self,
        last_command: &JointArray,
        measured: &JointArray,
        torso_rp: (f64, f64),
        accel: &Vector3<f64>,
    ) -> Result<JointArray> {
        let k = self.cycle;
        let t = k as f64 * 0.01;
        let zmp = self.estimator.update(
            self.kin,
            self.support,
            last_command,
            measured,
            torso_rp,
            (0.0, 0.0),
            accel,
        );
        let r = &self.reference;
        let last = r.len() - 1;
        let window =
            |axis: usize| -> Vec<f64> { (k..k + 51).map(|i| r[i.min(last)][axis]).collect() };
        let com_target = if self.settings.balance {
            // preview control on the cart-table model gives the COM motion that makes the ZMP
            // follow its reference; the estimated ZMP's deviation from the model's ZMP then
            // shifts the COM target (low-passed), moving the COM towards where the ZMP drifts
            let model_zmp = Vector2::new(self.preview[0].zmp(), self.preview[1].zmp());
            let c = Vector2::new(
                self.preview[0].step(None, &window(0)),
                self.preview[1].step(None, &window(1)),
            );
            let a = self.settings.feedback_filter;
            self.feedback =
                self.feedback * (1.0 - a) + (zmp - model_zmp) * (a * self.settings.feedback_gain);
            c + self.feedback
        } else {
            r[(k + 1).min(last)]
        };
        self.last_reference = r[k.min(last)];
        self.last_com_target = com_target;
        // torso height: down during the shift, back up during the return
        let back = self.t_kick + self.traj.duration();
        let s = if t < back {
            smooth(t / self.settings.shift_s)
        } else {
            1.0 - smooth((t - back) / self.settings.return_s)
        };
        self.torso.z = self.torso_z0 - self.settings.lowering_m * s;
        // kick foot
        let tk = (t - self.t_kick).clamp(0.0, self.traj.duration());
        let mut off = self.traj.offset(tk);
        off.y *= self.mirror;
        let kick_pos = self.kick_start + off;
        self.last_kick_foot = kick_pos;
        // torso over the support foot so that the COM sits on its target
        let mut q = self.stand;
        let mut clamped = false;
        for _ in 0..4 {
            let support_in_torso =
                Isometry3::translation(-self.torso.x, -self.torso.y, -self.torso.z);
            let kick_in_torso = Isometry3::translation(
                kick_pos.x - self.torso.x,
                kick_pos.y - self.torso.y,
                kick_pos.z - self.torso.z,
            );
            let (qs, cs) = self
                .kin
                .leg_ik_clamped(self.support, &support_in_torso, 0.0)?;
            let (qk, ck) = self.kin.leg_ik_clamped(self.kick, &kick_in_torso, 0.0)?;
            clamped = cs || ck;
            Kinematics::set_leg(&mut q, self.support, &qs);
            Kinematics::set_leg(&mut q, self.kick, &qk);
            let com = self.kin.com(&q) + self.torso;
            self.torso.x += com_target.x - com.x;
            self.torso.y += com_target.y - com.y;
        }
        if clamped {
            self.clamped_cycles += 1;
        }
        self.cycle += 1;
        Ok(q)
    }
}
