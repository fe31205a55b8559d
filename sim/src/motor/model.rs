//! The paper's motor model: a second-order lag with a velocity limit behind a dead time,
//!
//! `T² ÿ + 2 D T ẏ + y = K u`,  |ẏ| ≤ V_max,
//!
//! where u is the command and y the angle the sensor reports. Discretised with the internal
//! state x = T ẏ (as B-Human's predictor does) and integrated in substeps of `h`:
//! `x += h/T (K u − y − 2 D x)`, `ẏ = clamp(x/T, ±V_max)`, `x = T ẏ`, `y += h ẏ`.
//! B-Human's code clamps only positive velocities; this model clamps both directions.
//!
//! Dead time follows the convention of the simulator's actuators (`effects.rs`): `delay_s` is
//! the time from a command's tick to the first reading that can show it, so the command drives
//! the lag from `delay_s − control_dt` after its tick.

use serde::{Deserialize, Serialize};

/// Parameters of one joint's motor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Time constant T, s.
    #[serde(rename = "T_s")]
    pub t_s: f64,
    /// Damping D.
    #[serde(rename = "D")]
    pub d: f64,
    /// Steady-state gain K.
    #[serde(default = "one", rename = "K")]
    pub k: f64,
    /// Velocity limit, rad/s.
    pub v_max_rad_s: f64,
    /// Dead time, s.
    pub delay_s: f64,
    /// Load compliance of the position servo, rad per N·m: under a static load torque τ on the
    /// joint the servo settles at the command plus τ·compliance (1/stiffness). 0 (the paper's
    /// model) ignores the load. The ZMP estimator applies it to the support leg, with the load
    /// of the ground reaction it estimates; the step-response model of the motor fits and of the
    /// gap workflow (no load) does not use it.
    #[serde(default, skip_serializing_if = "crate::effects::is_zero")]
    pub compliance_rad_per_nm: f64,
}

fn one() -> f64 {
    1.0
}

impl MotorParams {
    /// B-Human's fitted real-NAO leg values (values.md): T = 0.019 s, D = 1.5, K = 1, 30 ms.
    pub fn bhuman_leg(v_max_rad_s: f64) -> Self {
        MotorParams {
            t_s: 0.019,
            d: 1.5,
            k: 1.0,
            v_max_rad_s,
            delay_s: 0.03,
            compliance_rad_per_nm: 0.0,
        }
    }

    /// Whether every parameter is usable (positive T, D, V; a delay in [0, 1] s; finite K).
    pub fn is_valid(&self) -> bool {
        self.t_s.is_finite()
            && self.t_s > 0.0
            && self.d.is_finite()
            && self.d > 0.0
            && self.k.is_finite()
            && self.v_max_rad_s > 0.0
            && !self.v_max_rad_s.is_nan()
            && self.delay_s.is_finite()
            && self.delay_s >= 0.0
            // as the actuator's delay effect: a second is 100 control cycles of buffer
            && self.delay_s <= 1.0
            && self.compliance_rad_per_nm.is_finite()
            && self.compliance_rad_per_nm >= 0.0
    }
}

/// The model's integration settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Discretisation {
    /// Control cycle, s.
    pub control_dt: f64,
    /// Integration substep, s (divides the cycle).
    pub substep: f64,
}

impl Default for Discretisation {
    fn default() -> Self {
        Discretisation {
            control_dt: 0.01,
            substep: 0.001,
        }
    }
}

/// The lag's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorState {
    /// Angle, rad.
    pub y: f64,
    /// x = T·ẏ.
    pub x: f64,
}

impl MotorState {
    /// At rest at `y`.
    pub fn at_rest(y: f64) -> Self {
        MotorState { y, x: 0.0 }
    }

    /// Velocity, rad/s.
    pub fn velocity(&self, p: &MotorParams) -> f64 {
        self.x / p.t_s
    }
}

/// Advances the lag by `dt` under input `u` in substeps of about `h`.
#[inline]
pub fn advance(p: &MotorParams, s: &mut MotorState, u: f64, dt: f64, h: f64) {
    let n = ((dt / h).round() as usize).max(1);
    let h = dt / n as f64;
    let inv_t = 1.0 / p.t_s;
    for _ in 0..n {
        s.x += h * inv_t * (p.k * u - s.y - 2.0 * p.d * s.x);
        let v = (s.x * inv_t).clamp(-p.v_max_rad_s, p.v_max_rad_s);
        s.x = v * p.t_s;
        s.y += h * v;
    }
}

/// Predicted readings m(0..N) for commands u(0..N) sent at each tick, starting at rest at `y0`
/// (commands before tick 0 are taken as holding still at `y0`).
pub fn simulate(p: &MotorParams, disc: &Discretisation, commands: &[f64], y0: f64) -> Vec<f64> {
    // the effect chain without effects is exactly this model (tested in `chain`)
    super::chain::JointModel::plain(*p).predict(disc, commands, y0)
}

/// Predicts the reading `ahead` ticks after tick i from the readings up to i and the commands up
/// to i: the lag starts at the measured angle with the measured velocity and is driven by the
/// commands that reach the motor in those ticks. One prediction per tick (NaN for the first two).
pub fn predict_ahead(
    p: &MotorParams,
    disc: &Discretisation,
    commands: &[f64],
    measured: &[f64],
    ahead: usize,
) -> Vec<f64> {
    let n = commands.len().min(measured.len());
    let transport = (p.delay_s - disc.control_dt).max(0.0);
    let lag = (transport / disc.control_dt).round() as isize;
    let mut out = vec![f64::NAN; n];
    for i in 2..n {
        let v = (measured[i] - measured[i - 2]) / (2.0 * disc.control_dt);
        let mut s = MotorState {
            y: measured[i],
            x: v.clamp(-p.v_max_rad_s, p.v_max_rad_s) * p.t_s,
        };
        for j in 1..=ahead {
            // the step from tick i+j−1 to i+j is driven by the command of tick i+j−1−lag
            let k = (i + j) as isize - 1 - lag;
            let u = if k < 0 {
                commands[0]
            } else {
                commands[(k as usize).min(i)]
            };
            advance(p, &mut s, u, disc.control_dt, disc.substep);
        }
        out[i] = s.y;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_motor_file_parses_with_every_leg_joint() {
        let p = default_motor_params();
        assert_eq!(p.len(), 12, "{:?}", p.keys());
        assert!(p.values().all(|m| m.is_valid()));
    }

    #[test]
    fn the_shipped_fit_of_the_simulated_robot_parses_and_differs_from_the_real_nao_values() {
        let p = MotorFile::parse(
            include_str!("../../../configs/motors_sim.toml"),
            "configs/motors_sim.toml",
        )
        .unwrap();
        // eleven leg motors: `motor fit` fits the shared HipYawPitch once
        assert_eq!(p.len(), 11, "{:?}", p.keys());
        assert!(p.values().all(|m| m.is_valid()));
        // the simulator's PD servos are less damped than B-Human's real-NAO fit (D = 1.5)
        assert!(p.values().all(|m| m.d < 1.2), "{p:?}");
    }

    #[test]
    fn a_step_shows_after_the_dead_time_and_settles_at_k_u() {
        let p = MotorParams {
            t_s: 0.02,
            d: 1.0,
            k: 0.9,
            v_max_rad_s: 100.0,
            delay_s: 0.03,
            compliance_rad_per_nm: 0.0,
        };
        let mut u = vec![0.0; 100];
        u.iter_mut().skip(10).for_each(|x| *x = 0.5);
        let m = simulate(&p, &Discretisation::default(), &u, 0.0);
        assert_eq!(m[12], 0.0);
        assert!(m[13] > 0.0);
        assert!((m[99] - 0.45).abs() < 1e-6);
    }

    #[test]
    fn the_velocity_limit_caps_the_slope() {
        let p = MotorParams {
            t_s: 0.005,
            d: 0.7,
            k: 1.0,
            v_max_rad_s: 1.0,
            delay_s: 0.01,
            compliance_rad_per_nm: 0.0,
        };
        let u = vec![1.0; 50];
        let m = simulate(&p, &Discretisation::default(), &u, 0.0);
        for w in m.windows(2) {
            assert!(w[1] - w[0] <= 0.01 + 1e-12);
        }
    }
}

/// A motor-parameter file (`configs/motors.toml`, or written by `nao-kick motor fit`):
/// `[joints.NAME]` tables of [`MotorParams`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorFile {
    /// Free text: where the values come from.
    #[serde(default)]
    pub source: String,
    /// Parameters by joint name.
    pub joints: std::collections::BTreeMap<String, MotorParams>,
}

/// The shipped real-NAO starting values.
pub const DEFAULT_MOTORS_TOML: &str = include_str!("../../../configs/motors.toml");

/// The shipped motor parameters (`configs/motors.toml`), parsed once per process.
pub fn default_motor_params() -> std::collections::BTreeMap<crate::joints::Joint, MotorParams> {
    static PARSED: std::sync::OnceLock<
        std::collections::BTreeMap<crate::joints::Joint, MotorParams>,
    > = std::sync::OnceLock::new();
    PARSED
        .get_or_init(|| {
            MotorFile::parse(DEFAULT_MOTORS_TOML, "configs/motors.toml (embedded)")
                .expect("the shipped motors.toml is valid (tested)")
        })
        .clone()
}

impl MotorFile {
    /// Parses and checks a motor file.
    pub fn parse(
        text: &str,
        file: &str,
    ) -> crate::error::Result<std::collections::BTreeMap<crate::joints::Joint, MotorParams>> {
        let f: MotorFile =
            toml::from_str(text).map_err(|e| crate::error::SimError::ConfigParse {
                file: file.into(),
                message: e.to_string(),
            })?;
        let mut out = std::collections::BTreeMap::new();
        for (name, p) in f.joints {
            let j = crate::joints::Joint::from_name(&name).ok_or_else(|| {
                crate::error::SimError::InvalidConfig {
                    file: file.into(),
                    field: format!("joints.{name}"),
                    reason: "unknown joint".into(),
                }
            })?;
            if !p.is_valid() {
                return Err(crate::error::SimError::InvalidConfig {
                    file: file.into(),
                    field: format!("joints.{name}"),
                    reason: format!(
                        "T_s, D, v_max_rad_s must be positive and delay_s in [0, 1] s: {p:?}"
                    ),
                });
            }
            out.insert(j, p);
        }
        Ok(out)
    }

    /// TOML text for a parameter set.
    pub fn to_toml(
        source: &str,
        params: &std::collections::BTreeMap<crate::joints::Joint, MotorParams>,
    ) -> String {
        let f = MotorFile {
            source: source.into(),
            joints: params
                .iter()
                .map(|(j, p)| (j.name().to_string(), *p))
                .collect(),
        };
        toml::to_string_pretty(&f).expect("plain data serialises")
    }
}
