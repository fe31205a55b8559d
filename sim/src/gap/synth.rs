//! Data with hidden effects, recorded from the simulated robot, for the gap workflow's demo,
//! tests and benchmark. The workflow only ever sees the CSV these produce; what was hidden is
//! returned separately so that a test can score the workflow's answer.
//!
//! The robot is hung up (as on a stand) and 4–6 leg motors step independently per trial. The base robot's servos are perturbed (kp, kd ± 25 % per joint) so
//! that the workflow never sees the simulator's own base parameters.

use super::fit::Effect;
use crate::config::WorldConfig;
use crate::effects::{
    Backlash, CoulombFriction, Delay, EffectSet, Gain, SensorOffset, VelocityLimit,
};
use crate::error::Result;
use crate::joints::{Joint, JointArray};
use crate::motor::data::{Recording, Series, Trial};
use crate::motor::identify::{leg_motors, perturbed_robot};
use crate::world::World;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// An effect switched on in the data.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HiddenEffect {
    /// Which.
    pub effect: Effect,
    /// On which joint.
    pub joint: Joint,
    /// Its parameters (catalogue names, SI).
    pub params: Vec<(&'static str, f64)>,
}

/// What the benchmark's commands excite beyond their holds and steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Excitation {
    /// Holds and steps (the independent generator adds ramps): the default profile.
    #[default]
    Steps,
    /// As `Steps`, and half the small steps are doublets: the first tick overshoots the new
    /// command by the step's own size, the next comes back to it. The command so turns back while
    /// the joint still moves, which is where gear play before the servo and dry friction part
    /// (the play's target comes back by its width, the braked joint only stops; on steps alone
    /// the two leave the same stick band). Only steps of up to [`DOUBLET_MAX_STEP_RAD`] are
    /// doubled, so that the doubled step stays inside what the NAO's slowest leg motor
    /// (11.85 rad/s, the ankle roll) can follow in one 10 ms tick: a limiter ahead of the play
    /// would otherwise swallow the turn.
    Doublets,
}

/// Share of the steps of up to [`DOUBLET_MAX_STEP_RAD`] that [`Excitation::Doublets`] doubles.
pub const DOUBLET_SHARE: f64 = 0.5;
/// Largest step that [`Excitation::Doublets`] doubles, rad.
pub const DOUBLET_MAX_STEP_RAD: f64 = 0.05;

/// Draws which steps of one joint's commands are doublets. Its own random stream, seeded from
/// the command stream's state without advancing it, so that every other draw of a data set is
/// the same under either excitation.
pub(crate) struct Doublets {
    rng: Option<ChaCha8Rng>,
}

impl Doublets {
    pub(crate) fn new(excitation: Excitation, commands: &ChaCha8Rng) -> Self {
        Doublets {
            rng: (excitation == Excitation::Doublets)
                .then(|| ChaCha8Rng::seed_from_u64(commands.clone().random::<u64>() ^ 0x646f_7562)),
        }
    }

    /// The first tick's command of a step from `from` to `to` inside `[lo, hi]`.
    pub(crate) fn first_tick(&mut self, from: f64, to: f64, lo: f64, hi: f64) -> f64 {
        let Some(rng) = self.rng.as_mut() else {
            return to;
        };
        let over = to + (to - from);
        let draw = rng.random::<f64>() < DOUBLET_SHARE;
        if draw && (to - from).abs() <= DOUBLET_MAX_STEP_RAD && (lo..=hi).contains(&over) {
            over
        } else {
            to
        }
    }
}

/// A data set to record.
#[derive(Clone, Debug)]
pub struct Case {
    /// The robot that produces the data (hidden effects applied).
    pub world: WorldConfig,
    /// Recorded joints.
    pub joints: Vec<Joint>,
    /// What is hidden in it.
    pub hidden: Vec<HiddenEffect>,
    /// Trials.
    pub trials: usize,
    /// Seconds per trial.
    pub seconds: f64,
    /// Seed of the commands.
    pub seed: u64,
    /// What the commands excite.
    pub excitation: Excitation,
}

/// The command profile: every joint steps independently — step sizes 0.02–0.4 rad
/// (log-uniform, both directions), holds of 0.2–0.5 s. Steps show dead time and rate limits, small
/// reversing steps show play and friction, the many levels show offsets and gains. With
/// [`Excitation::Doublets`], half the small steps overshoot for their first tick.
pub fn step_commands(
    world: &World,
    joints: &[Joint],
    seconds: f64,
    excitation: Excitation,
    rng: &mut ChaCha8Rng,
) -> Vec<JointArray> {
    let dt = world.config().physics.control_dt_s;
    let n = (seconds / dt).round() as usize;
    let stand = *world.stand_pose();
    let mut out = vec![stand; n];
    for &j in joints {
        let spec = world.description().spec(j);
        let a = amplitude_factor(j);
        let c = stand[j.index()];
        let (lo, hi) = (
            (spec.lower + 0.05).max(c - 0.4 * a),
            (spec.upper - 0.05).min(c + 0.4 * a),
        );
        let mut q = (c + a * rng.random_range(-0.2..0.2)).clamp(lo, hi);
        let mut doublets = Doublets::new(excitation, rng);
        let mut from = q;
        let mut k = 0;
        while k < n {
            let hold = (rng.random_range(0.2..0.5) / dt) as usize;
            let first = if k > 0 {
                doublets.first_tick(from, q, lo, hi)
            } else {
                q
            };
            for i in 0..hold {
                if k < n {
                    out[k][j.index()] = if i == 0 { first } else { q };
                    k += 1;
                }
            }
            from = q;
            let size = a * (0.02f64.ln() + rng.random::<f64>() * (0.4f64 / 0.02).ln()).exp();
            let up = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let t = q + up * size;
            q = if t > hi || t < lo {
                (q - up * size).clamp(lo, hi)
            } else {
                t
            };
        }
    }
    out
}

fn amplitude_factor(j: Joint) -> f64 {
    // roll and yaw joints swing the legs sideways into each other; keep them smaller
    if j.name().contains("Roll") || j.name().contains("Yaw") {
        0.5
    } else {
        1.0
    }
}

/// Records `case` from the simulated robot: per trial the robot is hung up, holds the trial's
/// first command for 0.6 s, then follows the commands while every recorded joint's command and
/// reading are logged at 100 Hz.
pub fn record(case: &Case) -> Result<Recording> {
    let mut world = World::new(&case.world)?;
    let mut rng = ChaCha8Rng::seed_from_u64(case.seed);
    let mut rec = Recording::default();
    for id in 0..case.trials {
        world.reset(case.seed.wrapping_add(id as u64));
        let cmds = step_commands(
            &world,
            &case.joints,
            case.seconds,
            case.excitation,
            &mut rng,
        );
        let (tr, _) = hung_trial(&mut world, id as u64, cmds, &case.joints)?;
        rec.trials.push(tr);
    }
    Ok(rec)
}

/// True joint angles of a trial, by joint.
pub type TrueAngles = std::collections::BTreeMap<Joint, Vec<f64>>;

/// One trial on the hung-up robot (the caller resets the world): the two HipYawPitch hinges get
/// one command (one motor drives both), the first command is held for 0.6 s, then the commands
/// are followed while `joints`' commands, readings and true angles are logged at 100 Hz.
pub fn hung_trial(
    world: &mut World,
    id: u64,
    cmds: Vec<JointArray>,
    joints: &[Joint],
) -> Result<(Trial, TrueAngles)> {
    let done = hung_trial_while(world, id, cmds, joints, |_| true)?;
    Ok(done.expect("never stopped early"))
}

/// [`hung_trial`], asking `go_on` after each logged tick (given the true angles so far, by
/// joint) whether to carry on: None when it said no.
pub fn hung_trial_while(
    world: &mut World,
    id: u64,
    mut cmds: Vec<JointArray>,
    joints: &[Joint],
    mut go_on: impl FnMut(&TrueAngles) -> bool,
) -> Result<Option<(Trial, TrueAngles)>> {
    world.set_suspended(true);
    let dt = world.config().physics.control_dt_s;
    let (l, r) = (Joint::LHipYawPitch.index(), Joint::RHipYawPitch.index());
    let right_only =
        joints.contains(&Joint::RHipYawPitch) && !joints.contains(&Joint::LHipYawPitch);
    for c in &mut cmds {
        if right_only {
            c[l] = c[r];
        } else {
            c[r] = c[l];
        }
    }
    let mut tr = Trial {
        id,
        ..Default::default()
    };
    let mut truth = TrueAngles::new();
    let Some(first) = cmds.first().copied() else {
        return Ok(Some((tr, truth)));
    };
    for _ in 0..60 {
        world.control_step(&first)?;
    }
    for j in joints {
        tr.joints.insert(*j, Series::default());
    }
    for (k, c) in cmds.iter().enumerate() {
        tr.time.push(k as f64 * dt);
        let q = world.true_joint_angles();
        for j in joints {
            let s = tr.joints.get_mut(j).expect("inserted");
            s.command.push(c[j.index()]);
            s.measured.push(world.sensors().joint_angles[j.index()]);
            truth.entry(*j).or_default().push(q[j.index()]);
        }
        if !go_on(&truth) {
            return Ok(None);
        }
        world.control_step(c)?;
    }
    Ok(Some((tr, truth)))
}

/// Switches `h` on in a world config (on top of the joint's own effects).
pub fn apply(cfg: &mut WorldConfig, h: &HiddenEffect) {
    let p = |k: &str| h.params.iter().find(|x| x.0 == k).map_or(0.0, |x| x.1);
    let mut only = EffectSet::default();
    match h.effect {
        Effect::Delay => {
            only.delay = Some(Delay {
                enabled: true,
                delay_s: p("delay_s"),
                sensor_s: 0.0,
            })
        }
        Effect::VelocityLimit => {
            only.velocity_limit = Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: p("v_pos_rad_s"),
                v_neg_rad_s: p("v_neg_rad_s"),
                in_servo: false,
            })
        }
        Effect::Backlash => {
            only.backlash = Some(Backlash {
                enabled: true,
                width_rad: p("width_rad"),
                after_motor: false,
            })
        }
        Effect::CoulombFriction => {
            only.coulomb_friction = Some(CoulombFriction {
                enabled: true,
                torque_nm: 0.0,
                threshold_rad: Some(p("threshold_rad")),
            })
        }
        Effect::SensorOffset => {
            only.sensor_offset = Some(SensorOffset {
                enabled: true,
                offset_rad: p("offset_rad"),
            })
        }
        Effect::Gain => {
            only.gain = Some(Gain {
                enabled: true,
                k: p("k"),
            })
        }
    }
    let mut joints = vec![h.joint];
    // the two HipYawPitch joints are one motor: an effect of it (not of its sensor) acts on both
    if matches!(h.joint, Joint::LHipYawPitch | Joint::RHipYawPitch)
        && h.effect != Effect::SensorOffset
    {
        joints.push(h.joint.mirror());
    }
    for j in joints {
        let entry = cfg
            .actuator
            .joints
            .get(j.name())
            .cloned()
            .unwrap_or_default();
        cfg.actuator
            .joints
            .insert(j.name().to_string(), entry.merged_with(&only));
    }
}

/// A seeded hidden effect of kind `effect` on `joint` of robot `cfg`: dead time 40–60 ms (the
/// robot's is 30 ms), one direction limited to 1–2.5 rad/s, play 0.015–0.04 rad, friction
/// threshold 0.01–0.025 rad, offset ±0.015–0.04 rad, gain 1 ± 0.04–0.1.
pub fn hidden_effect(
    cfg: &WorldConfig,
    effect: Effect,
    joint: Joint,
    rng: &mut ChaCha8Rng,
) -> HiddenEffect {
    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
    let params = match effect {
        Effect::Delay => {
            let base = cfg.effects_for(joint).delay.map_or(0.0, |d| d.delay_s);
            vec![("delay_s", base + 0.01 * rng.random_range(1..=3) as f64)]
        }
        Effect::VelocityLimit => {
            let v = cfg
                .effects_for(joint)
                .velocity_limit
                .map_or(10.0, |v| v.v_pos_rad_s.min(v.v_neg_rad_s));
            let slow = rng.random_range(1.0..2.5);
            if sign > 0.0 {
                vec![("v_pos_rad_s", slow), ("v_neg_rad_s", v)]
            } else {
                vec![("v_pos_rad_s", v), ("v_neg_rad_s", slow)]
            }
        }
        Effect::Backlash => vec![("width_rad", rng.random_range(0.015..0.04))],
        Effect::CoulombFriction => vec![("threshold_rad", rng.random_range(0.01..0.025))],
        Effect::SensorOffset => vec![("offset_rad", sign * rng.random_range(0.015..0.04))],
        Effect::Gain => vec![("k", 1.0 + sign * rng.random_range(0.04..0.1))],
    };
    HiddenEffect {
        effect,
        joint,
        params,
    }
}

/// The kind of a data set's `i`-th hidden effect: `first`, then a random other kind.
pub(crate) fn nth_effect_kind(i: usize, first: Effect, rng: &mut ChaCha8Rng) -> Effect {
    if i == 0 {
        return first;
    }
    loop {
        let k = Effect::ALL[rng.random_range(0..Effect::ALL.len())];
        if k != first {
            return k;
        }
    }
}

/// Data set number `index` of the hidden-effect benchmark: a perturbed robot, 4–6 seeded leg
/// motors, `effects` hidden effects (the first one of kind `first`, a second one of a random
/// kind on another joint), 11 trials of 3 s.
pub fn hidden_case(base: &WorldConfig, seed: u64, effects: usize, first: Effect) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6761_7073);
    let mut world = perturbed_robot(base, 0.25, rng.random());
    // HipYawPitch is left out as a hidden-effect site: the simulator's coupled pair (one motor,
    // two hinges, both legs swinging) does not follow a PT2 even without effects (calibrated
    // residual 0.9–1.9° against 0.04–0.5° for the other motors), see the README
    let mut pool: Vec<Joint> = leg_motors()
        .into_iter()
        .filter(|j| *j != Joint::LHipYawPitch)
        .collect();
    pool.shuffle(&mut rng);
    let n = rng.random_range(4..=6);
    let mut joints: Vec<Joint> = pool[..n].to_vec();
    joints.sort();
    let mut hidden = vec![];
    for i in 0..effects.min(joints.len()) {
        let kind = nth_effect_kind(i, first, &mut rng);
        let h = hidden_effect(&world, kind, joints[i], &mut rng);
        apply(&mut world, &h);
        hidden.push(h);
    }
    // the hidden joints are the first ones drawn; the recorded order is sorted anyway
    Case {
        world,
        joints,
        hidden,
        trials: 11,
        seconds: 3.0,
        seed,
        excitation: Excitation::Steps,
    }
}

/// The demo's motors: the six of the left leg.
pub const DEMO_JOINTS: [Joint; 6] = Joint::LEFT_LEG;

/// The paper's story: the paper's step experiment on the robot with its 30 ms dead time — each
/// demo motor steps by 0.05–0.3 rad from rest, 11 times, recorded 0.15 s either side.
pub fn demo_recording(base: &WorldConfig, seed: u64) -> Result<Recording> {
    crate::motor::identify::simulate_delay_experiment(base, &DEMO_JOINTS, 11, seed)
}

/// Checks that `doublets` is `steps` with some steps doubled for their first tick, as
/// [`Excitation::Doublets`] documents it; returns (steps doubled, steps small enough to be).
#[cfg(test)]
pub(crate) fn doubled_steps(steps: &[f64], doublets: &[f64]) -> (usize, usize) {
    assert_eq!(steps.len(), doublets.len());
    let (mut doubled, mut small) = (0, 0);
    for k in 1..steps.len() {
        let (from, to) = (steps[k - 1], steps[k]);
        let small_step = to != from && (to - from).abs() <= DOUBLET_MAX_STEP_RAD;
        small += usize::from(small_step);
        if doublets[k] == to {
            continue;
        }
        assert!(
            small_step,
            "tick {k}: {from} → {to} changed to {}",
            doublets[k]
        );
        assert_eq!(
            doublets[k],
            to + (to - from),
            "tick {k}: not twice the step"
        );
        assert_eq!(
            doublets.get(k + 1),
            steps.get(k + 1),
            "tick {k}: more than one tick"
        );
        assert_eq!(
            steps.get(k + 1),
            Some(&to),
            "tick {k}: the step held for one tick only"
        );
        doubled += 1;
    }
    (doubled, small)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doublets_double_about_half_the_small_steps_for_one_tick_and_change_nothing_else() {
        let world = World::new(&WorldConfig::embedded()).unwrap();
        let joints = [Joint::LHipRoll, Joint::LKneePitch, Joint::RAnkleRoll];
        let rng = ChaCha8Rng::seed_from_u64(3);
        let (mut ra, mut rb) = (rng.clone(), rng);
        let a = step_commands(&world, &joints, 60.0, Excitation::Steps, &mut ra);
        let b = step_commands(&world, &joints, 60.0, Excitation::Doublets, &mut rb);
        // the command stream is not advanced by the doublets' own draws
        assert_eq!(ra.random::<u64>(), rb.random::<u64>());
        let (mut doubled, mut small) = (0, 0);
        for j in joints {
            let col = |c: &[JointArray]| c.iter().map(|q| q[j.index()]).collect::<Vec<_>>();
            let (d, s) = doubled_steps(&col(&a), &col(&b));
            doubled += d;
            small += s;
        }
        // a share of 0.5, less the doubled steps that would leave the joint's range; over
        // this many steps a fair draw falls outside 30–70 % with a chance far below 1e-4
        assert!(small >= 60, "{small} small steps");
        let share = doubled as f64 / small as f64;
        assert!((0.3..=0.7).contains(&share), "{doubled} of {small} doubled");
    }
}
