//! A second source of joint data for the gap workflow, sharing no code with the simulator: no
//! Rapier world, no servo of `crate::world`, no effect of `crate::effects`, no chain model of
//! `crate::motor::chain`. It stands for "another generator" of the issue: data in the recorded
//! format from a robot whose structure and base parameters the workflow has never seen.
//!
//! The plant of each joint is a cascade servo, the usual structure of a geared hobby or
//! industrial servo rather than the simulator's PD torque on a link:
//! - a position loop closes on the motor-side angle θ and asks for a velocity
//!   v_ref = clamp(K_p (u(t − τ) − θ), −V₋, V₊);
//! - a velocity loop follows it with a first-order lag τ_v, so that θ̈ = (v_ref − θ̇)/τ_v plus a
//!   load term −G sin(θ + φ) (a hanging link's weight: a sag of up to 0.05–0.15° at standstill)
//!   minus dry friction;
//! - the closed loop is second order with T² = τ_v/K_p and 2DT = 1/K_p; each joint draws its own
//!   T (8–18 ms), D (0.6–1.2) and V (6–12 rad/s), and the robot's transport delay τ is 25 ms.
//!   A log shows it as 35 ms: the catalogue's `delay_s` counts from the tick a command is sent to
//!   the first tick whose reading can differ (sim/src/effects.rs), one tick more than τ. The
//!   default model says 30 ms;
//! - the link follows θ directly, or through gear play (the link stays put inside the play);
//! - the sensor reads the link at every 10 ms tick with a 12-bit encoder (0.088°) and white noise
//!   of 0.02°.
//!
//! Integrated by semi-implicit Euler at 0.5 ms. The commands mix steps (0.02–0.3 rad) and ramps
//! (0.5–3 rad/s) with holds of 0.2–0.5 s, unlike the simulator benchmark's pure steps. With
//! `Excitation::Doublets` (as in the simulator benchmark), half the steps of up to 0.05 rad
//! overshoot by their own size for their first tick.
//!
//! Hidden effects, in this plant's own terms:
//! - `delay`: the joint's transport delay 10–30 ms longer than the robot's;
//! - `velocity_limit`: one direction of v_ref clamped at 1–2.5 rad/s;
//! - `backlash`: play of 0.015–0.04 rad between motor and link;
//! - `coulomb_friction`: a dry-friction deceleration F with stiction, F = threshold·K_p/τ_v, so
//!   that the loop overcomes it once its position error exceeds `threshold_rad` (0.01–0.025 rad),
//!   the catalogue's parametrisation;
//! - `sensor_offset`: ±0.015–0.04 rad added to the reading;
//! - `gain`: the position loop's reference scaled by k = 1 ± 0.04–0.1 (about the joint's zero).

use super::fit::Effect;
use super::synth::{nth_effect_kind, Doublets, Excitation, HiddenEffect};
use crate::joints::Joint;
use crate::motor::data::{Recording, Series, Trial};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

/// Control tick of the recording, s.
const TICK_S: f64 = 0.01;
/// Integration substeps per tick.
const SUBSTEPS: usize = 20;
/// The robot's dead time, s.
pub const ROBOT_DEAD_TIME_S: f64 = 0.025;
/// Encoder resolution, rad (12 bits per turn).
const ENCODER_RAD: f64 = std::f64::consts::TAU / 4096.0;
/// Reading noise, rad (0.02°).
const NOISE_RAD: f64 = 0.02 * std::f64::consts::PI / 180.0;

/// One joint's plant.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plant {
    /// Which joint.
    pub joint: Joint,
    /// Closed-loop time constant T, s.
    pub t_s: f64,
    /// Closed-loop damping D.
    pub d: f64,
    /// Velocity-loop reference limit, positive direction, rad/s.
    pub v_pos: f64,
    /// Velocity-loop reference limit, negative direction, rad/s.
    pub v_neg: f64,
    /// Dead time, s.
    pub dead_s: f64,
    /// Largest standstill sag from the load, rad.
    pub sag_rad: f64,
    /// Phase of the load term, rad.
    pub sag_phase: f64,
    /// Gear play, rad (0 = none).
    pub play_rad: f64,
    /// Dry-friction band as a position error, rad (0 = none).
    pub friction_rad: f64,
    /// Reading offset, rad.
    pub offset_rad: f64,
    /// Reference scale.
    pub gain: f64,
}

/// A data set of the independent generator.
#[derive(Clone, Debug, Serialize)]
pub struct IndependentCase {
    /// The recorded joints' plants, hidden effects included.
    pub plants: Vec<Plant>,
    /// What is hidden.
    pub hidden: Vec<HiddenEffect>,
    /// Trials.
    pub trials: usize,
    /// Seconds per trial.
    pub seconds: f64,
    /// Seed of commands and noise.
    pub seed: u64,
    /// What the commands excite.
    pub excitation: Excitation,
}

/// The joint's command centre and half-range, rad (a hung-up NAO's legs).
fn range(j: Joint) -> (f64, f64) {
    let n = j.name();
    if n.contains("Roll") {
        (0.0, 0.15)
    } else if n.contains("Knee") {
        (0.8, 0.3)
    } else if n.contains("Pitch") {
        (-0.4, 0.3)
    } else {
        (0.0, 0.1)
    }
}

/// Data set `seed`: 4–6 leg joints (HipYawPitch excepted), each with its own plant, and
/// `effects` hidden effects on the first joints drawn — the first of kind `first`, a second of
/// another kind.
pub fn independent_case(seed: u64, effects: usize, first: Effect) -> IndependentCase {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0069_6e64_6570);
    let mut pool: Vec<Joint> = Joint::LEGS
        .iter()
        .copied()
        .filter(|j| !matches!(j, Joint::LHipYawPitch | Joint::RHipYawPitch))
        .collect();
    pool.shuffle(&mut rng);
    let n = rng.random_range(4..=6);
    let chosen: Vec<Joint> = pool[..n].to_vec();
    let mut plants: Vec<Plant> = chosen
        .iter()
        .map(|&joint| {
            let v = rng.random_range(6.0..12.0);
            Plant {
                joint,
                t_s: rng.random_range(0.008..0.018),
                d: rng.random_range(0.6..1.2),
                v_pos: v,
                v_neg: v,
                dead_s: ROBOT_DEAD_TIME_S,
                sag_rad: rng.random_range(0.05..0.15f64).to_radians(),
                sag_phase: rng.random_range(0.0..std::f64::consts::TAU),
                play_rad: 0.0,
                friction_rad: 0.0,
                offset_rad: 0.0,
                gain: 1.0,
            }
        })
        .collect();
    let mut hidden = vec![];
    for (i, plant) in plants.iter_mut().enumerate().take(effects.min(n)) {
        let kind = nth_effect_kind(i, first, &mut rng);
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let params = match kind {
            Effect::Delay => {
                plant.dead_s += 0.01 * rng.random_range(1..=3) as f64;
                // in the catalogue's terms: the dead time a log shows (sim/src/effects.rs)
                vec![("delay_s", plant.dead_s + TICK_S)]
            }
            Effect::VelocityLimit => {
                let slow = rng.random_range(1.0..2.5);
                if sign > 0.0 {
                    plant.v_pos = slow;
                } else {
                    plant.v_neg = slow;
                }
                vec![("v_pos_rad_s", plant.v_pos), ("v_neg_rad_s", plant.v_neg)]
            }
            Effect::Backlash => {
                plant.play_rad = rng.random_range(0.015..0.04);
                vec![("width_rad", plant.play_rad)]
            }
            Effect::CoulombFriction => {
                plant.friction_rad = rng.random_range(0.01..0.025);
                vec![("threshold_rad", plant.friction_rad)]
            }
            Effect::SensorOffset => {
                plant.offset_rad = sign * rng.random_range(0.015..0.04);
                vec![("offset_rad", plant.offset_rad)]
            }
            Effect::Gain => {
                plant.gain = 1.0 + sign * rng.random_range(0.04..0.1);
                vec![("k", plant.gain)]
            }
        };
        hidden.push(HiddenEffect {
            effect: kind,
            joint: plant.joint,
            params,
        });
    }
    plants.sort_by_key(|p| p.joint);
    IndependentCase {
        plants,
        hidden,
        trials: 11,
        seconds: 3.0,
        seed,
        excitation: Excitation::Steps,
    }
}

/// One joint's command sequence for a trial: holds, steps and ramps inside the joint's range
/// (with [`Excitation::Doublets`], half the small steps overshoot for their first tick).
fn commands(j: Joint, ticks: usize, excitation: Excitation, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let (c, half) = range(j);
    let (lo, hi) = (c - half, c + half);
    let mut q = c + rng.random_range(-0.5..0.5) * half;
    let mut out = Vec::with_capacity(ticks);
    let mut doublets = Doublets::new(excitation, rng);
    // the step that led to the coming hold, if the last move was one
    let mut step: Option<f64> = None;
    while out.len() < ticks {
        let hold = (rng.random_range(0.2..0.5) / TICK_S) as usize;
        let first = step.map_or(q, |from| doublets.first_tick(from, q, lo, hi));
        for i in 0..hold {
            out.push(if i == 0 { first } else { q });
        }
        step = None;
        let size = (0.02f64.ln() + rng.random::<f64>() * (0.3f64 / 0.02).ln()).exp();
        let size = size * half / 0.3;
        let dir = if rng.random::<bool>() { 1.0 } else { -1.0 };
        // a move that would leave the range goes the other way
        let target = if (lo..=hi).contains(&(q + dir * size)) {
            q + dir * size
        } else {
            (q - dir * size).clamp(lo, hi)
        };
        if rng.random::<f64>() < 0.6 {
            step = Some(q);
            q = target;
        } else {
            let speed = rng.random_range(0.5..3.0);
            let n = ((target - q).abs() / (speed * TICK_S)).ceil().max(1.0) as usize;
            let start = q;
            for k in 1..=n {
                out.push(start + (target - start) * k as f64 / n as f64);
            }
            q = target;
        }
    }
    out.truncate(ticks);
    out
}

/// State of one joint's plant.
struct State {
    theta: f64,
    omega: f64,
    link: f64,
}

impl Plant {
    fn kp(&self) -> f64 {
        1.0 / (2.0 * self.d * self.t_s)
    }
    fn tau_v(&self) -> f64 {
        self.t_s / (2.0 * self.d)
    }

    /// At rest on reference `r` (the load's sag and play left to settle by the caller).
    fn rest(&self, r: f64) -> State {
        State {
            theta: self.gain * r,
            omega: 0.0,
            link: self.gain * r,
        }
    }

    /// One substep of `h` seconds towards the (already delayed) command `u`.
    fn substep(&self, s: &mut State, u: f64, h: f64) {
        let (kp, tv) = (self.kp(), self.tau_v());
        let v_ref = (kp * (self.gain * u - s.theta)).clamp(-self.v_neg, self.v_pos);
        let load = -self.sag_rad * kp / tv * (s.theta + self.sag_phase).sin();
        let drive = (v_ref - s.omega) / tv + load;
        let f = self.friction_rad * kp / tv;
        if f > 0.0 && s.omega == 0.0 && (v_ref / tv + load).abs() <= f {
            // stuck: the loop's pull does not beat the friction
        } else {
            let sign = if s.omega != 0.0 {
                s.omega.signum()
            } else {
                (v_ref / tv + load).signum()
            };
            let new = s.omega + h * (drive - f * sign);
            // friction stops a joint; it never reverses it
            s.omega = if f > 0.0 && new * sign < 0.0 {
                0.0
            } else {
                new
            };
        }
        s.theta += h * s.omega;
        let half = 0.5 * self.play_rad;
        if s.theta - s.link > half {
            s.link = s.theta - half;
        } else if s.link - s.theta > half {
            s.link = s.theta + half;
        }
    }

    fn reading(&self, s: &State, noise: f64) -> f64 {
        ((s.link + self.offset_rad + noise) / ENCODER_RAD).round() * ENCODER_RAD
    }
}

/// Records `case`: per trial each joint rests 0.6 s on its first command, then follows its own
/// commands; command and reading are logged at every 10 ms tick (the reading taken as the tick's
/// command is sent), in the recorded-data format.
pub fn record_independent(case: &IndependentCase) -> Recording {
    let mut rng = ChaCha8Rng::seed_from_u64(case.seed);
    let noise = Normal::new(0.0, NOISE_RAD).expect("valid normal");
    let ticks = (case.seconds / TICK_S).round() as usize;
    let h = TICK_S / SUBSTEPS as f64;
    let settle = (0.6 / TICK_S) as usize;
    let mut rec = Recording::default();
    for id in 0..case.trials {
        let mut tr = Trial {
            id: id as u64,
            time: (0..ticks).map(|k| k as f64 * TICK_S).collect(),
            ..Default::default()
        };
        for p in &case.plants {
            let cmd = commands(p.joint, ticks, case.excitation, &mut rng);
            let mut s = p.rest(cmd[0]);
            // the delayed command at time t after the first logged tick: ticks before 0 hold cmd[0]
            let delayed = |t: f64| {
                let k = ((t - p.dead_s) / TICK_S + 1e-9).floor();
                if k < 0.0 {
                    cmd[0]
                } else {
                    cmd[(k as usize).min(ticks - 1)]
                }
            };
            for _ in 0..settle * SUBSTEPS {
                p.substep(&mut s, cmd[0], h);
            }
            let mut series = Series::default();
            for (k, &c) in cmd.iter().enumerate() {
                series.command.push(c);
                series.measured.push(p.reading(&s, noise.sample(&mut rng)));
                for i in 0..SUBSTEPS {
                    let t = k as f64 * TICK_S + i as f64 * h;
                    p.substep(&mut s, delayed(t), h);
                }
            }
            tr.joints.insert(p.joint, series);
        }
        rec.trials.push(tr);
    }
    rec
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant() -> Plant {
        Plant {
            joint: Joint::LKneePitch,
            t_s: 0.012,
            d: 0.8,
            v_pos: 10.0,
            v_neg: 10.0,
            dead_s: ROBOT_DEAD_TIME_S,
            sag_rad: 0.0,
            sag_phase: 0.0,
            play_rad: 0.0,
            friction_rad: 0.0,
            offset_rad: 0.0,
            gain: 1.0,
        }
    }

    fn step_response(p: &Plant, size: f64, seconds: f64) -> Vec<f64> {
        let mut s = p.rest(0.0);
        let h = TICK_S / SUBSTEPS as f64;
        let n = (seconds / h) as usize;
        (0..n)
            .map(|_| {
                p.substep(&mut s, size, h);
                s.link
            })
            .collect()
    }

    #[test]
    fn the_cascade_servo_is_the_second_order_system_of_its_t_and_d() {
        // a 0.01 rad step, small enough to stay off the velocity limit: the response must match
        // the analytic underdamped PT2 y = 1 − e^{−Dt/T}(cos ωt + D/√(1−D²) sin ωt), ω = √(1−D²)/T,
        // to 2 % of the step (the semi-implicit Euler substep is 1/24 of T)
        let p = plant();
        let y = step_response(&p, 0.01, 0.1);
        let h = TICK_S / SUBSTEPS as f64;
        let w = (1.0 - p.d * p.d).sqrt() / p.t_s;
        for (i, v) in y.iter().enumerate() {
            let t = (i + 1) as f64 * h;
            let a = 1.0
                - (-p.d * t / p.t_s).exp()
                    * ((w * t).cos() + p.d / (1.0 - p.d * p.d).sqrt() * (w * t).sin());
            assert!((v / 0.01 - a).abs() < 0.02, "t {t}: {} vs {a}", v / 0.01);
        }
    }

    #[test]
    fn friction_leaves_the_joint_short_by_at_most_its_threshold_and_play_by_half_its_width() {
        // steady state after a large step: dry friction stops the joint within its band
        // (threshold), play leaves the link half the play behind the motor
        let mut p = plant();
        p.friction_rad = 0.02;
        let y = step_response(&p, 0.3, 1.0);
        let err = 0.3 - y.last().unwrap();
        assert!((-1e-9..=0.02 + 1e-9).contains(&err), "friction error {err}");
        let mut p = plant();
        // overdamped, so that the motor does not overshoot and drag the link past the target
        p.d = 1.2;
        p.play_rad = 0.03;
        let y = step_response(&p, 0.3, 1.0);
        let err = 0.3 - y.last().unwrap();
        assert!((err - 0.015).abs() < 1e-4, "play error {err}");
    }

    #[test]
    fn a_one_sided_limit_slows_only_its_direction() {
        let mut p = plant();
        p.v_pos = 1.5;
        let h = TICK_S / SUBSTEPS as f64;
        let up = step_response(&p, 0.3, 0.1);
        let down = step_response(&p, -0.3, 0.1);
        let speed = |y: &[f64]| {
            y.windows(2)
                .map(|w| (w[1] - w[0]).abs() / h)
                .fold(0.0, f64::max)
        };
        assert!((speed(&up) - 1.5).abs() < 1e-3, "up {}", speed(&up));
        assert!(speed(&down) > 5.0, "down {}", speed(&down));
    }

    #[test]
    fn doublets_double_about_half_the_small_steps_and_no_ramp() {
        use crate::gap::synth::doubled_steps;
        let (mut doubled, mut small) = (0, 0);
        for (i, j) in [Joint::LHipRoll, Joint::LKneePitch, Joint::RAnklePitch]
            .into_iter()
            .enumerate()
        {
            let rng = ChaCha8Rng::seed_from_u64(i as u64);
            let (mut ra, mut rb) = (rng.clone(), rng);
            let a = commands(j, 6000, Excitation::Steps, &mut ra);
            let b = commands(j, 6000, Excitation::Doublets, &mut rb);
            assert_eq!(ra.random::<u64>(), rb.random::<u64>());
            // a ramp's ticks are small moves too, which doublets leave alone: count the steps,
            // the moves between two holds
            let (d, _) = doubled_steps(&a, &b);
            doubled += d;
            small += (2..a.len() - 1)
                .filter(|&k| {
                    a[k - 1] == a[k - 2]
                        && a[k] != a[k - 1]
                        && a[k + 1] == a[k]
                        && (a[k] - a[k - 1]).abs() <= crate::gap::synth::DOUBLET_MAX_STEP_RAD
                })
                .count();
        }
        // a share of 0.5, less the doubled steps that would leave the joint's range; over this
        // many steps a fair draw falls outside 30–70 % with a chance far below 1e-4
        assert!(small >= 60, "{small} small steps");
        let share = doubled as f64 / small as f64;
        assert!((0.3..=0.7).contains(&share), "{doubled} of {small} doubled");
    }

    #[test]
    fn the_same_seed_gives_the_same_data_and_the_hidden_truth_names_the_plant() {
        let c = independent_case(7, 2, Effect::Gain);
        assert_eq!(c.hidden.len(), 2);
        assert_eq!(c.hidden[0].effect, Effect::Gain);
        let p = c
            .plants
            .iter()
            .find(|p| p.joint == c.hidden[0].joint)
            .unwrap();
        assert_eq!(p.gain, c.hidden[0].params[0].1);
        let a = record_independent(&c);
        assert_eq!(a, record_independent(&c));
        assert_eq!(a.trials.len(), 11);
        assert_eq!(a.trials[0].time.len(), 300);
    }
}
