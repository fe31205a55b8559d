//! The motor model with the simulator's actuator effects on it: what a joint's reading should be
//! for a command sequence, given the PT2 motor parameters and an [`EffectSet`] (the same effect
//! configs the simulator runs). This is the prediction that the gap workflow compares with
//! measured data, so that every effect it adds to a model is one the simulator can run.
//!
//! Stages, in the simulator's order: gain on the command → dead time → gear play (backlash: the
//! lag's target follows the command only once the play is taken up, as the simulator's servo
//! target does) → second-order lag with its rate limit. A `velocity_limit` on the target (the
//! default placement) ramps the command ahead of the play at physics-step resolution, as the
//! simulator does, and the lag keeps the motor's V_max; one `in_servo` replaces that V_max with
//! its v_pos / v_neg → sensor offset → quantisation. Coulomb friction given as `threshold_rad` acts inside the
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
        self.predict_many(disc, &[(commands, y0)])
            .pop()
            .unwrap_or_default()
    }

    /// [`JointModel::predict`] for several command sequences at once, each with its starting
    /// reading. The sequences run in lockstep, one substep of every sequence after another, so
    /// that the processor overlaps their independent recurrences; each result is bit-identical
    /// to its own `predict`.
    ///
    /// Where the processor has AVX2 the whole lockstep is compiled for it: 4 lanes per
    /// instruction instead of SSE2's 2, with the same IEEE operations in the same order (no fused
    /// multiply-add), so the same bits.
    pub fn predict_many(&self, disc: &Discretisation, runs: &[(&[f64], f64)]) -> Vec<Vec<f64>> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the processor supports AVX2, checked on the line above
                return unsafe { self.lockstep_avx2(disc, runs) };
            }
        }
        self.lockstep(disc, runs)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn lockstep_avx2(&self, disc: &Discretisation, runs: &[(&[f64], f64)]) -> Vec<Vec<f64>> {
        self.lockstep(disc, runs)
    }

    #[inline(always)]
    fn lockstep(&self, disc: &Discretisation, runs: &[(&[f64], f64)]) -> Vec<Vec<f64>> {
        let e = &self.effects;
        let gain = e.gain.as_ref().filter(|g| g.enabled).map_or(1.0, |g| g.k);
        // a limit in the servo replaces the lag's own V_max; one on the target ramps the
        // command ahead of the play and the lag, which keeps its V_max
        let limit = e.velocity_limit.as_ref().filter(|v| v.enabled);
        let (v_pos, v_neg) = limit
            .filter(|v| v.in_servo)
            .map_or((self.motor.v_max_rad_s, self.motor.v_max_rad_s), |v| {
                (v.v_pos_rad_s, v.v_neg_rad_s)
            });
        let ramp = limit
            .filter(|v| !v.in_servo)
            .map(|v| (-v.v_neg_rad_s, v.v_pos_rad_s));
        if let Some((lo, hi)) = ramp {
            assert!(lo <= hi, "velocity limits {lo} > {hi}");
        }
        let play = e.backlash.as_ref().filter(|b| b.enabled);
        let half_play = play
            .filter(|b| !b.after_motor)
            .map_or(0.0, |b| 0.5 * b.width_rad);
        let half_play_out = play
            .filter(|b| b.after_motor)
            .map_or(0.0, |b| 0.5 * b.width_rad);
        let offset = e.offset_rad();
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
        let transport = (self.delay_s() - disc.control_dt).max(0.0);
        let whole = (transport / disc.control_dt + 1e-9).floor() as isize;
        let frac = (transport / disc.control_dt - whole as f64).max(0.0);
        // per sequence: the lag's state (angle y, x = T·ẏ), the play's output (the target the
        // lag sees), the link behind play after the motor, and the command that holds it at rest
        // (sequences that are empty have nothing to read and are left out of the lockstep)
        let live: Vec<usize> = (0..runs.len()).filter(|&s| !runs[s].0.is_empty()).collect();
        let q0: Vec<f64> = live.iter().map(|&s| runs[s].1 - offset).collect();
        let mut st = Lanes {
            y: q0.clone(),
            x: vec![0.0; q0.len()],
            target: q0.clone(),
            ramped: q0.clone(),
            link: q0.clone(),
            // at rest: the reading minus the offset; the lag holds the command that keeps it
            hold: q0
                .iter()
                .map(|&q| {
                    if p.k * gain != 0.0 {
                        q / (p.k * gain)
                    } else {
                        0.0
                    }
                })
                .collect(),
            u: vec![0.0; q0.len()],
        };
        let (t_s, inv_t, two_d, kg) = (p.t_s, 1.0 / p.t_s, 2.0 * p.d, p.k * gain);
        // the rate limit's bounds, checked once as `f64::clamp` would check them
        let (v_lo, v_hi) = (-v_neg, v_pos);
        assert!(v_lo <= v_hi, "velocity limits {v_lo} > {v_hi}");
        // explicit substeps stay accurate only while h ≪ T/D: a fast, heavily damped lag gets
        // finer ones (else the scheme stalls and the "model" keeps its start offset)
        let h_max = disc.substep.min(p.t_s / (4.0 * p.d.max(1.0)));
        let step = Step {
            t_s,
            inv_t,
            two_d,
            v_lo,
            v_hi,
            friction,
            half_play_out,
            kg,
            half_play,
            h_max,
            ramp,
        };
        // the command of sequence `s` at tick k (before 0 its holding command; past its end its
        // last one, which only pads a shorter sequence that is no longer read)
        let input = |s: usize, hold: f64, k: isize| -> f64 {
            let c = runs[s].0;
            if k < 0 {
                hold
            } else {
                c[(k as usize).min(c.len() - 1)]
            }
        };
        let mut out: Vec<Vec<f64>> = runs.iter().map(|r| Vec::with_capacity(r.0.len())).collect();
        for (&link, &s) in st.link.iter().zip(&live) {
            out[s].push(read(link));
        }
        let ticks = runs.iter().map(|r| r.0.len()).max().unwrap_or(0);
        let set_inputs = |st: &mut Lanes, k: isize| {
            for ((u, &hold), &s) in st.u.iter_mut().zip(&st.hold).zip(&live) {
                *u = input(s, hold, k);
            }
        };
        for i in 1..ticks as isize {
            if frac > 1e-9 {
                set_inputs(&mut st, i - 2 - whole);
                step.run(&mut st, frac * disc.control_dt);
                set_inputs(&mut st, i - 1 - whole);
                step.run(&mut st, (1.0 - frac) * disc.control_dt);
            } else {
                set_inputs(&mut st, i - 1 - whole);
                step.run(&mut st, disc.control_dt);
            }
            for (&link, &s) in st.link.iter().zip(&live) {
                if (i as usize) < runs[s].0.len() {
                    out[s].push(read(link));
                }
            }
        }
        out
    }
}

/// The constants of one substep of [`JointModel::predict_many`], as values, so that the lanes'
/// loops keep them in registers.
#[derive(Clone, Copy)]
struct Step {
    t_s: f64,
    inv_t: f64,
    two_d: f64,
    v_lo: f64,
    v_hi: f64,
    friction: f64,
    half_play_out: f64,
    /// K times the gain on the command.
    kg: f64,
    /// Half the play before the servo, rad.
    half_play: f64,
    /// The longest substep, s.
    h_max: f64,
    /// The rate limit on the target, (lowest, highest) speed in rad/s, if any.
    ramp: Option<(f64, f64)>,
}

impl Step {
    /// The rate limit: `f64::clamp` after its check of the bounds (done once, by the caller).
    #[inline(always)]
    fn rate_limit(self, v: f64) -> f64 {
        let mut v = v;
        if v < self.v_lo {
            v = self.v_lo;
        }
        if v > self.v_hi {
            v = self.v_hi;
        }
        v
    }

    /// Play after the motor: the link is dragged by the motor's output and stays where it was
    /// left until the motor comes back across the play.
    #[inline(always)]
    fn drag(self, y: f64, link: f64) -> f64 {
        let half = self.half_play_out;
        if y - link > half {
            y - half
        } else if link - y > half {
            y + half
        } else {
            link
        }
    }

    /// Every lane advances by `dt` under its own input `u`.
    #[inline(always)]
    fn run(self, st: &mut Lanes, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let n = ((dt / self.h_max).ceil() as usize).max(1);
        let h = dt / n as f64;
        let hk = h * self.inv_t;
        if let Some((lo, hi)) = self.ramp {
            // a rate limit on the target, as the simulator applies it at each physics step:
            // the (gained) command is ramped, then taken through the play, every substep
            let (lo, hi) = (lo * h, hi * h);
            for _ in 0..n {
                for ((tgt, r), &u) in st.target.iter_mut().zip(st.ramped.iter_mut()).zip(&st.u) {
                    *r += (self.kg * u - *r).clamp(lo, hi);
                    *tgt = self.through_play(*r, *tgt);
                }
                self.substeps(1, h, hk, st);
            }
            return;
        }
        for (tgt, &u) in st.target.iter_mut().zip(&st.u) {
            *tgt = self.through_play(self.kg * u, *tgt);
        }
        self.substeps(n, h, hk, st);
    }

    /// Gear play between motor and joint, as in the simulator: the target follows the (gained)
    /// command `ku` only once the play is taken up.
    #[inline(always)]
    fn through_play(self, ku: f64, tgt: f64) -> f64 {
        if ku - tgt > self.half_play {
            ku - self.half_play
        } else if tgt - ku > self.half_play {
            ku + self.half_play
        } else {
            tgt
        }
    }

    /// `n` substeps of `h` (`hk` = h/T) of every lane.
    #[inline(always)]
    fn substeps(self, n: usize, h: f64, hk: f64, st: &mut Lanes) {
        if self.friction > 0.0 {
            self.with_friction(n, h, hk, st)
        } else {
            self.free(n, h, hk, st)
        }
    }

    /// The substeps without friction: no branch on a lane's
    /// state, so that the lanes vectorise.
    #[inline(always)]
    fn free(self, n: usize, h: f64, hk: f64, st: &mut Lanes) {
        let (y, x, link, tgt) = st.substep_slices();
        let len = y.len();
        for _ in 0..n {
            for i in 0..len {
                let drive = tgt[i] - y[i];
                let xn = x[i] + hk * (drive - self.two_d * x[i]);
                let v = self.rate_limit(xn * self.inv_t);
                x[i] = v * self.t_s;
                y[i] += h * v;
                link[i] = self.drag(y[i], link[i]);
            }
        }
    }

    /// The same with dry friction: a joint at rest sticks while its drive is inside the
    /// threshold; a moving one is braked against its motion, and stops when its speed reverses.
    #[inline(always)]
    fn with_friction(self, n: usize, h: f64, hk: f64, st: &mut Lanes) {
        let (y, x, link, tgt) = st.substep_slices();
        let len = y.len();
        let friction = self.friction;
        for _ in 0..n {
            for i in 0..len {
                let (xi, yi) = (x[i], y[i]);
                let drive = tgt[i] - yi;
                // at rest and inside the threshold: stuck
                let stuck = (xi == 0.0) & (drive.abs() <= friction);
                let dir = if xi != 0.0 {
                    xi.signum()
                } else {
                    drive.signum()
                };
                let xn = xi + hk * (drive - friction * dir - self.two_d * xi);
                // the speed reverses: the motion stops; it restarts only past the threshold
                let stops = (xi != 0.0) & (xn.signum() != xi.signum());
                let v = self.rate_limit(xn * self.inv_t);
                let yn = yi + h * v;
                // every lane computes every branch and keeps its own, so that the lanes vectorise
                let moves = !(stuck | stops);
                x[i] = if stuck {
                    xi
                } else if stops {
                    0.0
                } else {
                    v * self.t_s
                };
                if moves {
                    y[i] = yn;
                    link[i] = self.drag(yn, link[i]);
                }
            }
        }
    }
}

/// The state of the sequences in [`JointModel::predict_many`], one entry per sequence.
struct Lanes {
    /// The lag's angle, rad.
    y: Vec<f64>,
    /// T·ẏ, rad.
    x: Vec<f64>,
    /// The play's output: the target the lag sees, rad.
    target: Vec<f64>,
    /// The command after a rate limit on the target (when the model has one), rad.
    ramped: Vec<f64>,
    /// The link behind play after the motor, rad.
    link: Vec<f64>,
    /// The command that holds the joint at its starting reading.
    hold: Vec<f64>,
    /// The input of the current interval.
    u: Vec<f64>,
}

impl Lanes {
    /// What a substep changes (y, x, link) and reads (target), cut to one length so that the
    /// lanes' loops carry no bounds checks.
    #[inline(always)]
    fn substep_slices(&mut self) -> (&mut [f64], &mut [f64], &mut [f64], &[f64]) {
        let len = self.y.len();
        (
            &mut self.y[..],
            &mut self.x[..len],
            &mut self.link[..len],
            &self.target[..len],
        )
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
        // one-sided rate limit in the servo: the falling step is slower, the rising one not
        let v = with(EffectSet {
            velocity_limit: Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: 6.0,
                v_neg_rad_s: 2.0,
                in_servo: true,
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
    fn sequences_run_in_lockstep_come_out_as_each_one_run_alone() {
        // exact equality: the lanes share no state, and each does the same arithmetic in the
        // same order as a run of its own; a shorter sequence is padded, an empty one skipped
        let disc = Discretisation::default();
        let mut long = steps();
        long.extend(vec![0.05; 25]);
        let short: Vec<f64> = steps()[..37].to_vec();
        let m = JointModel {
            effects: EffectSet {
                coulomb_friction: Some(crate::effects::CoulombFriction {
                    enabled: true,
                    torque_nm: 0.0,
                    threshold_rad: Some(0.008),
                }),
                backlash: Some(Backlash {
                    enabled: true,
                    width_rad: 0.01,
                    after_motor: true,
                }),
                delay: Some(Delay {
                    enabled: true,
                    delay_s: 0.035,
                    sensor_s: 0.0,
                }),
                ..Default::default()
            },
            ..JointModel::plain(motor())
        };
        let runs: Vec<(&[f64], f64)> =
            vec![(&long, 0.1), (&[], 0.0), (&short, -0.05), (&long, 0.3)];
        let many = m.predict_many(&disc, &runs);
        assert_eq!(many.len(), 4);
        for (r, got) in runs.iter().zip(&many) {
            assert_eq!(got.len(), r.0.len());
            assert_eq!(*got, m.predict(&disc, r.0, r.1));
        }
        assert_ne!(many[0], many[3], "different starts give different readings");
        // and without friction, where the lanes take the branch-free (vectorised) substeps:
        // play before the servo, a one-sided rate limit (in the servo, and on the target, which
        // ramps each lane's target every substep), a whole-tick dead time
        for in_servo in [true, false] {
            let m = JointModel {
                effects: EffectSet {
                    backlash: Some(Backlash {
                        enabled: true,
                        width_rad: 0.015,
                        after_motor: false,
                    }),
                    velocity_limit: Some(VelocityLimit {
                        enabled: true,
                        v_pos_rad_s: 6.0,
                        v_neg_rad_s: 1.5,
                        in_servo,
                    }),
                    ..Default::default()
                },
                ..JointModel::plain(motor())
            };
            let many = m.predict_many(&disc, &runs);
            for (r, got) in runs.iter().zip(&many) {
                assert_eq!(*got, m.predict(&disc, r.0, r.1));
            }
        }
    }

    #[test]
    fn a_limit_on_the_target_trails_its_ramp_by_the_lag_and_one_in_the_servo_caps_the_speed() {
        // a 0.6 rad step at 2 rad/s, limited both ways (the lag's own V_max far above):
        // - on the target, the command ramps for 300 ms and the lag follows the ramp 2DT·v
        //   behind (T = 20 ms, D = 1.2: 96 mrad) once its transient has passed;
        // - in the servo, the joint never turns faster than 2 rad/s, and it gets there sooner,
        //   as nothing trails a ramp
        // (tolerances: 1 mrad on the trail from 200 ms on, as the transient decays with the slow
        // pole (D − √(D² − 1))/T = 27 /s, to 0.5 mrad by then; 1e-9 rad/s on the speed,
        // rounding only)
        let disc = Discretisation::default();
        let m = MotorParams {
            v_max_rad_s: 50.0,
            delay_s: 0.0,
            ..motor()
        };
        let mut u = vec![0.0; 5];
        u.extend(vec![0.6; 60]);
        let run = |in_servo: bool| {
            JointModel {
                effects: EffectSet {
                    velocity_limit: Some(VelocityLimit {
                        enabled: true,
                        v_pos_rad_s: 2.0,
                        v_neg_rad_s: 2.0,
                        in_servo,
                    }),
                    ..Default::default()
                },
                ..JointModel::plain(m)
            }
            .predict(&disc, &u, 0.0)
        };
        let (target, servo) = (run(false), run(true));
        // the ramp starts with the step's first interval (tick 5 → 6); each 1 ms substep ramps
        // the target before the lag moves, so the lag runs one substep (2 mrad) of ramp ahead
        let trail = 2.0 * m.d * m.t_s * 2.0 - 2.0 * disc.substep;
        for k in 25..34 {
            let ramp = 2.0 * (k - 5) as f64 * disc.control_dt;
            assert!(
                (ramp - trail - target[k]).abs() < 1e-3,
                "tick {k}: {} against {}",
                target[k],
                ramp - trail
            );
        }
        for w in servo.windows(2) {
            assert!((w[1] - w[0]) / disc.control_dt <= 2.0 + 1e-9);
        }
        let first_within = |y: &[f64]| y.iter().position(|y| (y - 0.6).abs() < 0.01).unwrap();
        assert!(first_within(&servo) < first_within(&target));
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

    #[test]
    fn play_before_the_servo_and_dry_friction_leave_one_stick_band_on_steps_and_part_on_a_doublet()
    {
        // why the gap benchmark's doublets tell the two apart. A well-damped joint (D = 1.2,
        // no overshoot) with 0.02 rad of play before the servo, or with dry friction of half
        // that threshold: on a plain step both stop 0.01 short of the command. On a doublet
        // (one tick at twice the step, then the step) the play's target has come back across
        // its width and settles 0.01 above, while the braked joint arrives from below and stops
        // 0.01 short: the two part by the whole band. Tolerance 2e-3 rad: friction stops the
        // lag wherever its velocity first reverses inside the band.
        let disc = Discretisation::default();
        let model = |e: EffectSet| JointModel {
            effects: e,
            ..JointModel::plain(motor())
        };
        let play = model(EffectSet {
            backlash: Some(Backlash {
                enabled: true,
                width_rad: 0.02,
                after_motor: false,
            }),
            ..Default::default()
        });
        let friction = model(EffectSet {
            coulomb_friction: Some(crate::effects::CoulombFriction {
                enabled: true,
                torque_nm: 0.0,
                threshold_rad: Some(0.01),
            }),
            ..Default::default()
        });
        // from rest at 0.1 after a rise, a step up by 0.04 to 0.14
        let mut step = vec![0.1; 10];
        step.extend(vec![0.14; 50]);
        let mut doublet = step.clone();
        doublet[10] = 0.18;
        let (p, f) = (
            play.predict(&disc, &step, 0.09),
            friction.predict(&disc, &step, 0.09),
        );
        assert!((p[59] - 0.13).abs() < 2e-3, "play on a step: {}", p[59]);
        assert!((f[59] - 0.13).abs() < 2e-3, "friction on a step: {}", f[59]);
        let (p, f) = (
            play.predict(&disc, &doublet, 0.09),
            friction.predict(&disc, &doublet, 0.09),
        );
        assert!((p[59] - 0.15).abs() < 2e-3, "play on a doublet: {}", p[59]);
        assert!(
            (f[59] - 0.13).abs() < 2e-3,
            "friction on a doublet: {}",
            f[59]
        );
    }
}
