//! The model's multibody term. A joint model is one lag per joint; the simulated robot is a
//! multibody leg: a step of the hip swings the knee, the leg's weight sags each servo by an amount
//! that depends on the whole pose, and a joint's inertia changes with the others' angles. On a
//! hung-up leg this leaves 0.1–0.5° that no per-joint effect explains, which hides small effects
//! and caps how far a found one can shrink the gap.
//!
//! The term is part of the model under test, calibrated like T and D and never a finding:
//! 1. Replay the recording's commands on the model's simulated robot, hung up (joints that are not
//!    recorded hold the stand pose), and calibrate the joint models on its readings.
//! 2. Scale each recorded servo's gains so that its lag matches the data's: with T ∝ √(I/kp) and
//!    D ∝ kd/√(kp·I), kp ← kp·(T_sim/T_data)² and kd ← kd·(D_data/D_sim)·(T_sim/T_data).
//! 3. Replay again with those gains and calibrate again. Per joint, the term is what the
//!    simulated joint does beyond its own calibrated lag: true angle − lag prediction (the
//!    prediction's reading offset, when the replayed robot has one, taken out).
//! 4. Each joint model weighs the term by its own α ∈ [0, 1.5] (`JointModel::term_weight`), which
//!    every fit on the training trials sets with the model's other parameters (least squares in
//!    closed form). A candidate effect and the term are so fitted together: an effect that the
//!    term imitated before (a gain against a sag) takes its own share back. Data that are not from
//!    a multibody leg (another generator) give α ≈ 0.
//!
//! The term depends only on the commands, so it is computed for held-out trials the same way.

use super::fit::{calibrate_lag, Segment};
use super::joints::JointData;
use super::model::ModelFile;
use super::synth::{hung_trial_while, TrueAngles as SynthTrueAngles};
use crate::config::WorldConfig;
use crate::error::Result;
use crate::joints::Joint;
use crate::motor::chain::JointModel;
use crate::motor::data::{Recording, Trial};
use crate::motor::model::Discretisation;
use crate::world::World;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Largest change of a servo gain the matching may make (either way).
const GAIN_SCALE_RANGE: (f64, f64) = (0.2, 5.0);

/// Whether a servo gain's scale sits at the end of the range the matching (and the limb's fit
/// on the final robot, which keeps the same factor of 5 either way) allows: the readings did
/// not pin it down, the range did.
pub fn at_scale_bound(scale: f64) -> bool {
    let (lo, hi) = GAIN_SCALE_RANGE;
    !scale.is_finite() || scale <= lo * (1.0 + 1e-9) || scale >= hi * (1.0 - 1e-9)
}

/// What the term's calibration set for one joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultibodyJoint {
    /// The simulated servo's stiffness, as a multiple of the model's.
    pub kp_scale: f64,
    /// Its damping, likewise.
    pub kd_scale: f64,
    /// Weight of the term in the calibrated joint model.
    pub alpha: f64,
    /// … and in the final one.
    pub alpha_final: f64,
    /// RMS of the term weighted by `alpha` over the training trials, deg.
    pub rms_deg: f64,
}

/// Sets each joint's weights in `rep` from its calibrated and final models.
pub fn set_weights(
    rep: &mut BTreeMap<String, MultibodyJoint>,
    data: &[JointData],
    calibrated: &[JointModel],
    finals: &[JointModel],
) {
    for ((d, c), f) in data.iter().zip(calibrated).zip(finals) {
        if let Some(r) = rep.get_mut(d.joint.name()) {
            let (mut s, mut n) = (0.0, 0usize);
            for seg in &d.train {
                s += seg.multibody.iter().skip(1).map(|v| v * v).sum::<f64>();
                n += seg.multibody.len().saturating_sub(1);
            }
            r.alpha = c.term_weight;
            r.alpha_final = f.term_weight;
            r.rms_deg = if n > 0 {
                c.term_weight * (s / n as f64).sqrt().to_degrees()
            } else {
                0.0
            };
        }
    }
}

/// True joint angles of a replay, by (trial, joint).
type TrueAngles = BTreeMap<(u64, Joint), Vec<f64>>;

/// Replays `rec`'s commands on the hung-up robot of `cfg` as the recordings of
/// `gap::synth` are made (joints the recording lacks hold the stand pose; its held joints are
/// commanded but not read). Returns the readings
/// (as a recording with the same trials and joints) and the true angles.
///
/// The trials run in parallel on the caller's rayon pool, on a world built for each batch of
/// trials rayon hands a thread (a few per replay, 5 ms each against about a second per trial): a
/// trial starts from [`World::reset`], which restores the whole physical state, so it comes out
/// the same to the bit whichever world and thread ran it, and in whatever order.
pub fn replay(cfg: &WorldConfig, rec: &Recording) -> Result<(Recording, TrueAngles)> {
    let done: Vec<(Trial, SynthTrueAngles)> = rec
        .trials
        .par_iter()
        .map_init(
            || None,
            |world: &mut Option<World>, tr| {
                let w = match world {
                    Some(w) => w,
                    None => world.insert(World::new(cfg)?),
                };
                Ok(replay_trial(w, tr, |_| true)?.expect("never stopped early"))
            },
        )
        .collect::<Result<_>>()?;
    let mut out = Recording::default();
    let mut truth = TrueAngles::new();
    for (tr, (t, q)) in rec.trials.iter().zip(done) {
        truth.extend(q.into_iter().map(|(j, v)| ((tr.id, j), v)));
        out.trials.push(t);
    }
    Ok((out, truth))
}

/// Replays one trial of a recording on `world` (reset to the trial's id first), as [`replay`]
/// does for each in turn: its readings and the true angles of its joints. `go_on` is asked
/// after each tick, as by [`hung_trial_while`]; None when it stopped the replay.
pub fn replay_trial(
    world: &mut World,
    tr: &Trial,
    go_on: impl FnMut(&SynthTrueAngles) -> bool,
) -> Result<Option<(Trial, SynthTrueAngles)>> {
    world.reset(tr.id);
    let stand = *world.stand_pose();
    let mut cmds = vec![stand; tr.time.len()];
    let played = tr
        .joints
        .iter()
        .map(|(j, s)| (j, &s.command))
        .chain(&tr.held);
    for (j, command) in played {
        for (c, v) in cmds.iter_mut().zip(command) {
            c[j.index()] = *v;
        }
    }
    let joints: Vec<Joint> = tr.joints.keys().copied().collect();
    hung_trial_while(world, tr.id, cmds, &joints, go_on)
}

/// Calibrates T, D, V_max of each joint model on `data` (dead times as given).
pub fn calibrate(data: &[JointData], start: &[JointModel], seed: u64) -> Vec<JointModel> {
    let disc = Discretisation::default();
    data.par_iter()
        .zip(start)
        .map(|(d, m)| {
            calibrate_lag(
                m,
                &disc,
                &d.train,
                seed ^ ((d.joint.index() as u64) << 40) ^ 0x6D62,
            )
            .0
        })
        .collect()
}

/// Computes the multibody term for `data` (split from `rec`), whose joint models were calibrated
/// to `calibrated`. Returns the data with the term set on every segment and the servo matching
/// (recalibrating the joint models with the term, and [`set_weights`], are the caller's). The
/// joints in `fixed` keep the gain multiples given there instead of being matched. Runs on the
/// caller's rayon pool.
pub fn apply(
    rec: &Recording,
    model: &ModelFile,
    data: &[JointData],
    calibrated: &[JointModel],
    heldout_every: usize,
    seed: u64,
    fixed: &BTreeMap<Joint, (f64, f64)>,
) -> Result<(Vec<JointData>, BTreeMap<String, MultibodyJoint>)> {
    let disc = Discretisation::default();
    let base = model.apply_to_world(&WorldConfig::embedded());
    // 1. the model's robot as it is
    let (r0, _) = replay(&base, rec)?;
    let d0 = super::joints::split(&r0, heldout_every)?;
    // calibrated from the data's calibration, so that both share its dead time (a lag trades
    // against a dead time; lags fitted at different dead times do not compare)
    let c0 = calibrate(&d0, calibrated, seed);
    // 2. its servos matched to the data's lags
    let mut cfg = base.clone();
    let mut scales = BTreeMap::new();
    for ((d, m_sim), m_data) in d0.iter().zip(&c0).zip(calibrated) {
        let r = m_sim.motor.t_s / m_data.motor.t_s;
        let (kp_s, kd_s) = match fixed.get(&d.joint) {
            // gains fitted through replays (`gap::replayfit`) stand as they are
            Some(&g) => g,
            None => (
                (r * r).clamp(GAIN_SCALE_RANGE.0, GAIN_SCALE_RANGE.1),
                (m_data.motor.d / m_sim.motor.d * r).clamp(GAIN_SCALE_RANGE.0, GAIN_SCALE_RANGE.1),
            ),
        };
        let mut g = base.gains_for(d.joint).clone();
        g.kp_nm_per_rad *= kp_s;
        g.kd_nms_per_rad *= kd_s;
        cfg.servo.joints.insert(d.joint.name().to_string(), g);
        scales.insert(d.joint, (kp_s, kd_s));
    }
    // 3. replayed with them: what each joint does beyond its own lag
    let (r1, truth) = replay(&cfg, rec)?;
    let d1 = super::joints::split(&r1, heldout_every)?;
    let c1 = calibrate(&d1, calibrated, seed);
    let term = |i: usize, seg: &Segment| -> Vec<f64> {
        let j = data[i].joint;
        let sim = d1[i]
            .train
            .iter()
            .chain(&d1[i].test)
            .find(|s| s.trial == seg.trial);
        match (sim, truth.get(&(seg.trial, j))) {
            (Some(s), Some(q)) => {
                // the lag predicts readings; a reading offset of the replayed robot (a found
                // one, or a candidate's) is no motion, and the term is set against true angles
                let off = c1[i].effects.offset_rad();
                let p = c1[i].predict(&disc, &s.command, s.measured[0]);
                q.iter().zip(&p).map(|(q, p)| q - (p - off)).collect()
            }
            _ => vec![0.0; seg.measured.len()],
        }
    };
    // 4. the term on every segment; each joint model weighs it (fitted with the model)
    let mut out = Vec::with_capacity(data.len());
    let mut report = BTreeMap::new();
    for (i, d) in data.iter().enumerate() {
        let with = |s: &Segment| Segment {
            multibody: term(i, s),
            ..s.clone()
        };
        out.push(JointData {
            joint: d.joint,
            train: d.train.iter().map(with).collect(),
            test: d.test.iter().map(with).collect(),
        });
        let (kp_scale, kd_scale) = scales.get(&d.joint).copied().unwrap_or((1.0, 1.0));
        report.insert(
            d.joint.name().to_string(),
            MultibodyJoint {
                kp_scale,
                kd_scale,
                alpha: 0.0,
                alpha_final: 0.0,
                rms_deg: 0.0,
            },
        );
    }
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gap::synth::{record, Case};

    #[test]
    fn replaying_a_recording_of_the_simulated_robot_gives_back_its_readings() {
        // the replay protocol is the recording's (hung up, 0.6 s on the first command, then the
        // commands): the same robot must read the same, to the encoder's 0.1° step (one step
        // allowed where a reading sits on a quantisation edge)
        let world = WorldConfig::embedded();
        let case = Case {
            world: world.clone(),
            joints: vec![Joint::LKneePitch, Joint::RHipRoll],
            hidden: vec![],
            trials: 2,
            seconds: 0.6,
            seed: 7,
            excitation: Default::default(),
        };
        let rec = record(&case).unwrap();
        let (back, truth) = replay(&world, &rec).unwrap();
        assert_eq!(back.trials.len(), 2);
        let step = 0.1f64.to_radians();
        for (a, b) in rec.trials.iter().zip(&back.trials) {
            assert_eq!(a.id, b.id);
            for (j, s) in &a.joints {
                let r = &b.joints[j];
                assert_eq!(s.command, r.command);
                let worst = s
                    .measured
                    .iter()
                    .zip(&r.measured)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                assert!(worst <= step * 1.01, "{} trial {}: {worst}", j.name(), a.id);
                let q = &truth[&(a.id, *j)];
                assert_eq!(q.len(), s.measured.len());
                // true angles and readings differ by the quantisation only
                for (q, m) in q.iter().zip(&r.measured) {
                    assert!((q - m).abs() <= 0.5 * step + 1e-9);
                }
            }
        }
    }
}
