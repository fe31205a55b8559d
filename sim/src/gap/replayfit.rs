//! A second look judged on the simulated robot itself. A near-miss candidate (see
//! `GapOptions::second_look_ratio`) on a joint whose servo the lag matching of
//! `gap::multibody` gets only roughly right (a hip pitch that carries the whole leg: its
//! matched gains land 10–30 % off, and the effect's parameter trades against them) is judged by
//! replaying the recording's commands on the model's hung-up robot:
//! - robot A has the joint's found effects; the joint's servo gains (kp, kd as multiples of the
//!   model's) are fitted so that its simulated angle follows the readings of the training trials;
//! - robot B has the candidate too; the gains and the candidate's parameter are fitted together.
//!
//! Both fits are the same pattern search (each coordinate tried both ways, the two replays run
//! in parallel, the step halved when no move helps), so neither robot gets a better optimiser
//! than the other. The candidate is then judged on the training SSE (BIC, one extra parameter)
//! and on the held-out trials, which neither fit saw, by the tests every finding passes.
//!
//! Only effects with one parameter are judged this way (play, dry friction, an offset, a gain);
//! the others keep the chain-model judgement.
//!
//! A joint found with a dead time of its own is replayed once more on the final robot
//! (`gap::joints`), with every servo of its limb fitted to the readings at once, the recorded
//! ones and those the recording does not show ([`fit_servos_on_robot`], Levenberg–Marquardt
//! through replays): a joint's readings carry its neighbours' gains as well as its own, the
//! multibody term's lag matching leaves the recorded ones 10–30 % off, and nothing but the
//! readings tells the others.

use super::fit::Effect;
use super::multibody::replay_trial;
use super::synth::TrueAngles as SynthTrueAngles;
use crate::config::WorldConfig;
use crate::effects::EffectSet;
use crate::error::Result;
use crate::joints::Joint;
use crate::motor::data::Recording;
use crate::world::World;
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};

/// Most replays of one fit.
const MAX_REPLAYS: usize = 48;
/// The search stops when every step is below this (relative), 1 %.
const MIN_STEP: f64 = 0.01;

/// Whether a candidate of `eff` can be judged by [`fit_on_robot`].
pub fn judged_by_replay(eff: Effect) -> bool {
    matches!(
        eff,
        Effect::Backlash | Effect::CoulombFriction | Effect::SensorOffset | Effect::Gain
    )
}

/// The one parameter of `eff` in `set`, if the set has it.
pub fn param(set: &EffectSet, eff: Effect) -> Option<f64> {
    match eff {
        Effect::Backlash => set.backlash.as_ref().map(|b| b.width_rad),
        Effect::CoulombFriction => set.coulomb_friction.as_ref().and_then(|c| c.threshold_rad),
        Effect::SensorOffset => set.sensor_offset.as_ref().map(|o| o.offset_rad),
        Effect::Gain => set.gain.as_ref().map(|g| g.k),
        _ => None,
    }
}

/// Sets the one parameter of `eff` in `set` (which must have the effect).
pub fn set_param(set: &mut EffectSet, eff: Effect, v: f64) {
    match eff {
        Effect::Backlash => {
            if let Some(b) = set.backlash.as_mut() {
                b.width_rad = v.max(0.0);
            }
        }
        Effect::CoulombFriction => {
            if let Some(c) = set.coulomb_friction.as_mut() {
                c.threshold_rad = Some(v.max(0.0));
            }
        }
        Effect::SensorOffset => {
            if let Some(o) = set.sensor_offset.as_mut() {
                o.offset_rad = v;
            }
        }
        Effect::Gain => {
            if let Some(g) = set.gain.as_mut() {
                g.k = v;
            }
        }
        _ => {}
    }
}

/// What a fit on the robot found.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotFit {
    /// The joint's stiffness and damping as multiples of the model's.
    pub kp_scale: f64,
    /// …
    pub kd_scale: f64,
    /// The candidate's parameter (None for robot A).
    pub param: Option<f64>,
    /// SSE of the simulated angle against the readings, training trials (rad², samples).
    pub train: (f64, usize),
    /// … held-out trials.
    pub test: (f64, usize),
    /// Replays it took.
    pub replays: usize,
}

/// The trials of `rec` in `test_ids` (`held_out`) or not in them.
fn trials_of(rec: &Recording, test_ids: &BTreeSet<u64>, held_out: bool) -> Recording {
    Recording {
        trials: rec
            .trials
            .iter()
            .filter(|t| test_ids.contains(&t.id) == held_out)
            .cloned()
            .collect(),
    }
}

/// A sum of squared errors (rad²) and the samples in it.
type Sse = (f64, usize);

/// SSE of `joint`'s simulated angle against its readings in `rec`, split by trial id. With a
/// `bound`, gives up (None) as soon as the ticks replayed so far sum to at least `bound`: the
/// sum only grows tick by tick (floating-point addition of a non-negative term never lowers
/// it), so the whole would be at least as large, and a search that keeps a point only when it
/// beats `bound` decides as it would on the full sum. The terms are added in the same order
/// either way, so a sum that is not cut short is the same to the bit.
fn sse_of(
    cfg: &WorldConfig,
    rec: &Recording,
    joint: Joint,
    test_ids: &BTreeSet<u64>,
    bound: Option<f64>,
) -> Result<Option<(Sse, Sse)>> {
    let mut world = World::new(cfg)?;
    let (mut tr, mut te) = ((0.0, 0usize), (0.0, 0usize));
    for t in &rec.trials {
        let Some(s) = t.joints.get(&joint) else {
            // the joint is not in this trial: nothing of it to compare
            continue;
        };
        let in_test = test_ids.contains(&t.id);
        // the other split's sum, which this trial does not change
        let rest = if in_test { tr.0 } else { te.0 };
        let acc = if in_test { &mut te } else { &mut tr };
        let mut k = 0;
        let go_on = |truth: &SynthTrueAngles| {
            let q = truth.get(&joint).and_then(|v| v.last());
            if let (Some(q), Some(m)) = (q, s.measured.get(k)) {
                acc.0 += (q - m) * (q - m);
                acc.1 += 1;
            }
            k += 1;
            bound.is_none_or(|b| acc.0 + rest < b)
        };
        if replay_trial(&mut world, t, go_on)?.is_none() {
            return Ok(None);
        }
    }
    Ok(Some((tr, te)))
}

/// `joint`'s simulated angle (rad), tick by tick, when trial `id` of `rec` is replayed on
/// `robot` (empty when the trial is not in `rec` or does not move the joint).
pub fn replayed_angles(
    robot: &WorldConfig,
    rec: &Recording,
    joint: Joint,
    id: u64,
) -> Result<Vec<f64>> {
    let Some(t) = rec
        .trials
        .iter()
        .find(|t| t.id == id && t.joints.contains_key(&joint))
    else {
        return Ok(vec![]);
    };
    let mut world = World::new(robot)?;
    let mut out = Vec::with_capacity(t.time.len());
    replay_trial(&mut world, t, |truth: &SynthTrueAngles| {
        if let Some(q) = truth.get(&joint).and_then(|v| v.last()) {
            out.push(*q);
        }
        true
    })?;
    Ok(out)
}

/// Fits `joint`'s servo gains on `robot` (and, with `candidate`, the parameter of that effect,
/// which `robot` must have switched on for the joint) to the readings of the training trials of
/// `rec` (those not in `test_ids`), starting from `start` gains (multiples of `base`'s) and the
/// candidate's start value. Runs its replays on the caller's rayon pool, two at a time. Gives up
/// (None) once `stop` is set, which it checks before each pair of replays; without a `stop` it
/// always returns a fit.
#[allow(clippy::too_many_arguments)]
pub fn fit_on_robot(
    robot: &WorldConfig,
    base: &WorldConfig,
    rec: &Recording,
    joint: Joint,
    test_ids: &BTreeSet<u64>,
    start: (f64, f64),
    candidate: Option<(Effect, f64)>,
    stop: Option<&AtomicBool>,
) -> Result<Option<RobotFit>> {
    let train_rec = trials_of(rec, test_ids, false);
    let g0 = base.gains_for(joint).clone();
    let name = joint.name().to_string();
    // x = (u, v[, the parameter as a multiple of its start value]) with ln kp = u + v and
    // ln kd = u − v: kp and kd scaled together (u) move along the valley of a lag that keeps
    // its damping, which coordinates in kp and kd alone would cross in small zigzags
    let p0 = candidate.map(|c| c.1);
    let cfg_at = |x: &[f64]| -> WorldConfig {
        let mut c = robot.clone();
        let mut g = g0.clone();
        g.kp_nm_per_rad *= (x[0] + x[1]).exp();
        g.kd_nms_per_rad *= (x[0] - x[1]).exp();
        c.servo.joints.insert(name.clone(), g);
        if let (Some((eff, _)), Some(p0), Some(f)) = (candidate, p0, x.get(2)) {
            if let Some(set) = c.actuator.joints.get_mut(&name) {
                set_param(set, eff, p0 * f);
            }
        }
        c
    };
    // a point's training SSE; +∞ once it reaches `bound` (no better than the best so far)
    let cost = |x: &[f64], bound: Option<f64>| -> Result<f64> {
        Ok(
            sse_of(&cfg_at(x), &train_rec, joint, &BTreeSet::new(), bound)?
                .map_or(f64::INFINITY, |s| s.0 .0),
        )
    };
    let (lp, ld) = (start.0.ln(), start.1.ln());
    let mut x: Vec<f64> = vec![0.5 * (lp + ld), 0.5 * (lp - ld)];
    let mut step: Vec<f64> = vec![0.16, 0.16];
    if candidate.is_some() {
        x.push(1.0);
        step.push(0.16);
    }
    let mut best = cost(&x, None)?;
    let mut replays = 1;
    'search: while step.iter().any(|&s| s >= MIN_STEP) {
        for k in 0..x.len() {
            if step[k] < MIN_STEP {
                continue;
            }
            if replays + 2 > MAX_REPLAYS {
                break 'search;
            }
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                return Ok(None);
            }
            let (mut up, mut down) = (x.clone(), x.clone());
            up[k] += step[k];
            down[k] -= step[k];
            // a point is kept only when it beats `best`, so each replay may stop once it
            // cannot: the same decisions as on full sums
            let (cu, cd) = rayon::join(|| cost(&up, Some(best)), || cost(&down, Some(best)));
            replays += 2;
            let (cu, cd) = (cu?, cd?);
            if cu < best && cu <= cd {
                best = cu;
                x = up;
            } else if cd < best {
                best = cd;
                x = down;
            } else {
                step[k] *= 0.5;
            }
        }
    }
    let (train, test) =
        sse_of(&cfg_at(&x), rec, joint, test_ids, None)?.expect("no bound, so no early stop");
    Ok(Some(RobotFit {
        kp_scale: (x[0] + x[1]).exp(),
        kd_scale: (x[0] - x[1]).exp(),
        param: p0.zip(x.get(2)).map(|(p, f)| p * f),
        train,
        test,
        replays: replays + 1,
    }))
}

/// What a fit of several servos at once on the robot found.
#[derive(Clone, Debug)]
pub struct ServosFit {
    /// Per joint fitted: its stiffness and damping as multiples of the model's.
    pub scales: std::collections::BTreeMap<Joint, (f64, f64)>,
    /// The robot with every fitted servo.
    pub robot: WorldConfig,
    /// Per joint fitted: SSE of its simulated angle against its readings, training trials and
    /// held-out trials (rad², samples), on the robot with every fitted servo.
    pub sse: std::collections::BTreeMap<Joint, (Sse, Sse)>,
    /// Replays it took.
    pub replays: usize,
}

/// Per joint of `joints`, from one replay of each trial of `rec` on `cfg`: its simulated angle
/// less its reading (rad) at each tick, trial after trial.
fn residuals_each(cfg: &WorldConfig, rec: &Recording, joints: &[Joint]) -> Result<Vec<Vec<f64>>> {
    let mut world = World::new(cfg)?;
    let mut res = vec![vec![]; joints.len()];
    for t in &rec.trials {
        let mut k = 0;
        replay_trial(&mut world, t, |truth: &SynthTrueAngles| {
            for (o, j) in res.iter_mut().zip(joints) {
                let q = truth.get(j).and_then(|v| v.last());
                let m = t.joints.get(j).and_then(|s| s.measured.get(k));
                if let (Some(q), Some(m)) = (q, m) {
                    o.push(q - m);
                }
            }
            k += 1;
            true
        })?;
    }
    Ok(res)
}

fn sum_sq(r: &[f64]) -> f64 {
    r.iter().map(|e| e * e).sum()
}

/// Relative step of the finite differences in ln kp and ln kd.
const FD_STEP: f64 = 0.05;
/// Levenberg–Marquardt damping of [`fit_servos_on_robot`]'s first step, relative to the
/// diagonal of the normal equations.
const DAMPING: f64 = 1e-2;
/// Largest change of any ln kp or ln kd in one step of [`fit_servos_on_robot`] (the step is
/// shortened as a whole, so that it keeps its direction).
const MAX_LOG_STEP: f64 = 0.3;
/// The fitted gains stay within this factor of the model's either way.
const MAX_SCALE: f64 = 5.0;

/// Which part of the hung-up robot a joint moves. The torso is held fixed, so a servo moves
/// the joints of its own limb; the one HipYawPitch motor turns both hip hinges and so moves
/// both legs. A leg's servos reach the other leg only through the give of that motor (its
/// hinges are one), which [`moves`] leaves out: in simulator seed 3's set 24, the other leg's
/// knee at the model's gains instead of its own moves a knee's replay by 0.004° in training and
/// nothing held out, where the HipYawPitch motor's own gains move it by 0.05°.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Limb {
    LeftLeg,
    RightLeg,
    BothLegs,
    LeftArm,
    RightArm,
    Head,
}

fn limb(j: Joint) -> Limb {
    let n = j.name();
    if n.contains("HipYawPitch") {
        Limb::BothLegs
    } else if n.starts_with("Head") {
        Limb::Head
    } else if j.is_leg() {
        if n.starts_with('L') {
            Limb::LeftLeg
        } else {
            Limb::RightLeg
        }
    } else if n.starts_with('L') {
        Limb::LeftArm
    } else {
        Limb::RightArm
    }
}

/// The servos of `servos` (indices) in groups that one replay can perturb together: no two in
/// a group move a common joint of `recorded`, so each recorded joint's change in that replay is
/// one servo's doing.
fn column_groups(servos: &[Joint], recorded: &[Joint]) -> Vec<Vec<usize>> {
    let apart = |a: Joint, b: Joint| !recorded.iter().any(|&j| moves(a, j) && moves(b, j));
    let mut groups: Vec<Vec<usize>> = vec![];
    for (i, &s) in servos.iter().enumerate() {
        match groups
            .iter_mut()
            .find(|g| g.iter().all(|&k| apart(servos[k], s)))
        {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

/// Whether `servo`'s gains can move `joint`'s angle on the hung-up robot (see [`Limb`]).
pub fn moves(servo: Joint, joint: Joint) -> bool {
    let (s, j) = (limb(servo), limb(joint));
    s == j
        || (s == Limb::BothLegs && matches!(j, Limb::LeftLeg | Limb::RightLeg))
        || (j == Limb::BothLegs && matches!(s, Limb::LeftLeg | Limb::RightLeg))
}

/// The leg servos the recording does not show (not in `recorded`) that can move a joint of
/// `targets` on the hung-up robot: those of its own leg, and the HipYawPitch motor, which
/// turns both hips. Arms and head move no leg, and for a target outside the legs none is given.
pub fn unseen_leg_servos(recorded: &[Joint], targets: &[Joint]) -> Vec<Joint> {
    crate::motor::identify::leg_motors()
        .into_iter()
        .filter(|s| !recorded.contains(s) && targets.iter().any(|&t| t.is_leg() && moves(*s, t)))
        .collect()
}

/// Solves the symmetric positive definite system `a x = b` (dense, by Cholesky). None when `a`
/// is not positive definite.
fn solve_spd(a: &[Vec<f64>], b: &[f64]) -> Option<Vec<f64>> {
    let m = b.len();
    let mat = nalgebra::DMatrix::from_fn(m, m, |p, q| a[p][q]);
    let chol = mat.cholesky()?;
    let x = chol.solve(&nalgebra::DVector::from_column_slice(b));
    x.iter()
        .all(|v| v.is_finite())
        .then(|| x.iter().copied().collect())
}

/// Fits the servo gains of every joint in `joints` (recorded: each has readings in `rec`) and
/// of every servo in `unseen` (not recorded) on `robot` together, to the recorded joints'
/// training readings (the trials of `rec` not in `test_ids`), from `start` (multiples of
/// `base`'s gains per servo; 1 where not given), by Levenberg–Marquardt in ln kp and ln kd.
///
/// A recorded joint's readings carry the gains of every servo of its limb, the unseen ones
/// too: a knee's steps swing its leg about the hip above it, and how far depends on the hip's
/// stiffness. So the Jacobian is full: one replay per gain, except that servos of different
/// limbs (which the fixed torso keeps apart, see [`Limb`]) are raised by [`FD_STEP`] in the
/// same replay and each recorded joint's change is put down to its own limb's servo. Those replays run in parallel
/// on the caller's rayon pool. The step (shortened to at most [`MAX_LOG_STEP`] in any
/// coordinate, the gains kept within [`MAX_SCALE`] of the model's) is kept when its replay
/// lowers the summed training error; otherwise the damping rises tenfold, twice at most. Stops
/// when a step gains less than 0.1 %, when no damped step helps, or before `max_replays` would
/// be passed (the final replay, of the held-out trials alone, included; the training errors
/// are the last kept point's).
#[allow(clippy::too_many_arguments)]
pub fn fit_servos_on_robot(
    robot: &WorldConfig,
    base: &WorldConfig,
    rec: &Recording,
    joints: &[Joint],
    unseen: &[Joint],
    test_ids: &BTreeSet<u64>,
    start: &std::collections::BTreeMap<Joint, (f64, f64)>,
    max_replays: usize,
) -> Result<ServosFit> {
    let train_rec = trials_of(rec, test_ids, false);
    let mut joints = joints.to_vec();
    joints.sort();
    joints.dedup();
    let joints = &joints[..];
    // the fitted servos: the recorded ones first, then the unseen
    let mut servos = joints.to_vec();
    servos.extend(unseen.iter().filter(|s| !joints.contains(s)));
    servos[joints.len()..].sort();
    servos.dedup();
    let m = servos.len();
    let bound = MAX_SCALE.ln();
    let mut x: Vec<f64> = servos
        .iter()
        .flat_map(|j| {
            let (kp, kd) = start.get(j).copied().unwrap_or((1.0, 1.0));
            [kp.ln().clamp(-bound, bound), kd.ln().clamp(-bound, bound)]
        })
        .collect();
    let cfg_at = |x: &[f64]| -> WorldConfig {
        let mut c = robot.clone();
        for (i, j) in servos.iter().enumerate() {
            let mut g = base.gains_for(*j).clone();
            g.kp_nm_per_rad *= x[2 * i].exp();
            g.kd_nms_per_rad *= x[2 * i + 1].exp();
            c.servo.joints.insert(j.name().to_string(), g);
        }
        c
    };
    let res = |x: &[f64]| residuals_each(&cfg_at(x), &train_rec, joints);
    let mut r = res(&x)?;
    let mut replays = 1;
    let groups = column_groups(&servos, joints);
    let per_step = 2 * groups.len();
    let mut lambda = DAMPING;
    'outer: while replays + per_step + 2 <= max_replays {
        // per gain (kp, kd) and group one replay with the group's servos raised
        let points: Vec<(usize, &Vec<usize>)> = (0..2)
            .flat_map(|k| groups.iter().map(move |g| (k, g)))
            .collect();
        let rs: Vec<Vec<Vec<f64>>> = points
            .par_iter()
            .map(|(k, g)| {
                let mut y = x.clone();
                for &i in g.iter() {
                    y[2 * i + k] += FD_STEP;
                }
                res(&y)
            })
            .collect::<Result<_>>()?;
        replays += points.len();
        // the Jacobian's columns: coordinate 2i + k, per recorded joint the change its limb's
        // servo made (zero where the servo cannot move the joint)
        let mut col: Vec<Vec<Vec<f64>>> = vec![vec![]; 2 * m];
        for ((k, g), rk) in points.iter().zip(&rs) {
            for &i in g.iter() {
                col[2 * i + k] = joints
                    .iter()
                    .enumerate()
                    .map(|(a, &j)| {
                        if moves(servos[i], j) {
                            rk[a]
                                .iter()
                                .zip(&r[a])
                                .map(|(p, q)| (p - q) / FD_STEP)
                                .collect()
                        } else {
                            vec![0.0; r[a].len()]
                        }
                    })
                    .collect();
            }
        }
        let dot = |u: &[Vec<f64>], v: &[Vec<f64>]| -> f64 {
            u.iter()
                .zip(v)
                .map(|(a, b)| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>())
                .sum()
        };
        let dim = 2 * m;
        let mut a = vec![vec![0.0; dim]; dim];
        let mut g = vec![0.0; dim];
        for p in 0..dim {
            g[p] = dot(&col[p], &r);
            for q in p..dim {
                let v = dot(&col[p], &col[q]);
                a[p][q] = v;
                a[q][p] = v;
            }
        }
        let now: f64 = r.iter().map(|ri| sum_sq(ri)).sum();
        let scale_diag = a
            .iter()
            .enumerate()
            .map(|(p, row)| row[p])
            .fold(0.0, f64::max);
        let mut tries = 0;
        loop {
            if replays + 2 > max_replays || tries > 2 {
                break 'outer;
            }
            tries += 1;
            // Marquardt's diagonal, with a floor for a gain the readings barely see
            let damped: Vec<Vec<f64>> = (0..dim)
                .map(|p| {
                    (0..dim)
                        .map(|q| {
                            if p == q {
                                a[p][p] + lambda * a[p][p].max(1e-6 * scale_diag)
                            } else {
                                a[p][q]
                            }
                        })
                        .collect()
                })
                .collect();
            let rhs: Vec<f64> = g.iter().map(|v| -v).collect();
            let Some(d) = solve_spd(&damped, &rhs) else {
                lambda *= 10.0;
                continue;
            };
            let next: Vec<f64> = x
                .iter()
                .zip(&d)
                .map(|(xi, di)| (xi + di.clamp(-MAX_LOG_STEP, MAX_LOG_STEP)).clamp(-bound, bound))
                .collect();
            let rn = res(&next)?;
            replays += 1;
            let at: f64 = rn.iter().map(|ri| sum_sq(ri)).sum();
            if at < now {
                x = next;
                r = rn;
                lambda = (lambda * 0.3).max(1e-6);
                if at > now * (1.0 - 1e-3) {
                    break 'outer;
                }
                break;
            }
            lambda *= 10.0;
        }
    }
    // the training residuals are those of the last point kept; the held-out trials are replayed
    let fitted = cfg_at(&x);
    let held = residuals_each(&fitted, &trials_of(rec, test_ids, true), joints)?;
    let sse = r
        .iter()
        .zip(&held)
        .map(|(tr, te)| ((sum_sq(tr), tr.len()), (sum_sq(te), te.len())))
        .collect::<Vec<_>>();
    replays += 1;
    Ok(ServosFit {
        robot: fitted,
        scales: servos
            .iter()
            .enumerate()
            .map(|(i, j)| (*j, (x[2 * i].exp(), x[2 * i + 1].exp())))
            .collect(),
        sse: joints.iter().copied().zip(sse).collect(),
        replays,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::{Backlash, CoulombFriction, Gain, SensorOffset};

    /// Three 1.5 s trials of `joints` recorded on the model's hung-up robot with the servos of
    /// `scaled` at (kp, kd) times the model's gains.
    fn recorded_with_gains(scaled: &[(Joint, f64, f64)], joints: &[Joint], seed: u64) -> Recording {
        use crate::gap::synth::{record, Case};
        let base = WorldConfig::embedded();
        let mut world = base.clone();
        for &(j, kp, kd) in scaled {
            let mut g = base.gains_for(j).clone();
            g.kp_nm_per_rad *= kp;
            g.kd_nms_per_rad *= kd;
            world.servo.joints.insert(j.name().to_string(), g);
        }
        let case = Case {
            world,
            joints: joints.to_vec(),
            hidden: vec![],
            trials: 3,
            seconds: 1.5,
            seed,
            excitation: Default::default(),
        };
        record(&case).unwrap().as_written().unwrap()
    }

    #[test]
    fn a_servo_fitted_through_replays_recovers_the_gains_that_recorded_the_data() {
        use crate::gap::synth::{record, Case};
        // the knee recorded with kp × 0.8 and kd × 1.2; the fit starts from the model's gains
        let base = WorldConfig::embedded();
        let j = Joint::LKneePitch;
        let mut world = base.clone();
        let mut g = base.gains_for(j).clone();
        g.kp_nm_per_rad *= 0.8;
        g.kd_nms_per_rad *= 1.2;
        world.servo.joints.insert(j.name().to_string(), g);
        let case = Case {
            world,
            joints: vec![j],
            hidden: vec![],
            trials: 3,
            seconds: 1.5,
            seed: 11,
            excitation: Default::default(),
        };
        let rec = record(&case).unwrap().as_written().unwrap();
        let test: BTreeSet<u64> = [2].into();
        let f = fit_on_robot(&base, &base, &rec, j, &test, (1.0, 1.0), None, None)
            .unwrap()
            .unwrap();
        // the readings are the true angle to the encoder's 0.1° step, so the fit's floor is the
        // quantisation (0.029° RMS); the search stops at 1 % steps: 5 % on each gain
        assert!((f.kp_scale / 0.8 - 1.0).abs() < 0.05, "kp × {}", f.kp_scale);
        assert!((f.kd_scale / 1.2 - 1.0).abs() < 0.05, "kd × {}", f.kd_scale);
        let held_out = (f.test.0 / f.test.1 as f64).sqrt().to_degrees();
        assert!(held_out < 0.05, "held-out {held_out}°");
        assert!(f.replays <= MAX_REPLAYS + 1);
    }

    #[test]
    fn servos_fitted_together_recover_each_joints_gains_beside_neighbours_that_move_it() {
        // a hip pitch, the knee below it and the ankle pitch below that, recorded with gains of
        // their own; all three start from the model's gains. The hip swings the knee and the
        // knee the ankle, so each one's readings carry its neighbours' gains too
        let base = WorldConfig::embedded();
        let truth = [
            (Joint::LHipPitch, 0.75, 1.15),
            (Joint::LKneePitch, 1.2, 0.85),
            (Joint::LAnklePitch, 0.85, 1.2),
        ];
        let joints: Vec<Joint> = truth.iter().map(|t| t.0).collect();
        let rec = recorded_with_gains(&truth, &joints, 12);
        let test: BTreeSet<u64> = [2].into();
        let f = fit_servos_on_robot(
            &base,
            &base,
            &rec,
            &joints,
            &[],
            &test,
            &Default::default(),
            32,
        )
        .unwrap();
        // the readings are the true angles to the encoder's 0.1° step; a gain that leaves a
        // joint's angle within that step is as good as the truth to the fit, so 10 % on each
        // (the knee's kd, which the short steps barely test, is the loosest)
        for (j, kp, kd) in truth {
            let (fkp, fkd) = f.scales[&j];
            assert!(
                (fkp / kp - 1.0).abs() < 0.1,
                "{}: kp × {fkp} (true {kp})",
                j.name()
            );
            assert!(
                (fkd / kd - 1.0).abs() < 0.1,
                "{}: kd × {fkd} (true {kd})",
                j.name()
            );
            let (train, held) = f.sse[&j];
            assert!(train.1 > 0 && held.1 > 0);
            let held_out = (held.0 / held.1 as f64).sqrt().to_degrees();
            assert!(held_out < 0.05, "{}: held-out {held_out}°", j.name());
        }
        assert!(f.replays <= 32, "{} replays", f.replays);
    }

    #[test]
    fn an_unrecorded_hip_servo_fitted_from_the_knees_readings_brings_the_knee_to_the_encoder_floor()
    {
        // a left knee and the right hip pitch recorded, both at the model's gains. The
        // HipYawPitch motor, not recorded, is stiffer and less damped in the data: the hip
        // pitch's steps turn that hinge, which turns both legs, and the knee's steps swing its
        // leg about it; how far shows in the knee's own readings
        let base = WorldConfig::embedded();
        let hip = Joint::LHipYawPitch;
        let joints = vec![Joint::LKneePitch, Joint::RHipPitch];
        let rec = recorded_with_gains(&[(hip, 1.6, 0.7)], &joints, 21);
        let test: BTreeSet<u64> = [2].into();
        let unseen = unseen_leg_servos(&joints, &[Joint::LKneePitch]);
        // the knee's own leg and the HipYawPitch motor that turns both hips; not the other leg
        assert_eq!(
            unseen,
            vec![
                hip,
                Joint::LHipRoll,
                Joint::LHipPitch,
                Joint::LAnklePitch,
                Joint::LAnkleRoll
            ]
        );
        let knee_held_out = |f: &ServosFit| {
            let (_, held) = f.sse[&Joint::LKneePitch];
            (held.0 / held.1 as f64).sqrt().to_degrees()
        };
        let fit = |unseen: &[Joint]| {
            fit_servos_on_robot(
                &base,
                &base,
                &rec,
                &joints,
                unseen,
                &test,
                &Default::default(),
                48,
            )
            .unwrap()
        };
        let (none, with) = (fit(&[]), fit(&unseen));
        // the readings are the true angle to the encoder's 0.1° step (0.029° RMS); 0.045°
        // leaves room for gains the short trials barely test (0.033° here). The recorded
        // servos alone cannot stand in for the hip: the knee stays at least 1.5× further off
        // (0.080°)
        let (a, b) = (knee_held_out(&none), knee_held_out(&with));
        assert!(b < 0.045, "with the hip fitted: {b}° held out");
        assert!(a > 1.5 * b, "without: {a}°, with: {b}°");
        assert!(with.replays <= 48, "{} replays", with.replays);
        // the hip's stiffness is the one the data's leg had, within 25 %
        let (kp, _) = with.scales[&hip];
        assert!((kp / 1.6 - 1.0).abs() < 0.25, "hip kp × {kp} (true 1.6)");
    }

    #[test]
    fn servos_of_different_limbs_share_a_finite_difference_replay_and_the_hip_yaw_motor_shares_none(
    ) {
        use Joint::*;
        // recorded: a left knee and a right ankle
        let recorded = [LKneePitch, RAnklePitch];
        let servos = [
            LKneePitch,
            RAnklePitch,
            LHipYawPitch,
            LHipPitch,
            RHipPitch,
            RHipRoll,
        ];
        let groups = column_groups(&servos, &recorded);
        let mut seen: Vec<usize> = groups.iter().flatten().copied().collect();
        seen.sort();
        assert_eq!(seen, (0..servos.len()).collect::<Vec<_>>());
        for g in &groups {
            // no recorded joint is moved by two servos of one group
            for &j in &recorded {
                assert!(
                    g.iter().filter(|&&k| moves(servos[k], j)).count() <= 1,
                    "{g:?}"
                );
            }
        }
        // the HipYawPitch motor moves both legs, so it is alone; the rest pair left with right,
        // so the right leg's three servos and that motor make four replays, not six
        assert!(groups.contains(&vec![2]));
        assert_eq!(groups.len(), 4);
        assert!(moves(LHipYawPitch, RAnkleRoll) && moves(RAnkleRoll, LHipYawPitch));
        assert!(!moves(LHipPitch, RKneePitch) && !moves(LShoulderPitch, LKneePitch));
        assert!(unseen_leg_servos(&recorded, &[LShoulderPitch]).is_empty());
    }

    #[test]
    fn a_bounded_replay_gives_up_once_it_reaches_the_bound_and_otherwise_sums_as_a_full_replay() {
        use crate::gap::multibody::replay;
        use crate::gap::synth::{record, Case};
        let base = WorldConfig::embedded();
        let j = Joint::RKneePitch;
        let case = Case {
            world: base.clone(),
            joints: vec![j, Joint::RHipPitch],
            hidden: vec![],
            trials: 3,
            seconds: 0.8,
            seed: 5,
            excitation: Default::default(),
        };
        let rec = record(&case).unwrap().as_written().unwrap();
        // a robot that is not the one recorded, so that the sum is well above zero
        let mut other = base.clone();
        let mut g = base.gains_for(j).clone();
        g.kp_nm_per_rad *= 0.7;
        other.servo.joints.insert(j.name().to_string(), g);
        let test: BTreeSet<u64> = [1].into();
        let ((tr, ntr), (te, nte)) = sse_of(&other, &rec, j, &test, None).unwrap().unwrap();
        // the same sums, in the same order, from a full replay
        let (_, truth) = replay(&other, &rec).unwrap();
        let (mut a, mut b) = (0.0, 0.0);
        for t in &rec.trials {
            let acc = if test.contains(&t.id) { &mut b } else { &mut a };
            for (q, m) in truth[&(t.id, j)].iter().zip(&t.joints[&j].measured) {
                *acc += (q - m) * (q - m);
            }
        }
        assert_eq!((tr.to_bits(), te.to_bits()), (a.to_bits(), b.to_bits()));
        assert_eq!(ntr + nte, 3 * rec.trials[0].time.len());
        assert!(tr > 0.0 && te > 0.0);
        // a bound the whole reaches, or that a part already does: given up
        let total = tr + te;
        for bound in [total, 0.5 * total, 1e-12] {
            assert_eq!(sse_of(&other, &rec, j, &test, Some(bound)).unwrap(), None);
        }
        // a bound above the whole: the full sums, to the bit
        let above = total * (1.0 + 1e-12);
        assert_eq!(
            sse_of(&other, &rec, j, &test, Some(above)).unwrap(),
            Some(((tr, ntr), (te, nte)))
        );
    }

    #[test]
    fn each_single_parameter_effect_reads_and_writes_its_parameter() {
        let mut set = EffectSet {
            backlash: Some(Backlash {
                enabled: true,
                width_rad: 0.02,
                after_motor: false,
            }),
            coulomb_friction: Some(CoulombFriction {
                enabled: true,
                torque_nm: 0.0,
                threshold_rad: Some(0.01),
            }),
            sensor_offset: Some(SensorOffset {
                enabled: true,
                offset_rad: -0.03,
            }),
            gain: Some(Gain {
                enabled: true,
                k: 0.95,
            }),
            ..EffectSet::default()
        };
        for (eff, v) in [
            (Effect::Backlash, 0.03),
            (Effect::CoulombFriction, 0.012),
            (Effect::SensorOffset, 0.02),
            (Effect::Gain, 1.05),
        ] {
            assert!(judged_by_replay(eff));
            set_param(&mut set, eff, v);
            assert_eq!(param(&set, eff), Some(v));
        }
        // a stick band cannot be negative
        set_param(&mut set, Effect::Backlash, -0.01);
        assert_eq!(param(&set, Effect::Backlash), Some(0.0));
        assert!(!judged_by_replay(Effect::Delay));
        assert_eq!(param(&set, Effect::Delay), None);
    }
}
