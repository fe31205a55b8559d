//! The world configuration: physics settings, robot, servos, actuator effects, ball and turf.
//!
//! The defaults live in `configs/world.toml`, embedded in the binary so that the command line
//! runs on a fresh machine without any path. Every struct denies unknown fields, and
//! [`WorldConfig::validate`] names the file and field of any bad value.

use crate::effects::EffectSet;
use crate::error::{Result, SimError};
use crate::joints::Joint;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The default world config, as shipped in `configs/world.toml`.
pub const DEFAULT_WORLD_TOML: &str = include_str!("../../configs/world.toml");
/// The project's NAO V5 robot description, as shipped in `configs/robot/nao_v5.urdf`.
pub const DEFAULT_URDF: &str = include_str!("../../configs/robot/nao_v5.urdf");
/// Name used in messages for the embedded default config.
pub const EMBEDDED_NAME: &str = "<embedded configs/world.toml>";

/// Physics stepping.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Physics step, s. Must divide the control cycle.
    pub dt_s: f64,
    /// Rapier solver substeps per physics step (`num_solver_iterations`).
    pub substeps: usize,
    /// Controller cycle, s (the NAO's DCM runs at 100 Hz).
    pub control_dt_s: f64,
    /// Gravity, m/s² (acts along −z).
    pub gravity_m_s2: f64,
    /// Armature (reflected rotor inertia) added to every hinge, kg·m².
    pub armature_kg_m2: f64,
    /// Rapier's `num_internal_stabilization_iterations` (0 stops the feet creeping).
    pub stabilization_iterations: usize,
    /// A finer physics step for the strike: taken for whole control cycles while a sole moves
    /// faster than `strike_sole_speed_m_s` within `strike_distance_m` of the ball (not once the
    /// kicked ball moves away from the sole faster than the sole follows), or while the ball
    /// touches the robot. Absent: `dt_s` throughout.
    #[serde(default)]
    pub strike_dt_s: Option<f64>,
    /// Sole speed that counts as striking, m/s.
    #[serde(default = "default_strike_speed")]
    pub strike_sole_speed_m_s: f64,
    /// Distance from a sole's origin to the ball centre within which a fast sole strikes, m.
    #[serde(default = "default_strike_distance")]
    pub strike_distance_m: f64,
}

fn default_strike_speed() -> f64 {
    0.3
}

fn default_strike_distance() -> f64 {
    0.3
}

/// Which kinematic model to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// All 24 hinges.
    Full,
    /// Arms and head merged into the torso at their stand-pose angles (12 leg hinges).
    Legs,
}

/// The robot.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// URDF path, relative to the config file's folder. `embedded` uses the shipped model.
    pub urdf: String,
    /// Kinematic model.
    pub model: ModelKind,
    /// Torso tilt beyond which the robot counts as fallen, degrees.
    pub fall_tilt_deg: f64,
    /// Friction coefficient of the soles.
    pub sole_friction: f64,
    /// Friction coefficient of the other robot shapes.
    pub body_friction: f64,
    /// Height of the soles above the ground at the start, m.
    pub start_clearance_m: f64,
    /// Stand pose, rad, by joint name; joints not listed are at 0.
    pub stand_pose_rad: BTreeMap<String, f64>,
}

/// Gains of one servo group.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoGains {
    /// Stiffness, N·m/rad.
    pub kp_nm_per_rad: f64,
    /// Damping, N·m·s/rad.
    pub kd_nms_per_rad: f64,
    /// Torque limit as a multiple of the URDF effort.
    pub torque_limit_factor: f64,
}

impl ServoGains {
    /// The first field out of range, with why: stiffness and the torque factor must be positive,
    /// damping at least 0, all finite.
    pub fn validate(&self) -> std::result::Result<(), (&'static str, String)> {
        for (f, v, zero_ok) in [
            ("kp_nm_per_rad", self.kp_nm_per_rad, false),
            ("kd_nms_per_rad", self.kd_nms_per_rad, true),
            ("torque_limit_factor", self.torque_limit_factor, false),
        ] {
            if !v.is_finite() || v < 0.0 || (!zero_ok && v == 0.0) {
                let want = if zero_ok {
                    "a finite number ≥ 0"
                } else {
                    "a positive finite number"
                };
                return Err((f, format!("must be {want}, got {v}")));
            }
        }
        Ok(())
    }
}

/// Servo gains per group, with optional per-joint overrides.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoConfig {
    /// Leg joints.
    pub leg: ServoGains,
    /// Head and arm joints.
    pub upper: ServoGains,
    /// Per-joint overrides, by joint name.
    #[serde(default)]
    pub joints: BTreeMap<String, ServoGains>,
}

/// Actuator and sensor effects.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    /// A joint without its own velocity limit uses the URDF's (symmetric).
    pub velocity_limit_from_urdf: bool,
    /// Effects of every joint.
    pub default: EffectSet,
    /// Per-joint effects, merged over `default`.
    #[serde(default)]
    pub joints: BTreeMap<String, EffectSet>,
}

/// IMU noise.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    /// Gyro noise, rad/s (standard deviation).
    pub gyro_noise_rad_s: f64,
    /// Accelerometer noise, m/s² (standard deviation).
    pub accel_noise_m_s2: f64,
    /// Orientation noise, rad (standard deviation).
    pub angle_noise_rad: f64,
}

/// The ball.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BallConfig {
    /// Diameter, m.
    pub diameter_m: f64,
    /// Mass, kg. The inertia is that of a thin shell, 2/3·m·r².
    pub mass_kg: f64,
    /// Friction coefficient of the ball surface.
    pub friction: f64,
    /// Restitution of the ball surface.
    pub restitution: f64,
    /// Friction of the ball's contacts with the robot (foot on ball); absent = the combination
    /// of the ball's and the robot part's coefficients.
    #[serde(default)]
    pub robot_friction: Option<f64>,
    /// Gap between the right sole's toe edge and the ball at the start, m.
    pub gap_to_toe_m: f64,
    /// Lateral offset of the ball from the right sole's centre line, m (+ is left).
    pub lateral_offset_m: f64,
    /// Speed below which the ball counts as still, m/s.
    pub rest_speed_m_s: f64,
    /// How long it must stay below that speed, s.
    pub rest_time_s: f64,
}

/// The turf.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurfConfig {
    /// Friction coefficient of the ground.
    pub friction: f64,
    /// Restitution of the ground.
    pub restitution: f64,
    /// Rolling resistance: a force c·m·g opposing the ball's horizontal velocity while it touches
    /// the ground.
    pub rolling_resistance: f64,
    /// Viscous drag: a force −c·m·v on the ball while it touches the ground, 1/s.
    pub viscous_drag_per_s: f64,
}

/// The whole world.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Physics stepping.
    pub physics: PhysicsConfig,
    /// The robot.
    pub robot: RobotConfig,
    /// Servos.
    pub servo: ServoConfig,
    /// Actuator and sensor effects.
    pub actuator: ActuatorConfig,
    /// IMU.
    pub imu: ImuConfig,
    /// Ball.
    pub ball: BallConfig,
    /// Turf.
    pub turf: TurfConfig,
    /// The ZMP estimator of the kick engine (absent: the defaults below).
    #[serde(default)]
    pub estimator: EstimatorConfig,
    /// Where the config came from (not part of the file).
    #[serde(skip)]
    pub source: ConfigSource,
}

/// Settings of the ZMP estimator (eq. 3–4 of the paper; `balance::zmp`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Tilt-correction gains P = (x from pitch, y from roll), m/rad: the COM estimate moves by
    /// P·(γ − φ), γ the expected and φ the IMU's torso orientation. The paper's (30, −30) is in
    /// mm/rad; here (0.030, −0.030).
    pub tilt_gain_m_per_rad: [f64; 2],
    /// γ from the estimator's own joint angles (forward kinematics, support sole flat) instead of
    /// an upright torso.
    #[serde(default)]
    pub expected_from_kinematics: bool,
    /// COM acceleration from the second difference of the estimated COM instead of the IMU's
    /// torso acceleration.
    #[serde(default)]
    pub com_accel_from_kinematics: bool,
    /// COM acceleration = the IMU's torso acceleration plus the COM's acceleration relative to the
    /// torso, from the estimator's angles and the IMU's orientation.
    #[serde(default)]
    pub com_accel_imu_plus_relative: bool,
    /// A whole-body ZMP (every link's COM and its acceleration) instead of the cart-table model.
    #[serde(default)]
    pub whole_body: bool,
    /// The kick engine balances with the motor-model estimate (the paper's setup; the shipped
    /// configs/motors.toml, or a `--model` file's motors) instead of the measured-angle one.
    #[serde(default)]
    pub balance_with_motor_model: bool,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            tilt_gain_m_per_rad: [0.030, -0.030],
            expected_from_kinematics: false,
            com_accel_from_kinematics: false,
            com_accel_imu_plus_relative: false,
            whole_body: false,
            balance_with_motor_model: false,
        }
    }
}

/// Where a config was read from, to resolve relative paths and name it in errors.
#[derive(Clone, Debug, Default)]
pub struct ConfigSource {
    /// The file, or `None` for the embedded default.
    pub path: Option<PathBuf>,
}

impl ConfigSource {
    /// The name to use in messages.
    pub fn name(&self) -> String {
        self.path
            .as_ref()
            .map_or_else(|| EMBEDDED_NAME.to_string(), |p| p.display().to_string())
    }
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self::embedded()
    }
}

impl WorldConfig {
    /// The shipped defaults.
    pub fn embedded() -> Self {
        Self::from_toml_str(DEFAULT_WORLD_TOML, ConfigSource::default())
            .expect("the embedded configs/world.toml is valid (checked by a test)")
    }

    /// Parses and validates a config from TOML text.
    pub fn from_toml_str(text: &str, source: ConfigSource) -> Result<Self> {
        let mut cfg: WorldConfig = toml::from_str(text).map_err(|e| SimError::ConfigParse {
            file: source.name(),
            message: e.to_string(),
        })?;
        cfg.source = source;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and validates a config file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(
            &text,
            ConfigSource {
                path: Some(path.to_path_buf()),
            },
        )
    }

    /// Where `robot.urdf` points: `None` for the shipped model, else the file, resolved against
    /// the config file's folder.
    fn urdf_path(&self) -> Option<PathBuf> {
        if self.robot.urdf == "embedded" {
            return None;
        }
        let base = match &self.source.path {
            Some(p) => p.parent().map(Path::to_path_buf).unwrap_or_default(),
            // The embedded config's relative paths point into the shipped configs/ folder.
            None if self.robot.urdf == "robot/nao_v5.urdf" => return None,
            None => PathBuf::from("."),
        };
        Some(base.join(&self.robot.urdf))
    }

    /// The text of the robot URDF and the name to report it by.
    pub fn urdf_text(&self) -> Result<(String, String)> {
        let Some(path) = self.urdf_path() else {
            return Ok((
                DEFAULT_URDF.to_string(),
                "<embedded configs/robot/nao_v5.urdf>".into(),
            ));
        };
        let text = std::fs::read_to_string(&path).map_err(|e| SimError::Urdf {
            file: path.display().to_string(),
            reason: format!(
                "cannot be read ({}robot.urdf = \"{}\", resolved against the config's folder; \
                 \"embedded\" is the shipped model): {e}",
                match &self.source.path {
                    Some(p) => format!("{}: ", p.display()),
                    None => String::new(),
                },
                self.robot.urdf
            ),
        })?;
        Ok((text, path.display().to_string()))
    }

    /// A copy to write beside a run's results: `robot.urdf` no longer relative to the folder of
    /// the file this config was read from (`embedded`, or an absolute path), so that the written
    /// file, passed back as `--world`, builds the same robot from wherever it is.
    pub fn portable(&self) -> Self {
        let mut c = self.clone();
        c.robot.urdf = match self.urdf_path() {
            None => "embedded".into(),
            Some(p) => std::path::absolute(&p).unwrap_or(p).display().to_string(),
        };
        c
    }

    /// The effects of one joint: the default set merged with the joint's entry.
    pub fn effects_for(&self, joint: Joint) -> EffectSet {
        match self.actuator.joints.get(joint.name()) {
            Some(j) => self.actuator.default.merged_with(j),
            None => self.actuator.default.clone(),
        }
    }

    /// The servo gains of one joint.
    pub fn gains_for(&self, joint: Joint) -> &ServoGains {
        self.servo
            .joints
            .get(joint.name())
            .unwrap_or(if joint.is_leg() {
                &self.servo.leg
            } else {
                &self.servo.upper
            })
    }

    /// Stand pose angle of a joint, rad.
    pub fn stand_angle(&self, joint: Joint) -> f64 {
        self.robot
            .stand_pose_rad
            .get(joint.name())
            .copied()
            .unwrap_or(0.0)
    }

    /// Number of physics steps per control cycle.
    pub fn steps_per_cycle(&self) -> usize {
        (self.physics.control_dt_s / self.physics.dt_s).round() as usize
    }

    /// Checks every value; the error names the file and the field.
    pub fn validate(&self) -> Result<()> {
        let file = self.source.name();
        let bad = |field: &str, reason: String| SimError::InvalidConfig {
            file: file.clone(),
            field: field.to_string(),
            reason,
        };
        let positive = |field: &str, v: f64| -> Result<()> {
            if !v.is_finite() || v <= 0.0 {
                return Err(bad(
                    field,
                    format!("must be a positive finite number, got {v}"),
                ));
            }
            Ok(())
        };
        let nonneg = |field: &str, v: f64| -> Result<()> {
            if !v.is_finite() || v < 0.0 {
                return Err(bad(field, format!("must be a finite number ≥ 0, got {v}")));
            }
            Ok(())
        };
        for (i, g) in self.estimator.tilt_gain_m_per_rad.iter().enumerate() {
            if !g.is_finite() {
                return Err(bad(
                    &format!("estimator.tilt_gain_m_per_rad[{i}]"),
                    format!("must be a finite number, got {g}"),
                ));
            }
        }
        if self.estimator.whole_body
            && (self.estimator.com_accel_from_kinematics
                || self.estimator.com_accel_imu_plus_relative)
        {
            return Err(bad(
                "estimator.whole_body",
                "the whole-body ZMP takes its own accelerations: turn com_accel_from_kinematics and com_accel_imu_plus_relative off".into(),
            ));
        }
        if self.estimator.com_accel_from_kinematics && self.estimator.com_accel_imu_plus_relative {
            return Err(bad(
                "estimator.com_accel_imu_plus_relative",
                "choose one COM acceleration: com_accel_from_kinematics is on too".into(),
            ));
        }
        let p = &self.physics;
        positive("physics.dt_s", p.dt_s)?;
        positive("physics.control_dt_s", p.control_dt_s)?;
        positive("physics.gravity_m_s2", p.gravity_m_s2)?;
        nonneg("physics.armature_kg_m2", p.armature_kg_m2)?;
        let ratio = p.control_dt_s / p.dt_s;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio.round() < 1.0 {
            return Err(bad(
                "physics.dt_s",
                format!(
                    "{} s does not divide the control cycle {} s",
                    p.dt_s, p.control_dt_s
                ),
            ));
        }
        if let Some(fine) = p.strike_dt_s {
            positive("physics.strike_dt_s", fine)?;
            let r = p.control_dt_s / fine;
            if (r - r.round()).abs() > 1e-9 || fine > p.dt_s {
                return Err(bad(
                    "physics.strike_dt_s",
                    format!(
                        "{fine} s must be at most dt_s ({} s) and divide the control cycle {} s",
                        p.dt_s, p.control_dt_s
                    ),
                ));
            }
            nonneg("physics.strike_sole_speed_m_s", p.strike_sole_speed_m_s)?;
            nonneg("physics.strike_distance_m", p.strike_distance_m)?;
        }
        if p.substeps == 0 || p.substeps > 64 {
            return Err(bad(
                "physics.substeps",
                format!("must be 1..=64, got {}", p.substeps),
            ));
        }
        let r = &self.robot;
        positive("robot.fall_tilt_deg", r.fall_tilt_deg)?;
        nonneg("robot.sole_friction", r.sole_friction)?;
        nonneg("robot.body_friction", r.body_friction)?;
        nonneg("robot.start_clearance_m", r.start_clearance_m)?;
        for (name, v) in &r.stand_pose_rad {
            if Joint::from_name(name).is_none() {
                return Err(bad(
                    &format!("robot.stand_pose_rad.{name}"),
                    "unknown joint".into(),
                ));
            }
            if !v.is_finite() {
                return Err(bad(
                    &format!("robot.stand_pose_rad.{name}"),
                    format!("must be finite, got {v}"),
                ));
            }
        }
        let check_gains = |field: &str, g: &ServoGains| -> Result<()> {
            g.validate()
                .map_err(|(f, why)| bad(&format!("{field}.{f}"), why))
        };
        check_gains("servo.leg", &self.servo.leg)?;
        check_gains("servo.upper", &self.servo.upper)?;
        for (name, g) in &self.servo.joints {
            if Joint::from_name(name).is_none() {
                return Err(bad(&format!("servo.joints.{name}"), "unknown joint".into()));
            }
            check_gains(&format!("servo.joints.{name}"), g)?;
        }
        self.actuator
            .default
            .validate()
            .map_err(|(f, reason)| bad(&format!("actuator.default.{f}"), reason))?;
        for (name, set) in &self.actuator.joints {
            if Joint::from_name(name).is_none() {
                return Err(bad(
                    &format!("actuator.joints.{name}"),
                    "unknown joint".into(),
                ));
            }
            set.validate()
                .map_err(|(f, reason)| bad(&format!("actuator.joints.{name}.{f}"), reason))?;
        }
        nonneg("imu.gyro_noise_rad_s", self.imu.gyro_noise_rad_s)?;
        nonneg("imu.accel_noise_m_s2", self.imu.accel_noise_m_s2)?;
        nonneg("imu.angle_noise_rad", self.imu.angle_noise_rad)?;
        let b = &self.ball;
        positive("ball.diameter_m", b.diameter_m)?;
        positive("ball.mass_kg", b.mass_kg)?;
        nonneg("ball.friction", b.friction)?;
        nonneg("ball.restitution", b.restitution)?;
        if let Some(f) = b.robot_friction {
            nonneg("ball.robot_friction", f)?;
        }
        nonneg("ball.gap_to_toe_m", b.gap_to_toe_m)?;
        if !b.lateral_offset_m.is_finite() {
            return Err(bad("ball.lateral_offset_m", "must be finite".into()));
        }
        positive("ball.rest_speed_m_s", b.rest_speed_m_s)?;
        positive("ball.rest_time_s", b.rest_time_s)?;
        let t = &self.turf;
        nonneg("turf.friction", t.friction)?;
        nonneg("turf.restitution", t.restitution)?;
        nonneg("turf.rolling_resistance", t.rolling_resistance)?;
        nonneg("turf.viscous_drag_per_s", t.viscous_drag_per_s)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_config_is_valid() {
        let cfg = WorldConfig::embedded();
        assert_eq!(cfg.steps_per_cycle(), 2);
        assert!(cfg.urdf_text().is_ok());
    }

    #[test]
    fn a_strike_step_that_does_not_divide_the_cycle_or_a_negative_foot_friction_is_named() {
        for (from, to, field) in [
            (
                "strike_dt_s = 0.0005",
                "strike_dt_s = 0.003",
                "physics.strike_dt_s",
            ),
            (
                "strike_dt_s = 0.0005",
                "strike_dt_s = 0.01",
                "physics.strike_dt_s",
            ),
            (
                "robot_friction = 0.3",
                "robot_friction = -0.2",
                "ball.robot_friction",
            ),
        ] {
            assert!(DEFAULT_WORLD_TOML.contains(from), "{from}");
            let text = DEFAULT_WORLD_TOML.replacen(from, to, 1);
            let err = WorldConfig::from_toml_str(&text, ConfigSource::default())
                .unwrap_err()
                .to_string();
            assert!(err.contains(field), "{to}: {err}");
        }
        // without the strike line the world steps at dt_s throughout
        let text = DEFAULT_WORLD_TOML.replacen("strike_dt_s = 0.0005", "", 1);
        let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
        assert_eq!(cfg.physics.strike_dt_s, None);
        assert_eq!(WorldConfig::embedded().physics.strike_dt_s, Some(0.0005));
    }

    #[test]
    fn unknown_field_is_named() {
        let text = DEFAULT_WORLD_TOML.replace("[physics]", "[physics]\nbogus_knob = 3");
        let err = WorldConfig::from_toml_str(&text, ConfigSource::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("bogus_knob"), "{err}");
        assert!(err.contains("embedded"), "{err}");
    }

    #[test]
    fn nan_gain_and_negative_delay_are_named() {
        let text = DEFAULT_WORLD_TOML.replacen("kp_nm_per_rad = 80.0", "kp_nm_per_rad = nan", 1);
        let err = WorldConfig::from_toml_str(&text, ConfigSource::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("servo.leg.kp_nm_per_rad"), "{err}");
        let text = DEFAULT_WORLD_TOML.replacen("delay_s = 0.03", "delay_s = -0.01", 1);
        let err = WorldConfig::from_toml_str(&text, ConfigSource::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("actuator.default.delay.delay_s"), "{err}");
    }

    #[test]
    fn a_non_finite_tilt_gain_or_two_com_accelerations_are_named_and_a_file_without_estimator_section_loads(
    ) {
        let text = DEFAULT_WORLD_TOML.replacen(
            "tilt_gain_m_per_rad = [0.030, -0.030]",
            "tilt_gain_m_per_rad = [inf, -0.030]",
            1,
        );
        let err = WorldConfig::from_toml_str(&text, ConfigSource::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("estimator.tilt_gain_m_per_rad[0]"), "{err}");
        let text = DEFAULT_WORLD_TOML
            .replacen(
                "com_accel_from_kinematics = false",
                "com_accel_from_kinematics = true",
                1,
            )
            .replacen(
                "com_accel_imu_plus_relative = false",
                "com_accel_imu_plus_relative = true",
                1,
            );
        let err = WorldConfig::from_toml_str(&text, ConfigSource::default())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("estimator.com_accel_imu_plus_relative"),
            "{err}"
        );
        let text = DEFAULT_WORLD_TOML
            .replacen("whole_body = false", "whole_body = true", 1)
            .replacen(
                "com_accel_from_kinematics = false",
                "com_accel_from_kinematics = true",
                1,
            );
        let err = WorldConfig::from_toml_str(&text, ConfigSource::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("estimator.whole_body"), "{err}");
        let text = DEFAULT_WORLD_TOML.replacen("whole_body = false", "whole_body = true", 1);
        assert!(WorldConfig::from_toml_str(&text, ConfigSource::default()).is_ok());
        // world files from before the [estimator] section keep working, with its defaults
        let start = DEFAULT_WORLD_TOML.find("[estimator]").unwrap();
        let end = DEFAULT_WORLD_TOML.find("[imu]").unwrap();
        let text = format!(
            "{}{}",
            &DEFAULT_WORLD_TOML[..start],
            &DEFAULT_WORLD_TOML[end..]
        );
        let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
        assert_eq!(cfg.estimator, EstimatorConfig::default());
    }

    #[test]
    fn per_joint_effects_merge_over_default() {
        let text = DEFAULT_WORLD_TOML.replacen(
            "\n[actuator.joints.LKneePitch]\n",
            "\n[actuator.joints.LKneePitch]\ndelay = { delay_s = 0.04 }\n",
            1,
        );
        let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
        assert_eq!(
            cfg.effects_for(Joint::LKneePitch).delay.unwrap().delay_s,
            0.04
        );
        assert_eq!(
            cfg.effects_for(Joint::RKneePitch).delay.unwrap().delay_s,
            0.03
        );
        assert!(cfg.effects_for(Joint::LKneePitch).quantisation.is_some());
    }

    #[test]
    fn a_portable_copy_of_a_config_builds_the_same_robot_from_another_folder() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::create_dir_all(a.join("robot")).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        // a config beside its own URDF copy, marked so that the copy is told from the shipped one
        let urdf = format!("{DEFAULT_URDF}\n<!-- copy -->\n");
        std::fs::write(a.join("robot/nao_v5.urdf"), &urdf).unwrap();
        std::fs::write(a.join("world.toml"), DEFAULT_WORLD_TOML).unwrap();
        let cfg = WorldConfig::from_file(&a.join("world.toml")).unwrap();
        assert_eq!(cfg.urdf_text().unwrap().0, urdf);
        // written elsewhere as it is, the relative path no longer finds the URDF
        let as_is = toml::to_string_pretty(&cfg).unwrap();
        std::fs::write(b.join("world.toml"), &as_is).unwrap();
        let err = WorldConfig::from_file(&b.join("world.toml"))
            .unwrap()
            .urdf_text()
            .unwrap_err()
            .to_string();
        assert!(err.contains("robot.urdf = \"robot/nao_v5.urdf\""), "{err}");
        // the portable copy does, and its text is the same URDF
        let portable = toml::to_string_pretty(&cfg.portable()).unwrap();
        std::fs::write(b.join("world.toml"), &portable).unwrap();
        let back = WorldConfig::from_file(&b.join("world.toml")).unwrap();
        assert_eq!(back.urdf_text().unwrap().0, urdf);
        // the embedded config's copy names the shipped model
        assert_eq!(WorldConfig::embedded().portable().robot.urdf, "embedded");
    }
}
