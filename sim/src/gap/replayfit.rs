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

use super::fit::Effect;
use super::multibody::replay_trial;
use super::synth::TrueAngles as SynthTrueAngles;
use crate::config::WorldConfig;
use crate::effects::EffectSet;
use crate::error::Result;
use crate::joints::Joint;
use crate::motor::data::Recording;
use crate::world::World;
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
    let train_rec = Recording {
        trials: rec
            .trials
            .iter()
            .filter(|t| !test_ids.contains(&t.id))
            .cloned()
            .collect(),
    };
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::{Backlash, CoulombFriction, Gain, SensorOffset};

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
