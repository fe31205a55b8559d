//! The motor model with the simulator's actuator effects on it: what a joint's reading should be
//! for a command sequence, given the PT2 motor parameters and an [`EffectSet`] (the same effect
//! configs the simulator runs). This is the prediction that the gap workflow compares with
//! measured data, so that every effect it adds to a model is one the simulator can run.
//!
//! Stages, in the simulator's order: gain on the command → dead time → gear play (backlash: the
//! lag's target follows the command only once the play is taken up, as the simulator's servo
//! target does) → second-order lag with its rate limit (the effect's v_pos / v_neg replace the
//! motor's symmetric V_max) → sensor offset → quantisation. Coulomb friction given as `threshold_rad` acts inside the
//! lag, the way dry friction acts on a position servo (J q̈ = kp(u − q) − kd q̇ − τ_f sign q̇,
//! divided by kp): while the joint moves, its target is shifted by the threshold against the
//! motion; once it stops, it sticks until |K u − y| exceeds the threshold. Friction given only as
//! a torque (no kp here) and noise have no deterministic counterpart and are ignored.

use super::model::{Discretisation, MotorParams};
use crate::effects::EffectSet;

/// One joint's model: motor parameters and the effects on top.
#[derive(Clone, Debug, PartialEq)]
pub struct JointModel {
    /// T, D, K, V_max and the dead time (overridden by an enabled `delay` effect).
    pub motor: MotorParams,
    /// The actuator effects.
    pub effects: EffectSet,
    /// Weight of a per-tick term a caller adds to [`JointModel::predict`]'s readings: the gap
    /// workflow's multibody term (`gap::multibody`), fitted with the model's other parameters.
    /// The chain itself and the simulator do not use it.
    pub term_weight: f64,
}

impl JointModel {
    /// A model without effects.
    pub fn plain(motor: MotorParams) -> Self {
        JointModel {
            motor,
            effects: EffectSet::default(),
            term_weight: 1.0,
        }
    }

    /// The dead time in force, s.
    pub fn delay_s(&self) -> f64 {
        self.effects
            .delay
            .as_ref()
            .filter(|d| d.enabled)
            .map_or(self.motor.delay_s, |d| d.delay_s)
    }

    /// Predicted readings for commands sent at each tick, starting at rest with the reading
    /// `y0` (commands before tick 0 hold still).
    pub fn predict(&self, disc: &Discretisation, commands: &[f64], y0: f64) -> Vec<f64> {
        let e = &self.effects;
        let gain = e.gain.as_ref().filter(|g| g.enabled).map_or(1.0, |g| g.k);
        let (v_pos, v_neg) = e
            .velocity_limit
            .as_ref()
            .filter(|v| v.enabled)
            .map_or((self.motor.v_max_rad_s, self.motor.v_max_rad_s), |v| {
                (v.v_pos_rad_s, v.v_neg_rad_s)
            });
        let play = e.backlash.as_ref().filter(|b| b.enabled);
        let half_play = play
            .filter(|b| !b.after_motor)
            .map_or(0.0, |b| 0.5 * b.width_rad);
        let half_play_out = play
            .filter(|b| b.after_motor)
            .map_or(0.0, |b| 0.5 * b.width_rad);
        let offset = e
            .sensor_offset
            .as_ref()
            .filter(|o| o.enabled)
            .map_or(0.0, |o| o.offset_rad);
        let quantum = e
            .quantisation
            .as_ref()
            .filter(|q| q.enabled)
            .map_or(0.0, |q| q.step_rad);
        let friction = e
            .coulomb_friction
            .as_ref()
            .filter(|c| c.enabled)
            .and_then(|c| c.threshold_rad)
            .unwrap_or(0.0);
        let p = &self.motor;
        let read = |y: f64| {
            let r = y + offset;
            if quantum > 0.0 {
                (r / quantum).round() * quantum
            } else {
                r
            }
        };
        if commands.is_empty() {
            return Vec::new();
        }
        // the joint at rest: the reading minus the offset; the lag holds the command that keeps it
        let q0 = y0 - offset;
        let hold = if p.k * gain != 0.0 {
            q0 / (p.k * gain)
        } else {
            0.0
        };
        let transport = (self.delay_s() - disc.control_dt).max(0.0);
        let whole = (transport / disc.control_dt + 1e-9).floor() as isize;
        let frac = (transport / disc.control_dt - whole as f64).max(0.0);
        let input = |k: isize| -> f64 {
            if k < 0 {
                hold
            } else {
                commands[k as usize]
            }
        };
        // state: angle y, x = T·ẏ, and the play's output (the target the lag sees)
        let (mut y, mut x, mut target) = (q0, 0.0f64, q0);
        let inv_t = 1.0 / p.t_s;
        let run = |u: f64, dt: f64, y: &mut f64, x: &mut f64, tgt: &mut f64, lnk: &mut f64| {
            if dt <= 0.0 {
                return;
            }
            // gear play between motor and joint, as in the simulator: the target follows the
            // (gained) command only once the play is taken up
            let ku = p.k * gain * u;
            if ku - *tgt > half_play {
                *tgt = ku - half_play;
            } else if *tgt - ku > half_play {
                *tgt = ku + half_play;
            }
            // explicit substeps stay accurate only while h ≪ T/D: a fast, heavily damped lag
            // gets finer ones (else the scheme stalls and the "model" keeps its start offset)
            let h_max = disc.substep.min(p.t_s / (4.0 * p.d.max(1.0)));
            let n = ((dt / h_max).ceil() as usize).max(1);
            let h = dt / n as f64;
            for _ in 0..n {
                let drive = *tgt - *y;
                if friction > 0.0 {
                    if *x == 0.0 && drive.abs() <= friction {
                        continue; // stuck
                    }
                    let dir = if *x != 0.0 {
                        x.signum()
                    } else {
                        drive.signum()
                    };
                    let before = *x;
                    *x += h * inv_t * (drive - friction * dir - 2.0 * p.d * *x);
                    if before != 0.0 && x.signum() != before.signum() {
                        *x = 0.0; // the motion stops; it restarts only past the threshold
                        continue;
                    }
                } else {
                    *x += h * inv_t * (drive - 2.0 * p.d * *x);
                }
                let v = (*x * inv_t).clamp(-v_neg, v_pos);
                *x = v * p.t_s;
                *y += h * v;
                // play after the motor: the link is dragged by the motor's output and stays
                // where it was left until the motor comes back across the play
                if *y - *lnk > half_play_out {
                    *lnk = *y - half_play_out;
                } else if *lnk - *y > half_play_out {
                    *lnk = *y + half_play_out;
                }
            }
        };
        let mut link = q0;
        let mut out = Vec::with_capacity(commands.len());
        out.push(read(link));
        for i in 1..commands.len() as isize {
            let a = input(i - 2 - whole);
            let b = input(i - 1 - whole);
            if frac > 1e-9 {
                run(
                    a,
                    frac * disc.control_dt,
                    &mut y,
                    &mut x,
                    &mut target,
                    &mut link,
                );
                run(
                    b,
                    (1.0 - frac) * disc.control_dt,
                    &mut y,
                    &mut x,
                    &mut target,
                    &mut link,
                );
            } else {
                run(b, disc.control_dt, &mut y, &mut x, &mut target, &mut link);
            }
            out.push(read(link));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::effects::{Backlash, Delay, Gain, SensorOffset, VelocityLimit};
    use crate::motor::model::simulate;

    fn motor() -> MotorParams {
        MotorParams {
            t_s: 0.02,
            d: 1.2,
            k: 1.0,
            v_max_rad_s: 6.0,
            delay_s: 0.03,
            compliance_rad_per_nm: 0.0,
        }
    }

    fn steps() -> Vec<f64> {
        let mut u = vec![0.1; 10];
        u.extend(vec![0.4; 40]);
        u.extend(vec![-0.2; 40]);
        u
    }

    #[test]
    fn without_effects_the_chain_settles_on_the_command_after_the_dead_time() {
        // `model::simulate` is this chain without effects; check its basic behaviour here
        let disc = Discretisation::default();
        let a = JointModel::plain(motor()).predict(&disc, &steps(), 0.1);
        let b = simulate(&motor(), &disc, &steps(), 0.1);
        assert_eq!(a, b);
        // nothing moves before the dead time (30 ms = 3 ticks after the step at tick 10)
        assert!(
            a[..13].iter().all(|y| (*y - 0.1).abs() < 1e-12),
            "{:?}",
            &a[..14]
        );
        assert!(a[14] > 0.1);
        assert!((a[49] - 0.4).abs() < 1e-3 && (a[89] + 0.2).abs() < 1e-3);
    }

    #[test]
    fn each_effect_changes_the_prediction_the_way_it_should() {
        let disc = Discretisation::default();
        let u = steps();
        let base = JointModel::plain(motor()).predict(&disc, &u, 0.1);
        let with = |e: EffectSet| {
            JointModel {
                effects: e,
                ..JointModel::plain(motor())
            }
            .predict(&disc, &u, 0.1)
        };
        // offset: y0 is a reading, so the joint starts 0.02 lower and is pulled to the command;
        // once that start has decayed every reading sits 0.02 above the plain model's
        let off = with(EffectSet {
            sensor_offset: Some(SensorOffset {
                enabled: true,
                offset_rad: 0.02,
            }),
            ..Default::default()
        });
        // (tolerance 1e-4 rad: the start's difference decays with the slow pole, ≈ 37 ms here)
        for i in (45..50).chain(85..90) {
            assert!(
                (off[i] - base[i] - 0.02).abs() < 1e-4,
                "tick {i}: {} vs {}",
                off[i],
                base[i]
            );
        }
        assert_eq!(off[0], 0.1);
        // gain: the steady state scales
        let g = with(EffectSet {
            gain: Some(Gain {
                enabled: true,
                k: 0.9,
            }),
            ..Default::default()
        });
        assert!(
            (g[49] - 0.9 * 0.4).abs() < 0.01 && (base[49] - 0.4).abs() < 0.01,
            "{} {}",
            g[49],
            base[49]
        );
        // delay: 10 ms more shifts the response one tick later
        let d = with(EffectSet {
            delay: Some(Delay {
                enabled: true,
                delay_s: 0.04,
                sensor_s: 0.0,
            }),
            ..Default::default()
        });
        for i in 12..80 {
            assert!((d[i + 1] - base[i]).abs() < 1e-9, "tick {i}");
        }
        // one-sided rate limit: the falling step is slower, the rising one not
        let v = with(EffectSet {
            velocity_limit: Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: 6.0,
                v_neg_rad_s: 2.0,
            }),
            ..Default::default()
        });
        assert!((v[20] - base[20]).abs() < 1e-12);
        assert!(v[55] > base[55] + 0.05, "{} vs {}", v[55], base[55]);
        // dry friction: the joint stops the threshold short of the target and sticks there
        let f = with(EffectSet {
            coulomb_friction: Some(crate::effects::CoulombFriction {
                enabled: true,
                torque_nm: 0.0,
                threshold_rad: Some(0.01),
            }),
            ..Default::default()
        });
        // (tolerance 2e-3 rad: the lag stops wherever its velocity first reverses inside the band)
        assert!(f[49] < 0.4 - 0.005 && f[49] > 0.4 - 0.012, "{}", f[49]);
        assert!(f[89] > -0.2 + 0.005 && f[89] < -0.2 + 0.012, "{}", f[89]);
        assert!((f[48] - f[49]).abs() < 1e-4, "at rest");
        // a reversal smaller than twice the threshold does not move it at all
        let mut u2 = vec![0.1; 10];
        u2.extend(vec![0.3; 40]);
        u2.extend(vec![0.285; 30]);
        let m = JointModel {
            effects: EffectSet {
                coulomb_friction: Some(crate::effects::CoulombFriction {
                    enabled: true,
                    torque_nm: 0.0,
                    threshold_rad: Some(0.01),
                }),
                ..Default::default()
            },
            ..JointModel::plain(motor())
        }
        .predict(&disc, &u2, 0.1);
        assert!((m[79] - m[49]).abs() < 2e-4, "{} vs {}", m[79], m[49]);
        // backlash: the output stops half the play short after each reversal
        let b = with(EffectSet {
            backlash: Some(Backlash {
                enabled: true,
                width_rad: 0.02,
                after_motor: false,
            }),
            ..Default::default()
        });
        assert!(
            (b[49] - (base[49] - 0.01)).abs() < 1e-3,
            "{} vs {}",
            b[49],
            base[49]
        );
        assert!(
            (b[89] - (base[89] + 0.01)).abs() < 1e-3,
            "{} vs {}",
            b[89],
            base[89]
        );
    }

    #[test]
    fn play_after_the_motor_keeps_the_link_where_an_overshooting_motor_left_it() {
        // a lightly damped motor overshoots a 0.3 rad step by ~0.09; with 0.2 rad of play after
        // it the link is dragged up to the peak less half the play and stays there as the motor
        // settles (it swings back by less than the play); play before the lag instead ends half
        // the play short of the command
        let m = MotorParams {
            d: 0.35,
            v_max_rad_s: 50.0,
            ..motor()
        };
        let u = steps();
        let run = |after: bool| {
            JointModel {
                effects: EffectSet {
                    backlash: Some(Backlash {
                        enabled: true,
                        width_rad: 0.2,
                        after_motor: after,
                    }),
                    ..Default::default()
                },
                ..JointModel::plain(m)
            }
            .predict(&Discretisation::default(), &u, 0.1)
        };
        let free = JointModel::plain(m).predict(&Discretisation::default(), &u, 0.1);
        let peak = free[10..50].iter().cloned().fold(f64::MIN, f64::max);
        assert!(peak > 0.45, "the motor overshoots: peak {peak}");
        let after = run(true);
        let before = run(false);
        // tolerance 3e-3 rad: the motor's true peak falls between two 10 ms readings (up to
        // ½·ÿ·(5 ms)² ≈ 2.8e-3 rad above the sampled one at this T and overshoot)
        assert!(
            (after[49] - (peak - 0.1)).abs() < 3e-3,
            "{} vs {}",
            after[49],
            peak - 0.1
        );
        assert!((before[49] - 0.3).abs() < 1e-3, "{}", before[49]);
        // nothing of this without play: the motor itself settles on the command
        assert!((free[49] - 0.4).abs() < 1e-3, "{}", free[49]);
    }
}
