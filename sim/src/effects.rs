//! Model effects: the named, composable pieces of the actuator and sensor paths.
//!
//! A joint's path is built from an [`EffectSet`] (config) into a [`JointActuator`] (runtime).
//! Command path, applied at physics-step resolution:
//!
//! `u → gain (k·u) → dead time → velocity limit (v_pos / v_neg) → backlash (play w) → servo target`
//!
//! Sensor path, applied when the controller reads the joint at each 10 ms tick:
//!
//! `q → + sensor offset → + Gaussian noise → quantisation → reading`
//!
//! `coulomb_friction` acts inside the physics (Rapier's per-DoF dry friction) and is applied by
//! the world, as is a `backlash` with `after_motor = true`: play between the motor and the link
//! instead of before the servo (the world keeps the motor's own angle). Every effect has an
//! `enabled` flag, so a per-joint entry can switch off what the default set switches on. Adding
//! an effect on the command or sensor path means: a config struct here, a field in
//! [`EffectSet`], and its stage in [`JointActuator`]; the world does not change.
//!
//! **Dead time convention.** `delay_s` is the dead time as a robot log shows it: the time from the
//! tick at which a command is sent to the first tick whose reading can differ. Even with no
//! transport delay, a reading shows a command one control cycle later (the physics between two
//! ticks moves the joint), so the transport delay inside the path is `delay_s − control_dt`
//! (never negative), rounded to physics steps. Part of the dead time can sit on the sensor side
//! (`sensor_s`: a reading reports the angle that many seconds old, in whole control cycles); the
//! transport delay is then `delay_s − control_dt − sensor_s`, so the observed dead time stays
//! `delay_s` while the joint really moves `sensor_s` before the reading shows it.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

fn yes() -> bool {
    true
}

/// Dead time of the command path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Delay {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Dead time from command to the first reading that shows it, s.
    pub delay_s: f64,
    /// The share of that dead time on the sensor side (readings are this old), s; whole control
    /// cycles. 0 when absent.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub sensor_s: f64,
}

/// Whether a value is exactly 0 (serde: leave zero-valued optional fields out).
pub(crate) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// Rate limit of the motor, possibly different per direction, in one of two places:
/// - on the command (the default, `in_servo = false`): the servo's target moves towards the
///   command no faster than the limit, and the servo follows that target with its own lag (a
///   controller that ramps its set point);
/// - in the servo (`in_servo = true`): the servo's position loop asks for a speed of at most the
///   limit, and its own damping holds the joint to it (a motor that cannot turn faster: the
///   position error is clamped, not the target).
///
/// On a step the two differ by the servo's lag: a ramped target leaves the joint 2DT·v behind
/// the ramp and lets it settle with the full lag at the end, a clamped speed brings it up to the
/// limit at once and into the target on the loop's remaining error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityLimit {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Largest speed in the positive direction, rad/s.
    pub v_pos_rad_s: f64,
    /// Largest speed in the negative direction, rad/s (a positive number).
    pub v_neg_rad_s: f64,
    /// Whether the limit acts in the servo rather than on its target (see above).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub in_servo: bool,
}

/// Gear play between motor and joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Backlash {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Total play, rad.
    pub width_rad: f64,
    /// Where the play sits: `false` (default) between the command and the servo (the target
    /// follows the command once the play is taken up); `true` between the motor and the link
    /// (the link is dragged by the servo's output and stays where it was left).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub after_motor: bool,
}

/// Dry (Coulomb) friction in the joint, in one of two forms (they add when both are given).
///
/// - `threshold_rad`: friction acting through the servo, as the angle it costs a position servo:
///   while the joint moves, the servo's target is shifted by the threshold against the motion
///   (a friction torque of kp·threshold); while it rests, it stays put as long as the servo error
///   is within the threshold (Karnopp's stick–slip model), held 20× stiffer than by its servo as
///   static friction holds it, so that a loaded joint does not sink by its sag. This is what a
///   log of commands and readings shows — the joint stops that far short of its target and
///   sticks until the error exceeds it — and what the gap workflow fits.
/// - `torque_nm`: Rapier's per-DoF dry friction (MuJoCo's `frictionloss`). Solved together with
///   Rapier's implicit servo motor, it holds a joint against more than torque/kp: on the hung-up
///   NAO's leg joints the band measured 1.3–4× torque/kp, depending on the link's inertia.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoulombFriction {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Largest friction torque of the physics engine's joint friction, N·m.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub torque_nm: f64,
    /// Friction through the servo, as the servo error it takes to overcome it, rad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threshold_rad: Option<f64>,
}

/// Constant offset of the angle sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorOffset {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Offset added to the true angle, rad.
    pub offset_rad: f64,
}

/// Steady-state gain error of the position loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gain {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Ratio of reached to commanded angle.
    pub k: f64,
}

/// Quantisation of the angle sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quantisation {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Resolution, rad (the NAO's encoders: 0.1° = 0.0017453 rad).
    pub step_rad: f64,
}

/// Gaussian noise of the angle sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Noise {
    /// Whether the effect is active.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Standard deviation, rad.
    pub std_rad: f64,
}

/// The effects of one joint, each optional. Per-joint sets are merged over the default set
/// field by field: a joint entry replaces the default's entry of the same effect.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EffectSet {
    /// Dead time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<Delay>,
    /// Velocity limit. Where a joint has none, the URDF limit is used if
    /// `velocity_limit_from_urdf` is set in the actuator config.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_limit: Option<VelocityLimit>,
    /// Gear play.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backlash: Option<Backlash>,
    /// Dry friction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coulomb_friction: Option<CoulombFriction>,
    /// Sensor offset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_offset: Option<SensorOffset>,
    /// Gain error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<Gain>,
    /// Sensor quantisation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantisation: Option<Quantisation>,
    /// Sensor noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<Noise>,
}

impl EffectSet {
    /// The sensor offset in force, rad (0 when there is none or it is switched off).
    pub fn offset_rad(&self) -> f64 {
        self.sensor_offset
            .as_ref()
            .filter(|o| o.enabled)
            .map_or(0.0, |o| o.offset_rad)
    }

    /// The effects switched on, the others left out: a switched-off entry (as a model file
    /// writes one to override its default set) does nothing, and a working model should not
    /// carry it as if the joint had the effect.
    pub fn in_force(&self) -> EffectSet {
        EffectSet {
            delay: self.delay.clone().filter(|e| e.enabled),
            velocity_limit: self.velocity_limit.clone().filter(|e| e.enabled),
            backlash: self.backlash.clone().filter(|e| e.enabled),
            coulomb_friction: self.coulomb_friction.clone().filter(|e| e.enabled),
            sensor_offset: self.sensor_offset.clone().filter(|e| e.enabled),
            gain: self.gain.clone().filter(|e| e.enabled),
            quantisation: self.quantisation.clone().filter(|e| e.enabled),
            noise: self.noise.clone().filter(|e| e.enabled),
        }
    }

    /// `over` merged on top of `self`: every effect `over` names replaces this set's.
    pub fn merged_with(&self, over: &EffectSet) -> EffectSet {
        EffectSet {
            delay: over.delay.clone().or_else(|| self.delay.clone()),
            velocity_limit: over
                .velocity_limit
                .clone()
                .or_else(|| self.velocity_limit.clone()),
            backlash: over.backlash.clone().or_else(|| self.backlash.clone()),
            coulomb_friction: over
                .coulomb_friction
                .clone()
                .or_else(|| self.coulomb_friction.clone()),
            sensor_offset: over
                .sensor_offset
                .clone()
                .or_else(|| self.sensor_offset.clone()),
            gain: over.gain.clone().or_else(|| self.gain.clone()),
            quantisation: over
                .quantisation
                .clone()
                .or_else(|| self.quantisation.clone()),
            noise: over.noise.clone().or_else(|| self.noise.clone()),
        }
    }

    /// Checks every parameter; returns `(field, reason)` of the first bad one.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn finite_nonneg(name: &str, v: f64) -> Result<(), (String, String)> {
            if !v.is_finite() {
                return Err((name.into(), format!("must be finite, got {v}")));
            }
            if v < 0.0 {
                return Err((name.into(), format!("must not be negative, got {v}")));
            }
            Ok(())
        }
        if let Some(d) = &self.delay {
            finite_nonneg("delay.delay_s", d.delay_s)?;
            finite_nonneg("delay.sensor_s", d.sensor_s)?;
            if d.sensor_s > d.delay_s {
                return Err((
                    "delay.sensor_s".into(),
                    format!(
                        "{} s is more than the dead time delay_s = {} s",
                        d.sensor_s, d.delay_s
                    ),
                ));
            }
            if d.delay_s > 1.0 {
                return Err((
                    "delay.delay_s".into(),
                    format!("{} s is not a motor dead time", d.delay_s),
                ));
            }
        }
        if let Some(v) = &self.velocity_limit {
            finite_nonneg("velocity_limit.v_pos_rad_s", v.v_pos_rad_s)?;
            finite_nonneg("velocity_limit.v_neg_rad_s", v.v_neg_rad_s)?;
            if v.v_pos_rad_s == 0.0 || v.v_neg_rad_s == 0.0 {
                return Err(("velocity_limit".into(), "limits must be positive".into()));
            }
        }
        if let Some(b) = &self.backlash {
            finite_nonneg("backlash.width_rad", b.width_rad)?;
        }
        if let Some(c) = &self.coulomb_friction {
            finite_nonneg("coulomb_friction.torque_nm", c.torque_nm)?;
            if let Some(t) = c.threshold_rad {
                finite_nonneg("coulomb_friction.threshold_rad", t)?;
            }
        }
        if let Some(o) = &self.sensor_offset {
            if !o.offset_rad.is_finite() {
                return Err(("sensor_offset.offset_rad".into(), "must be finite".into()));
            }
        }
        if let Some(g) = &self.gain {
            if !g.k.is_finite() || g.k <= 0.0 {
                return Err((
                    "gain.k".into(),
                    format!("must be a positive number, got {}", g.k),
                ));
            }
        }
        if let Some(q) = &self.quantisation {
            finite_nonneg("quantisation.step_rad", q.step_rad)?;
        }
        if let Some(n) = &self.noise {
            finite_nonneg("noise.std_rad", n.std_rad)?;
        }
        Ok(())
    }
}

/// The runtime path of one joint, built from a merged [`EffectSet`].
#[derive(Clone, Debug)]
pub struct JointActuator {
    gain: f64,
    delay_steps: usize,
    /// The same delay on the µs clock the world keeps (`delay_steps` physics steps of `dt`).
    delay_us: u64,
    sensor_cycles: usize,
    v_pos: f64,
    v_neg: f64,
    half_play: f64,
    offset: f64,
    noise_std: f64,
    quantum: f64,
    /// Dry friction torque, N·m (applied by the world).
    pub friction_torque: f64,
    /// Friction through the servo, rad (see [`CoulombFriction`]; applied by the world).
    pub stiction_rad: f64,
    /// The speed limit in the servo, positive direction, rad/s (a [`VelocityLimit`] with
    /// `in_servo`; applied by the world; infinite without one).
    pub servo_v_pos: f64,
    /// … and negative direction (a positive number).
    pub servo_v_neg: f64,
    /// Half the play between the motor and the link, rad (a [`Backlash`] with `after_motor`;
    /// applied by the world, which keeps the motor's own angle).
    pub play_after_half_rad: f64,
    // state
    pending: VecDeque<(u64, f64)>,
    history: VecDeque<f64>,
    delayed: f64,
    motor: f64,
    output: f64,
}

impl JointActuator {
    /// Builds the path. `dt` is the physics step and `control_dt` the controller cycle.
    pub fn new(effects: &EffectSet, dt: f64, control_dt: f64) -> Self {
        let on = |e: bool| e;
        let (delay_s, sensor_s) = effects
            .delay
            .as_ref()
            .filter(|d| on(d.enabled))
            .map_or((0.0, 0.0), |d| (d.delay_s, d.sensor_s));
        let sensor_cycles = (sensor_s / control_dt).round() as usize;
        let transport = (delay_s - control_dt - sensor_cycles as f64 * control_dt).max(0.0);
        let limit = effects.velocity_limit.as_ref().filter(|v| v.enabled);
        let (v_pos, v_neg) = limit
            .filter(|v| !v.in_servo)
            .map_or((f64::INFINITY, f64::INFINITY), |v| {
                (v.v_pos_rad_s, v.v_neg_rad_s)
            });
        let (servo_v_pos, servo_v_neg) = limit
            .filter(|v| v.in_servo)
            .map_or((f64::INFINITY, f64::INFINITY), |v| {
                (v.v_pos_rad_s, v.v_neg_rad_s)
            });
        JointActuator {
            gain: effects
                .gain
                .as_ref()
                .filter(|g| g.enabled)
                .map_or(1.0, |g| g.k),
            delay_steps: (transport / dt).round() as usize,
            delay_us: (transport / dt).round() as u64 * (dt * 1e6).round() as u64,
            sensor_cycles,
            v_pos,
            v_neg,
            servo_v_pos,
            servo_v_neg,
            half_play: effects
                .backlash
                .as_ref()
                .filter(|b| b.enabled && !b.after_motor)
                .map_or(0.0, |b| 0.5 * b.width_rad),
            play_after_half_rad: effects
                .backlash
                .as_ref()
                .filter(|b| b.enabled && b.after_motor)
                .map_or(0.0, |b| 0.5 * b.width_rad),
            offset: effects.offset_rad(),
            noise_std: effects
                .noise
                .as_ref()
                .filter(|n| n.enabled)
                .map_or(0.0, |n| n.std_rad),
            quantum: effects
                .quantisation
                .as_ref()
                .filter(|q| q.enabled)
                .map_or(0.0, |q| q.step_rad),
            friction_torque: effects
                .coulomb_friction
                .as_ref()
                .filter(|c| c.enabled)
                .map_or(0.0, |c| c.torque_nm),
            stiction_rad: effects
                .coulomb_friction
                .as_ref()
                .filter(|c| c.enabled)
                .and_then(|c| c.threshold_rad)
                .unwrap_or(0.0),
            pending: VecDeque::with_capacity(16),
            history: VecDeque::with_capacity(sensor_cycles + 1),
            delayed: 0.0,
            motor: 0.0,
            output: 0.0,
        }
    }

    /// Puts the whole path at rest at angle `q` (no pending commands).
    pub fn reset(&mut self, q: f64) {
        self.pending.clear();
        self.history.clear();
        self.history
            .extend(std::iter::repeat_n(q, self.sensor_cycles));
        self.delayed = q;
        self.motor = q;
        self.output = q;
    }

    /// Transport delay in physics steps.
    pub fn delay_steps(&self) -> usize {
        self.delay_steps
    }

    /// A command sent at time `now_us` (µs since reset): it reaches the servo `delay_steps`
    /// physics steps of the configured step later. Time, not step count, so that the world may
    /// take finer steps for a while.
    pub fn command(&mut self, now_us: u64, u: f64) {
        let release = now_us + self.delay_us;
        self.pending.push_back((release, self.gain * u));
    }

    /// Advances the path to time `now_us` over a step of `dt` and returns the servo target.
    pub fn servo_target(&mut self, now_us: u64, dt: f64) -> f64 {
        while let Some(&(release, u)) = self.pending.front() {
            if release > now_us {
                break;
            }
            self.delayed = u;
            self.pending.pop_front();
        }
        let diff = self.delayed - self.motor;
        self.motor += diff.clamp(-self.v_neg * dt, self.v_pos * dt);
        if self.motor - self.output > self.half_play {
            self.output = self.motor - self.half_play;
        } else if self.output - self.motor > self.half_play {
            self.output = self.motor + self.half_play;
        }
        self.output
    }

    /// Readings lag the joint by this many control cycles.
    pub fn sensor_cycles(&self) -> usize {
        self.sensor_cycles
    }

    /// One control tick's reading: the true angle `q` enters the sensor lag line and the angle
    /// `sensor_cycles` ticks old comes out through [`Self::read`].
    pub fn sample(&mut self, q: f64, gauss: f64) -> f64 {
        self.history.push_back(q);
        let old = if self.history.len() > self.sensor_cycles {
            self.history.pop_front().unwrap_or(q)
        } else {
            q
        };
        self.read(old, gauss)
    }

    /// The sensor reading for a true angle `q` (no lag); `gauss` is a standard normal draw.
    pub fn read(&self, q: f64, gauss: f64) -> f64 {
        let mut r = q + self.offset + self.noise_std * gauss;
        if self.quantum > 0.0 {
            r = (r / self.quantum).round() * self.quantum;
        }
        r
    }

    /// Whether the sensor path draws noise.
    pub fn has_noise(&self) -> bool {
        self.noise_std > 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set_with(delay: f64) -> EffectSet {
        EffectSet {
            delay: Some(Delay {
                enabled: true,
                delay_s: delay,
                sensor_s: 0.0,
            }),
            ..Default::default()
        }
    }

    #[test]
    fn dead_time_releases_command_after_transport_delay() {
        // 30 ms dead time, 5 ms physics, 10 ms control: 20 ms transport = 4 steps.
        let mut a = JointActuator::new(&set_with(0.03), 0.005, 0.01);
        a.reset(0.0);
        assert_eq!(a.delay_steps(), 4);
        a.command(0, 1.0);
        for s in 0..4 {
            assert_eq!(a.servo_target(s * 5000, 0.005), 0.0, "step {s}");
        }
        assert_eq!(a.servo_target(4 * 5000, 0.005), 1.0);
        // finer steps in between release it at the same time, 20 ms after the command
        a.command(20_000, 2.0);
        for s in 0..40 {
            assert_eq!(
                a.servo_target(20_000 + s * 500, 0.0005),
                1.0,
                "fine step {s}"
            );
        }
        assert_eq!(a.servo_target(40_000, 0.0005), 2.0);
    }

    #[test]
    fn joint_entry_overrides_default_and_can_switch_off() {
        let default = set_with(0.03);
        let joint = EffectSet {
            delay: Some(Delay {
                enabled: false,
                delay_s: 0.03,
                sensor_s: 0.0,
            }),
            ..Default::default()
        };
        let merged = default.merged_with(&joint);
        let a = JointActuator::new(&merged, 0.005, 0.01);
        assert_eq!(a.delay_steps(), 0);
        let merged = default.merged_with(&EffectSet::default());
        assert_eq!(JointActuator::new(&merged, 0.005, 0.01).delay_steps(), 4);
    }

    #[test]
    fn velocity_limit_is_per_direction() {
        let set = EffectSet {
            velocity_limit: Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: 2.0,
                v_neg_rad_s: 1.0,
                in_servo: false,
            }),
            ..Default::default()
        };
        let mut a = JointActuator::new(&set, 0.01, 0.01);
        a.reset(0.0);
        a.command(0, 1.0);
        assert!((a.servo_target(0, 0.01) - 0.02).abs() < 1e-12);
        a.command(1, -1.0);
        assert!((a.servo_target(1, 0.01) - 0.01).abs() < 1e-12);
        assert!(a.servo_v_pos.is_infinite() && a.servo_v_neg.is_infinite());
    }

    #[test]
    fn a_velocity_limit_in_the_servo_leaves_the_target_alone_and_goes_to_the_world() {
        let set = EffectSet {
            velocity_limit: Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: 2.0,
                v_neg_rad_s: 1.0,
                in_servo: true,
            }),
            ..Default::default()
        };
        let mut a = JointActuator::new(&set, 0.01, 0.01);
        a.reset(0.0);
        a.command(0, 1.0);
        assert_eq!(a.servo_target(0, 0.01), 1.0);
        assert_eq!((a.servo_v_pos, a.servo_v_neg), (2.0, 1.0));
        // and a config file says so with `in_servo = true`, which is left out when false
        let text = toml::to_string(&set).unwrap();
        assert!(text.contains("in_servo = true"), "{text}");
        let back: EffectSet = toml::from_str(&text).unwrap();
        assert_eq!(back, set);
        let on_target = EffectSet {
            velocity_limit: Some(VelocityLimit {
                in_servo: false,
                ..set.velocity_limit.clone().unwrap()
            }),
            ..Default::default()
        };
        assert!(!toml::to_string(&on_target).unwrap().contains("in_servo"));
    }

    #[test]
    fn backlash_holds_output_until_play_is_taken_up() {
        let set = EffectSet {
            backlash: Some(Backlash {
                enabled: true,
                width_rad: 0.1,
                after_motor: false,
            }),
            ..Default::default()
        };
        let mut a = JointActuator::new(&set, 0.01, 0.01);
        a.reset(0.0);
        a.command(0, 0.2);
        assert!((a.servo_target(0, 0.01) - 0.15).abs() < 1e-12);
        // reverse by less than the play: output does not move
        a.command(1, 0.12);
        assert!((a.servo_target(1, 0.01) - 0.15).abs() < 1e-12);
        a.command(2, 0.0);
        assert!((a.servo_target(2, 0.01) - 0.05).abs() < 1e-12);
    }

    #[test]
    fn sensor_path_offsets_and_quantises() {
        let set = EffectSet {
            sensor_offset: Some(SensorOffset {
                enabled: true,
                offset_rad: 0.01,
            }),
            quantisation: Some(Quantisation {
                enabled: true,
                step_rad: 0.001,
            }),
            ..Default::default()
        };
        let a = JointActuator::new(&set, 0.005, 0.01);
        assert!((a.read(0.1004, 0.0) - 0.110).abs() < 1e-12);
    }

    #[test]
    fn validation_rejects_negative_delay_and_nan_gain() {
        assert!(set_with(-0.01)
            .validate()
            .unwrap_err()
            .0
            .contains("delay_s"));
        let g = EffectSet {
            gain: Some(Gain {
                enabled: true,
                k: f64::NAN,
            }),
            ..Default::default()
        };
        assert_eq!(g.validate().unwrap_err().0, "gain.k");
    }
}
