//! Fitting a joint's model to recorded segments: the motor's T, D, V_max (the calibration) and
//! each catalogue effect's parameters on top, by CMA-ES on the squared reading error.

use crate::effects::{Backlash, CoulombFriction, Delay, Gain, SensorOffset, VelocityLimit};
use crate::motor::chain::JointModel;
use crate::motor::model::Discretisation;
use nao_kick_optim::cmaes::{minimize, CmaOptions, Restarts};
use serde::Serialize;

/// The range of a servo's time constant the fits search, s: a lag faster than 4 ms or slower than
/// 0.15 s is not a leg's position servo (the NAO's are ≈ 19 ms, the simulated ones 8–18 ms), and
/// without the bound a fit can "explain" a constant offset by a degenerate lag.
pub const T_RANGE: (f64, f64) = (4e-3, 0.15);
/// The damping range, likewise.
pub const D_RANGE: (f64, f64) = (0.05, 3.0);

/// One trial's series of one joint: commands and readings per tick.
#[derive(Clone, Debug)]
pub struct Segment {
    /// Trial id.
    pub trial: u64,
    /// Commands, rad.
    pub command: Vec<f64>,
    /// Readings, rad.
    pub measured: Vec<f64>,
    /// The model's multibody term per tick, rad, unweighted (empty: none; see
    /// `gap::multibody`). A joint model adds it times its `term_weight`.
    pub multibody: Vec<f64>,
}

impl Segment {
    /// What `m` predicts for the readings: the joint model from the first reading, plus the
    /// multibody term times the model's weight.
    pub fn predict(&self, m: &JointModel, disc: &Discretisation) -> Vec<f64> {
        let mut p = m.predict(disc, &self.command, self.measured[0]);
        for (p, e) in p.iter_mut().zip(&self.multibody) {
            *p += m.term_weight * e;
        }
        p
    }
}

/// Each segment's commands and first reading, the input of [`JointModel::predict_many`].
fn runs(segs: &[Segment]) -> Vec<(&[f64], f64)> {
    segs.iter()
        .map(|s| (s.command.as_slice(), s.measured[0]))
        .collect()
}

/// [`Segment::predict`] for every segment of `segs`, run in lockstep
/// ([`JointModel::predict_many`]).
pub fn predict_all(m: &JointModel, disc: &Discretisation, segs: &[Segment]) -> Vec<Vec<f64>> {
    let mut out = m.predict_many(disc, &runs(segs));
    for (p, seg) in out.iter_mut().zip(segs) {
        for (p, e) in p.iter_mut().zip(&seg.multibody) {
            *p += m.term_weight * e;
        }
    }
    out
}

/// Range of a joint model's weight on the multibody term.
pub const TERM_WEIGHT_RANGE: (f64, f64) = (0.0, 1.5);

/// The multibody term's weight that fits `m` best to `segs` (least squares, in
/// [`TERM_WEIGHT_RANGE`]; the prediction is linear in it), and the SSE with it. Segments without
/// a term leave `m`'s weight as it is.
pub fn profile_term_weight(m: &JointModel, disc: &Discretisation, segs: &[Segment]) -> (f64, f64) {
    let (mut rr, mut rc, mut cc) = (0.0, 0.0, 0.0);
    for (seg, p) in segs.iter().zip(m.predict_many(disc, &runs(segs))) {
        for (i, (y, p)) in seg.measured.iter().zip(&p).enumerate().skip(1) {
            let r = y - p;
            let c = seg.multibody.get(i).copied().unwrap_or(0.0);
            rr += r * r;
            rc += r * c;
            cc += c * c;
        }
    }
    let w = if cc > 0.0 {
        (rc / cc).clamp(TERM_WEIGHT_RANGE.0, TERM_WEIGHT_RANGE.1)
    } else {
        m.term_weight
    };
    ((rr - 2.0 * w * rc + w * w * cc).max(0.0), w)
}

/// The catalogue of joint effects the workflow can add.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub enum Effect {
    /// `delay`: the joint's own dead time (`delay_s`).
    Delay,
    /// `velocity_limit`: per-direction rate limits (`v_pos_rad_s`, `v_neg_rad_s`).
    VelocityLimit,
    /// `backlash`: gear play (`width_rad`).
    Backlash,
    /// `coulomb_friction`: dry friction as a servo error (`threshold_rad`).
    CoulombFriction,
    /// `sensor_offset`: constant reading offset (`offset_rad`).
    SensorOffset,
    /// `gain`: steady-state ratio (`k`).
    Gain,
}

impl Effect {
    /// Every effect, in catalogue order.
    pub const ALL: [Effect; 6] = [
        Effect::Delay,
        Effect::VelocityLimit,
        Effect::Backlash,
        Effect::CoulombFriction,
        Effect::SensorOffset,
        Effect::Gain,
    ];

    /// The catalogue name.
    pub fn name(self) -> &'static str {
        match self {
            Effect::Delay => "delay",
            Effect::VelocityLimit => "velocity_limit",
            Effect::Backlash => "backlash",
            Effect::CoulombFriction => "coulomb_friction",
            Effect::SensorOffset => "sensor_offset",
            Effect::Gain => "gain",
        }
    }

    /// By catalogue name.
    pub fn from_name(s: &str) -> Option<Effect> {
        Effect::ALL.into_iter().find(|e| e.name() == s)
    }

    /// Extra parameters the effect adds to the motor's T, D (and V_max, which the velocity
    /// limit replaces by two).
    pub fn extra_params(self) -> usize {
        1
    }

    /// Extra parameters the effect adds in `m`: a velocity limit on the servo's target keeps
    /// the lag's V_max beside its two sides, one more than [`Effect::extra_params`].
    pub fn extra_params_in(self, m: &JointModel) -> usize {
        match (self, m.effects.velocity_limit.as_ref()) {
            (Effect::VelocityLimit, Some(v)) if !v.in_servo => 2,
            _ => self.extra_params(),
        }
    }

    /// The effect's parameters in `m`, by catalogue name (SI units).
    pub fn params_of(self, m: &JointModel) -> Vec<(&'static str, f64)> {
        let e = &m.effects;
        match self {
            Effect::Delay => vec![("delay_s", m.delay_s())],
            Effect::VelocityLimit => {
                let v = e.velocity_limit.as_ref();
                vec![
                    (
                        "v_pos_rad_s",
                        v.map_or(m.motor.v_max_rad_s, |v| v.v_pos_rad_s),
                    ),
                    (
                        "v_neg_rad_s",
                        v.map_or(m.motor.v_max_rad_s, |v| v.v_neg_rad_s),
                    ),
                ]
            }
            Effect::Backlash => vec![(
                "width_rad",
                e.backlash.as_ref().map_or(0.0, |b| b.width_rad),
            )],
            Effect::CoulombFriction => vec![(
                "threshold_rad",
                e.coulomb_friction
                    .as_ref()
                    .and_then(|c| c.threshold_rad)
                    .unwrap_or(0.0),
            )],
            Effect::SensorOffset => vec![(
                "offset_rad",
                e.sensor_offset.as_ref().map_or(0.0, |o| o.offset_rad),
            )],
            Effect::Gain => vec![("k", e.gain.as_ref().map_or(1.0, |g| g.k))],
        }
    }
}

/// Sum of squared reading errors of `m` over `segs`, and the sample count (the first sample of
/// each segment is the start state and not counted).
pub fn sse(m: &JointModel, disc: &Discretisation, segs: &[Segment]) -> (f64, usize) {
    let mut s = 0.0;
    let mut n = 0;
    for (seg, p) in segs.iter().zip(predict_all(m, disc, segs)) {
        for i in 1..p.len() {
            s += (p[i] - seg.measured[i]).powi(2);
        }
        n += p.len().saturating_sub(1);
    }
    (s, n)
}

/// A reading moves when it changes faster than this between two ticks, rad/s (the
/// localisation's "moving" condition).
pub const MOVING_RAD_S: f64 = 0.2;

/// `sse` over the samples where the measured joint moves (|Δreading| / tick > `MOVING_RAD_S`),
/// in direction `dir` (its sign) only, or either way for `None`, and their count. The samples
/// are chosen by the readings alone, so every model is scored on the same ones.
pub fn sse_moving_towards(
    m: &JointModel,
    disc: &Discretisation,
    segs: &[Segment],
    dir: Option<f64>,
) -> (f64, usize) {
    let mut s = 0.0;
    let mut n = 0;
    for (seg, p) in segs.iter().zip(predict_all(m, disc, segs)) {
        for i in 1..p.len().min(seg.measured.len()) {
            let v = (seg.measured[i] - seg.measured[i - 1]) / disc.control_dt;
            let v = dir.map_or(v.abs(), |d| v * d.signum());
            if v > MOVING_RAD_S {
                s += (p[i] - seg.measured[i]).powi(2);
                n += 1;
            }
        }
    }
    (s, n)
}

/// Residuals (measured − predicted) per segment.
pub fn residuals(m: &JointModel, disc: &Discretisation, segs: &[Segment]) -> Vec<Vec<f64>> {
    segs.iter()
        .zip(predict_all(m, disc, segs))
        .map(|(seg, p)| seg.measured.iter().zip(&p).map(|(a, b)| a - b).collect())
        .collect()
}

/// What a fit leaves free.
#[derive(Clone, Copy, Debug)]
pub struct FitSpec {
    /// Fit the dead time too (robot-wide calibration's first pass, or the `delay` effect).
    pub delay: bool,
    /// The effect whose parameters are fitted on top of the motor's.
    pub effect: Option<Effect>,
    /// The joint's own dead time, found in an earlier round, stays free: refitted from where
    /// it is (no scan over ticks) together with what else the fit leaves free.
    pub refit_delay: bool,
}

impl FitSpec {
    /// The motor's T, D, V_max alone (dead time and effects as they are).
    pub const MOTOR: FitSpec = FitSpec {
        delay: false,
        effect: None,
        refit_delay: false,
    };
}

/// Lowest V_max a fit may set, rad/s.
const V_MAX_FLOOR: f64 = 0.05;

/// A lag slower than any servo's: T of 75 ms or more (half of [`T_RANGE`]'s top; servos fit
/// 4–20 ms) or V_max of 0.5 rad/s or less (ten times its floor; legs fit 5–40 rad/s, and the
/// slowest one-sided limit the benchmarks hide is 1 rad/s).
const FROZEN_T_S: f64 = 0.075;
const FROZEN_V_RAD_S: f64 = 0.5;

/// Whether `m`'s lag barely moves ([`FROZEN_T_S`], [`FROZEN_V_RAD_S`]). A refit of T, D and
/// V_max turns into one when the readings sit far from the commands for a reason the lag cannot
/// express (a mis-zeroed joint, 0.3 rad off): staying near its first reading then beats following
/// the commands, and the frozen lag hides the offset from the search.
pub fn lag_frozen(m: &JointModel) -> bool {
    m.motor.t_s >= FROZEN_T_S || m.motor.v_max_rad_s <= FROZEN_V_RAD_S
}

/// [`fit`] of the lag alone (`spec` without an effect), guarded against freezing: when the fit
/// freezes a lag that was not frozen and the model has no reading offset, the lag is fitted
/// again with a constant offset beside it, which is then left out of the returned model (an
/// offset is a finding for the search to make, not calibration). Otherwise it is [`fit`]'s
/// answer unchanged. Returns the model and its SSE.
pub fn fit_lag(
    base: &JointModel,
    disc: &Discretisation,
    segs: &[Segment],
    spec: FitSpec,
    seed: u64,
) -> (JointModel, f64) {
    let (m, s) = fit(base, disc, segs, spec, seed);
    if spec.effect.is_some()
        || base
            .effects
            .sensor_offset
            .as_ref()
            .is_some_and(|o| o.enabled)
        || !lag_frozen(&m)
        || lag_frozen(base)
    {
        return (m, s);
    }
    let with = FitSpec {
        effect: Some(Effect::SensorOffset),
        ..spec
    };
    let (mut m, _) = fit(base, disc, segs, with, seed);
    m.effects.sensor_offset = None;
    let s = sse(&m, disc, segs).0;
    (m, s)
}

/// Calibration's [`fit_lag`] of T, D and V_max. A V_max above every speed the readings reach
/// leaves the cost flat, so a fit started there cannot come down to a cap the joint does hit
/// both ways (a symmetric limit is the lag's V_max, which calibration sets). So when the model
/// has no velocity limit, play or friction in force, one more fit starts at 1.2 × the fastest
/// recorded speed. It is kept only when it lowers the training error as a finding must: n_eff ·
/// ln of the SSE ratio below −[`BIC_THRESHOLD`](super::BIC_THRESHOLD) (the same parameters),
/// the RMSE to at most [`HELDOUT_RATIO`](super::HELDOUT_RATIO) of the first fit's, and the lag
/// not frozen. A cap the readings hit cuts the RMSE far more (to 0.40 on a knee capped at
/// 6.6 rad/s) than a lower V_max standing in for a hidden effect (0.985 beside an ankle's extra
/// 6.5 ms of dead time, simulator seed 4 set 0). Later refits start from the calibrated V_max,
/// so only calibration tries it; beside play a lower V_max traded against the band in training
/// and lost held out (simulator seed 3 set 2, play then read as friction).
pub fn calibrate_lag(
    base: &JointModel,
    disc: &Discretisation,
    segs: &[Segment],
    seed: u64,
) -> (JointModel, f64) {
    let best = fit_lag(base, disc, segs, FitSpec::MOTOR, seed);
    let v0 = 1.2 * fastest_recorded_speed(disc, segs);
    let e = &base.effects;
    let limited = e.velocity_limit.as_ref().is_some_and(|v| v.enabled)
        || e.backlash.as_ref().is_some_and(|b| b.enabled)
        || e.coulomb_friction.as_ref().is_some_and(|c| c.enabled);
    if limited || v0 <= FROZEN_V_RAD_S || v0 >= best.0.motor.v_max_rad_s {
        return best;
    }
    let mut m = base.clone();
    m.motor.v_max_rad_s = v0;
    let r = fit_with(&m, disc, segs, FitSpec::MOTOR, seed ^ (4 << 12), 400, false);
    let n_eff = effective_n(&best.0, disc, segs);
    let ratio = r.1.max(1e-300) / best.1.max(1e-300);
    let better = n_eff * ratio.ln() < -super::BIC_THRESHOLD && ratio.sqrt() <= super::HELDOUT_RATIO;
    if better && !lag_frozen(&r.0) {
        r
    } else {
        best
    }
}

/// Fits `spec`'s free parameters of `base` to `segs`; returns the fitted model and its SSE.
pub fn fit(
    base: &JointModel,
    disc: &Discretisation,
    segs: &[Segment],
    spec: FitSpec,
    seed: u64,
) -> (JointModel, f64) {
    fit_placed(base, disc, segs, spec, seed, None)
}

/// [`fit`] of an effect that has two placements, at one of them only (`second`):
/// - play (`spec.effect` = backlash, on a model without play): before the servo (`second`
///   false) or between the motor and the link;
/// - a velocity limit (on a model without one): on the servo's target (false) or in the servo
///   (see [`VelocityLimit`]).
///
/// The two placements are two structures, which the search judges as two candidates; [`fit`] is
/// the better of the two in training, with the same starts and seeds.
pub fn fit_at(
    base: &JointModel,
    disc: &Discretisation,
    segs: &[Segment],
    spec: FitSpec,
    seed: u64,
    second: bool,
) -> (JointModel, f64) {
    fit_placed(base, disc, segs, spec, seed, Some(second))
}

/// Whether a fit of `spec` on `base` may place its effect either way (then [`fit_at`] fits one
/// placement): play or a velocity limit on a model that has none yet.
pub fn placements(base: &JointModel, spec: FitSpec) -> bool {
    matches!(
        spec.effect,
        Some(Effect::Backlash) | Some(Effect::VelocityLimit)
    ) && !base_has(base, spec.effect)
}

/// Whether `m`'s effect `eff` sits at its second placement ([`fit_at`]): play after the motor,
/// a velocity limit in the servo.
pub fn second_placement(eff: Effect, m: &JointModel) -> bool {
    match eff {
        Effect::Backlash => m.effects.backlash.as_ref().is_some_and(|b| b.after_motor),
        Effect::VelocityLimit => m
            .effects
            .velocity_limit
            .as_ref()
            .is_some_and(|v| v.in_servo),
        _ => false,
    }
}

fn fit_placed(
    base: &JointModel,
    disc: &Discretisation,
    segs: &[Segment],
    spec: FitSpec,
    seed: u64,
    place: Option<bool>,
) -> (JointModel, f64) {
    let fit_delay = spec.delay || spec.effect == Some(Effect::Delay);
    // a free dead time starts from a scan over whole ticks with the motor refitted at each (a
    // lag can mimic part of a dead time, so the cost has one valley per tick)
    let mut start = base.clone();
    if fit_delay {
        let mut best = (f64::INFINITY, start.clone());
        for k in 0..=8 {
            // the lag fitted without the dead time has absorbed it: restart it from three
            // time constants at every dead time
            for (i, f) in [1.0, 0.4, 0.15].into_iter().enumerate() {
                let mut m = start.clone();
                set_delay(&mut m, k as f64 * 0.01);
                m.motor.t_s = (m.motor.t_s * f).clamp(T_RANGE.0, T_RANGE.1);
                let (m, s) = fit_with(
                    &m,
                    disc,
                    segs,
                    FitSpec::MOTOR,
                    seed ^ k ^ ((i as u64) << 20),
                    60,
                    false,
                );
                if s < best.0 {
                    best = (s, m);
                }
            }
        }
        start = best.1;
    }
    // play and friction have a valley per size of the stick band: start from three sizes
    let sizes: &[f64] = match spec.effect {
        Some(Effect::Backlash) => &[0.005, 0.02, 0.06],
        Some(Effect::CoulombFriction) => &[0.0025, 0.01, 0.03],
        _ => &[],
    };
    if spec.effect.is_none() {
        // the motor alone: three starting time constants, as the lag's cost has a slow, lightly
        // damped valley beside the right one
        let mut best: Option<(JointModel, f64)> = None;
        for (i, f) in [1.0, 2.5, 0.4].into_iter().enumerate() {
            let mut m = start.clone();
            m.motor.t_s = (m.motor.t_s * f).clamp(T_RANGE.0, T_RANGE.1);
            let r = fit_with(
                &m,
                disc,
                segs,
                spec,
                seed ^ ((i as u64 + 1) << 12),
                400,
                false,
            );
            if best.as_ref().is_none_or(|b| r.1 < b.1) {
                best = Some(r);
            }
        }
        return best.expect("three starts");
    }
    if spec.effect == Some(Effect::VelocityLimit) && !base_has(&start, spec.effect) {
        // on the target or in the servo, from the same start and seed
        let mut best: Option<(JointModel, f64)> = None;
        for in_servo in [false, true] {
            if place.is_some_and(|p| p != in_servo) {
                continue;
            }
            let r = fit_with(&start, disc, segs, spec, seed, 400, in_servo);
            if best.as_ref().is_none_or(|b| r.1 < b.1) {
                best = Some(r);
            }
        }
        return best.expect("one placement at least");
    }
    if sizes.is_empty() || base_has(&start, spec.effect) {
        return fit_with(&start, disc, segs, spec, seed, 400, false);
    }
    // play may sit before the servo or after the motor: both placements start from each size
    let places: &[bool] = if spec.effect == Some(Effect::Backlash) {
        &[false, true]
    } else {
        &[false]
    };
    let mut best: Option<(JointModel, f64)> = None;
    for (i, (&w, &after)) in sizes
        .iter()
        .flat_map(|w| places.iter().map(move |a| (w, a)))
        .enumerate()
    {
        if place.is_some_and(|p| p != after) {
            continue;
        }
        let mut m = start.clone();
        if spec.effect == Some(Effect::Backlash) {
            m.effects.backlash = Some(Backlash {
                enabled: true,
                width_rad: w,
                after_motor: after,
            });
        } else {
            m.effects.coulomb_friction = Some(CoulombFriction {
                enabled: true,
                torque_nm: 0.0,
                threshold_rad: Some(w),
            });
        }
        let r = fit_with(&m, disc, segs, spec, seed ^ (i as u64 + 1) << 8, 300, false);
        if best.as_ref().is_none_or(|b| r.1 < b.1) {
            best = Some(r);
        }
    }
    best.expect("three starts")
}

fn base_has(m: &JointModel, e: Option<Effect>) -> bool {
    match e {
        Some(Effect::Backlash) => m.effects.backlash.as_ref().is_some_and(|b| b.enabled),
        Some(Effect::VelocityLimit) => m.effects.velocity_limit.as_ref().is_some_and(|v| v.enabled),
        Some(Effect::CoulombFriction) => m
            .effects
            .coulomb_friction
            .as_ref()
            .is_some_and(|c| c.enabled),
        _ => false,
    }
}

fn fit_with(
    start: &JointModel,
    disc: &Discretisation,
    segs: &[Segment],
    spec: FitSpec,
    seed: u64,
    evals_per_param: usize,
    new_limit_in_servo: bool,
) -> (JointModel, f64) {
    // a switched-off effect does nothing: the fit neither starts from it nor keeps it
    let start = JointModel {
        effects: start.effects.in_force(),
        ..start.clone()
    };
    // a limit the model has keeps its placement; a new one takes the one asked for
    let in_servo = start
        .effects
        .velocity_limit
        .as_ref()
        .map_or(new_limit_in_servo, |v| v.in_servo);
    let asym = start.effects.velocity_limit.is_some() || spec.effect == Some(Effect::VelocityLimit);
    let fit_delay = spec.delay || spec.effect == Some(Effect::Delay) || spec.refit_delay;
    // parameter vector: x0 + scale·z
    let mut x0 = vec![start.motor.t_s.ln(), start.motor.d.ln()];
    let mut scale = vec![0.4, 0.4];
    let (vp, vn) = start
        .effects
        .velocity_limit
        .as_ref()
        .map_or((start.motor.v_max_rad_s, start.motor.v_max_rad_s), |v| {
            (v.v_pos_rad_s, v.v_neg_rad_s)
        });
    if asym {
        let (vp, vn) = if start.effects.velocity_limit.is_some() {
            (vp, vn)
        } else {
            // start each direction just above the fastest recorded speed that way
            let mut m = (0.0f64, 0.0f64);
            for s in segs {
                for w in s.measured.windows(2) {
                    let v = (w[1] - w[0]) / disc.control_dt;
                    m = (m.0.max(v), m.1.max(-v));
                }
            }
            // (the lower bound no higher than the model's own limit, which may sit below it)
            (
                (1.2 * m.0).clamp(0.1f64.min(vp), vp),
                (1.2 * m.1).clamp(0.1f64.min(vn), vn),
            )
        };
        x0.extend([vp.ln(), vn.ln()]);
        scale.extend([0.5, 0.5]);
        if !in_servo {
            // on the target the lag keeps a V_max of its own, which calibration fitted as one
            // symmetric value between the joint's slow side and its fast one: free, started
            // no lower than the limit's faster side
            x0.push(start.motor.v_max_rad_s.max(vp.max(vn)).ln());
            scale.push(0.5);
        }
    } else {
        x0.push(start.motor.v_max_rad_s.ln());
        scale.push(0.5);
    }
    if fit_delay {
        x0.push(start.delay_s());
        scale.push(0.005);
    }
    let extra_at = x0.len();
    match spec.effect {
        Some(Effect::Backlash) => {
            x0.push(
                start
                    .effects
                    .backlash
                    .as_ref()
                    .map_or(0.005, |b| b.width_rad),
            );
            scale.push(0.01);
        }
        Some(Effect::CoulombFriction) => {
            x0.push(
                start
                    .effects
                    .coulomb_friction
                    .as_ref()
                    .and_then(|c| c.threshold_rad)
                    .unwrap_or(0.005),
            );
            scale.push(0.01);
        }
        Some(Effect::SensorOffset) => {
            // start from the mean residual
            let r = residuals(&start, disc, segs);
            let (s, n) = r
                .iter()
                .flatten()
                .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
            x0.push(start.effects.offset_rad() + if n > 0 { s / n as f64 } else { 0.0 });
            scale.push(0.01);
        }
        Some(Effect::Gain) => {
            x0.push(start.effects.gain.as_ref().map_or(1.0, |g| g.k).ln());
            scale.push(0.05);
        }
        _ => {}
    }
    let build = |z: &[f64]| -> JointModel {
        let x: Vec<f64> = z
            .iter()
            .zip(&x0)
            .zip(&scale)
            .map(|((z, x0), s)| x0 + s * z)
            .collect();
        let mut m = start.clone();
        m.motor.t_s = x[0].exp().clamp(T_RANGE.0, T_RANGE.1);
        m.motor.d = x[1].exp().clamp(D_RANGE.0, D_RANGE.1);
        let mut i = 2;
        if asym {
            let (p, n) = (
                x[2].exp().clamp(V_MAX_FLOOR, 500.0),
                x[3].exp().clamp(V_MAX_FLOOR, 500.0),
            );
            m.effects.velocity_limit = Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: p,
                v_neg_rad_s: n,
                in_servo,
            });
            i += 2;
            if in_servo {
                // the limit replaces the lag's own V_max
                m.motor.v_max_rad_s = p.max(n);
            } else {
                m.motor.v_max_rad_s = x[i].exp().clamp(V_MAX_FLOOR, 500.0);
                i += 1;
            }
        } else {
            m.motor.v_max_rad_s = x[2].exp().clamp(V_MAX_FLOOR, 500.0);
            i += 1;
        }
        if fit_delay {
            set_delay(&mut m, x[i].clamp(0.0, 0.2));
        }
        let v = x.get(extra_at).copied().unwrap_or(0.0);
        match spec.effect {
            Some(Effect::Backlash) => {
                m.effects.backlash = Some(Backlash {
                    enabled: true,
                    width_rad: v.abs(),
                    after_motor: start
                        .effects
                        .backlash
                        .as_ref()
                        .is_some_and(|b| b.after_motor),
                })
            }
            Some(Effect::CoulombFriction) => {
                m.effects.coulomb_friction = Some(CoulombFriction {
                    enabled: true,
                    torque_nm: 0.0,
                    threshold_rad: Some(v.abs()),
                })
            }
            Some(Effect::SensorOffset) => {
                m.effects.sensor_offset = Some(SensorOffset {
                    enabled: true,
                    offset_rad: v,
                })
            }
            Some(Effect::Gain) => {
                m.effects.gain = Some(Gain {
                    enabled: true,
                    k: v.exp(),
                })
            }
            _ => {}
        }
        m
    };
    // the multibody term's weight is fitted with the rest, in closed form
    let build = |z: &[f64]| -> (JointModel, f64) {
        let mut m = build(z);
        let (s, w) = profile_term_weight(&m, disc, segs);
        m.term_weight = w;
        (m, s)
    };
    let cost = |z: &[f64]| {
        // a soft wall keeps the search where the clamps are not active
        let wall: f64 = z.iter().map(|v| (v.abs() - 12.0).max(0.0).powi(2)).sum();
        build(z).1 + wall
    };
    let z0 = vec![0.0; x0.len()];
    let opts = CmaOptions {
        seed,
        max_fevals: Some(evals_per_param * x0.len()),
        tolfun: 1e-14,
        tolx: 1e-6,
        ..Default::default()
    };
    let (z, f) = match minimize(cost, &z0, 1.0, opts, Restarts::None) {
        Ok(r) => (r.x, r.f),
        Err(_) => (z0.clone(), cost(&z0)),
    };
    // never return worse than the start
    let f0 = cost(&z0);
    if f0 <= f {
        (build(&z0).0, f0)
    } else {
        (build(&z).0, f)
    }
}

/// Sets the dead time of a working model (the delay effect when present or when the motor has
/// none, else the motor's).
pub fn set_delay(m: &mut JointModel, d: f64) {
    m.effects.delay = Some(Delay {
        enabled: true,
        delay_s: d,
        sensor_s: 0.0,
    });
    m.motor.delay_s = d;
}

/// Lag-1 autocorrelation of residual series (pooled), clamped to [0, 0.999].
pub fn lag1_autocorrelation(r: &[Vec<f64>]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for s in r {
        if s.len() < 3 {
            continue;
        }
        let m = s.iter().sum::<f64>() / s.len() as f64;
        for i in 0..s.len() {
            den += (s[i] - m).powi(2);
            if i > 0 {
                num += (s[i] - m) * (s[i - 1] - m);
            }
        }
    }
    if den <= 0.0 {
        0.0
    } else {
        (num / den).clamp(0.0, 0.999)
    }
}

/// The effective number of independent samples in `m`'s residuals on `segs`: the count shrunk
/// by their lag-1 autocorrelation ρ, n·(1 − ρ)/(1 + ρ), no fewer than 20 (or n). The BIC tests
/// weigh an SSE ratio by it.
pub fn effective_n(m: &JointModel, disc: &Discretisation, segs: &[Segment]) -> f64 {
    let rho = lag1_autocorrelation(&residuals(m, disc, segs));
    let n = sse(m, disc, segs).1 as f64;
    (n * (1.0 - rho) / (1.0 + rho)).clamp(20.0_f64.min(n), n)
}

/// The fastest speed the readings of `segs` show between two ticks, either way, rad/s.
fn fastest_recorded_speed(disc: &Discretisation, segs: &[Segment]) -> f64 {
    segs.iter()
        .flat_map(|s| s.measured.windows(2))
        .map(|w| ((w[1] - w[0]) / disc.control_dt).abs())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::joints::Joint;
    use crate::motor::model::default_motor_params;

    /// Segments whose readings are `truth`'s prediction plus `w` times a known term.
    fn segments(truth: &JointModel, w: f64) -> Vec<Segment> {
        let disc = Discretisation::default();
        (0..3)
            .map(|t| {
                let command: Vec<f64> = (0..120)
                    .map(|k| 0.2 * ((k / 30 + t) % 3) as f64 - 0.1)
                    .collect();
                let term: Vec<f64> = (0..120)
                    .map(|k| 0.004 * (0.21 * k as f64 + t as f64).sin())
                    .collect();
                let mut measured = truth.predict(&disc, &command, -0.1);
                for (m, c) in measured.iter_mut().zip(&term) {
                    *m += w * c;
                }
                // the start state is the model's: its first reading carries no term
                measured[0] = -0.1;
                Segment {
                    trial: t as u64,
                    command,
                    measured,
                    multibody: term,
                }
            })
            .collect()
    }

    /// `m`'s T is within `rel` of `truth`'s.
    fn assert_t_within(m: &JointModel, truth: &JointModel, rel: f64) {
        assert!(
            (m.motor.t_s / truth.motor.t_s - 1.0).abs() < rel,
            "T {} vs {}",
            m.motor.t_s,
            truth.motor.t_s
        );
    }

    #[test]
    fn the_term_weight_is_the_least_squares_one_and_clamped_to_its_range() {
        let disc = Discretisation::default();
        let m = JointModel::plain(default_motor_params()[&Joint::LKneePitch]);
        // readings = the model + 0.7 × the term: the profile gives 0.7 back and a zero error
        let (s, w) = profile_term_weight(&m, &disc, &segments(&m, 0.7));
        assert!((w - 0.7).abs() < 1e-9, "weight {w}");
        assert!(s < 1e-12, "SSE {s}");
        // 2.5 × the term: clamped to 1.5, and the SSE is the one at 1.5
        let segs = segments(&m, 2.5);
        let (s, w) = profile_term_weight(&m, &disc, &segs);
        assert_eq!(w, TERM_WEIGHT_RANGE.1);
        let at = JointModel {
            term_weight: w,
            ..m.clone()
        };
        assert!((s - sse(&at, &disc, &segs).0).abs() < 1e-12);
    }

    #[test]
    fn a_fit_sets_the_term_weight_together_with_the_motor() {
        // the truth is the model with a 20 % slower lag and 0.8 × the term; a fit from the
        // shipped lag with weight 1 finds both (tolerance 2 %: CMA-ES's stopping rule)
        let disc = Discretisation::default();
        let base = JointModel::plain(default_motor_params()[&Joint::LKneePitch]);
        let mut truth = base.clone();
        truth.motor.t_s *= 1.2;
        let segs = segments(&truth, 0.8);
        let (m, s) = fit(&base, &disc, &segs, FitSpec::MOTOR, 3);
        assert!(
            (m.term_weight - 0.8).abs() < 0.016,
            "weight {}",
            m.term_weight
        );
        assert_t_within(&m, &truth, 0.02);
        assert!((s - sse(&m, &disc, &segs).0).abs() < 1e-12);
    }

    #[test]
    fn a_play_fit_is_the_better_in_training_of_its_two_placements_fitted_apart() {
        // the truth has 0.03 rad of play between the motor and the link
        let disc = Discretisation::default();
        let base = JointModel::plain(default_motor_params()[&Joint::LKneePitch]);
        let mut truth = base.clone();
        truth.effects.backlash = Some(Backlash {
            enabled: true,
            width_rad: 0.03,
            after_motor: true,
        });
        let segs = segments(&truth, 0.0);
        let spec = FitSpec {
            delay: false,
            effect: Some(Effect::Backlash),
            refit_delay: false,
        };
        assert!(placements(&base, spec));
        assert!(
            !placements(&truth, spec),
            "a model with play keeps its placement"
        );
        let placed = |after: bool| {
            let (m, s) = fit_at(&base, &disc, &segs, spec, 5, after);
            let b = m.effects.backlash.clone().expect("play fitted");
            assert_eq!(b.after_motor, after);
            (m, s, b.width_rad)
        };
        let (before, after) = (placed(false), placed(true));
        let (m, s) = fit(&base, &disc, &segs, spec, 5);
        let best = if after.1 < before.1 { &after } else { &before };
        assert_eq!(m, best.0);
        assert_eq!(s, best.1);
        // the right placement recovers the width (5 %: CMA-ES's stopping rule on noiseless data)
        assert!((after.2 / 0.03 - 1.0).abs() < 0.05, "width {}", after.2);
    }

    #[test]
    fn calibration_finds_a_symmetric_v_max_the_readings_hit_from_a_model_far_above_it_but_not_beside_play(
    ) {
        // the knee's shipped V_max is 38.8 rad/s; the truth's lag is capped at 1.5 rad/s, which
        // every 0.2 rad step of the segments reaches. From 38.8 the cost is flat for a long way
        // down, so a fit started there alone stays far above; calibration's start just above the
        // fastest recorded speed finds it (5 %: CMA-ES's stopping rule on noiseless data)
        let disc = Discretisation::default();
        let base = JointModel::plain(default_motor_params()[&Joint::LKneePitch]);
        let mut truth = base.clone();
        truth.motor.v_max_rad_s = 1.5;
        let segs = segments(&truth, 0.0);
        let (stuck, _) = fit_with(&base, &disc, &segs, FitSpec::MOTOR, 3, 400, false);
        assert!(stuck.motor.v_max_rad_s > 3.0, "{:?}", stuck.motor);
        let (m, s) = calibrate_lag(&base, &disc, &segs, 3);
        assert!(
            (m.motor.v_max_rad_s / 1.5 - 1.0).abs() < 0.05,
            "V_max {}",
            m.motor.v_max_rad_s
        );
        assert!((s - sse(&m, &disc, &segs).0).abs() < 1e-12);
        // beside play the start is not tried (a lower V_max can trade against the band): the
        // calibration is the plain lag fit, bit for bit
        let mut played = base.clone();
        played.effects.backlash = Some(crate::effects::Backlash {
            enabled: true,
            width_rad: 0.02,
            after_motor: false,
        });
        let plain = fit_lag(&played, &disc, &segs, FitSpec::MOTOR, 3);
        let cal = calibrate_lag(&played, &disc, &segs, 3);
        assert_eq!(plain.1.to_bits(), cal.1.to_bits());
        assert!(cal.0.motor.v_max_rad_s > 3.0, "{:?}", cal.0.motor);
        // readings that never reach the model's V_max do not get a binding one
        let free = segments(&base, 0.0);
        let (m, _) = calibrate_lag(&base, &disc, &free, 3);
        let fastest = fastest_recorded_speed(&disc, &free);
        assert!(
            m.motor.v_max_rad_s > fastest,
            "V_max {} against the fastest recorded speed {fastest}",
            m.motor.v_max_rad_s
        );
    }

    #[test]
    fn a_lag_fit_does_not_freeze_on_a_mis_zeroed_joint_and_leaves_the_offset_to_the_search() {
        // readings 0.3 rad above what the shipped lag gives: a plain refit of T, D and V_max
        // freezes the lag (staying near the first reading beats following the steps), the
        // guarded one fits the lag itself and returns it without the offset
        let disc = Discretisation::default();
        let truth = JointModel::plain(default_motor_params()[&Joint::LAnkleRoll]);
        let mut segs = segments(&truth, 0.0);
        for s in &mut segs {
            for m in &mut s.measured {
                *m += 0.3;
            }
        }
        let (plain, _) = fit(&truth, &disc, &segs, FitSpec::MOTOR, 3);
        assert!(lag_frozen(&plain), "plain fit: {:?}", plain.motor);
        let (m, s) = fit_lag(&truth, &disc, &segs, FitSpec::MOTOR, 3);
        assert!(!lag_frozen(&m), "guarded fit: {:?}", m.motor);
        assert!(m.effects.sensor_offset.is_none());
        // tolerance 5 %: the offset is fitted beside the lag, to CMA-ES's stopping rule
        assert_t_within(&m, &truth, 0.05);
        assert!((s - sse(&m, &disc, &segs).0).abs() < 1e-9);
        // where the lag does not freeze, the guarded fit is the plain one
        let clean = segments(&truth, 0.0);
        let a = fit(&truth, &disc, &clean, FitSpec::MOTOR, 3);
        let b = fit_lag(&truth, &disc, &clean, FitSpec::MOTOR, 3);
        assert_eq!(a.0, b.0);
        assert_eq!(a.1, b.1);
    }

    #[test]
    fn an_offset_fit_ignores_an_offset_the_model_has_switched_off() {
        // readings 0.02 rad above the lag's; the model carries a switched-off 0.3 rad offset (as
        // a model file writes one to override its default set). The fit starts from the mean
        // residual of the model as it predicts (without the 0.3 rad) and returns the 0.02 rad;
        // started 0.3 rad away it could not get there (its steps are 0.01 rad). Tolerance 5 %:
        // the offset is fitted beside the lag, to CMA-ES's stopping rule.
        let disc = Discretisation::default();
        let truth = JointModel::plain(default_motor_params()[&Joint::LAnkleRoll]);
        let mut segs = segments(&truth, 0.0);
        for s in &mut segs {
            for m in &mut s.measured {
                *m += 0.02;
            }
        }
        let mut base = truth.clone();
        base.effects.sensor_offset = Some(SensorOffset {
            enabled: false,
            offset_rad: 0.3,
        });
        let spec = FitSpec {
            effect: Some(Effect::SensorOffset),
            ..FitSpec::MOTOR
        };
        let (m, _) = fit(&base, &disc, &segs, spec, 3);
        let o = m.effects.sensor_offset.as_ref().expect("fitted offset");
        assert!(o.enabled);
        assert!(
            (o.offset_rad / 0.02 - 1.0).abs() < 0.05,
            "offset {}",
            o.offset_rad
        );
    }
}
