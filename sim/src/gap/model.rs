//! The model under test: the motor model (PT2 parameters per joint) plus the actuator effects
//! and the turf's ball coefficients, in one file that both the gap workflow and the simulator
//! read (`nao-kick gap --model`, `nao-kick --model` for every simulating command).
//!
//! ```toml
//! source = "where the values come from"
//! [motors.LKneePitch]          # the motor model (configs/motors.toml's fields)
//! T_s = 0.019
//! D = 1.5
//! K = 1.0
//! v_max_rad_s = 38.8
//! delay_s = 0.03
//! [actuator]                   # the world's [actuator] section, unchanged
//! velocity_limit_from_urdf = true
//! [actuator.default]
//! delay = { delay_s = 0.03 }
//! [actuator.joints.LKneePitch]
//! velocity_limit = { v_pos_rad_s = 38.8, v_neg_rad_s = 38.8 }
//! [turf]                       # the world's ball-on-turf coefficients
//! rolling_resistance = 0.102
//! viscous_drag_per_s = 0.0
//! [servo.LKneePitch]           # optional: a joint's simulated servo (the world's gains otherwise)
//! kp_nm_per_rad = 72.4
//! kd_nms_per_rad = 0.95
//! torque_limit_factor = 3.0
//! ```
//!
//! `servo` holds the gains the gap workflow calibrated for the recorded joints' simulated servos
//! (its multibody term, "How it works" in the README). The simulator puts them over the world's
//! `[servo]` gains, as `[servo.joints.NAME]` of a world config would.
//!
//! A joint's working model ([`JointModel`]) is its motor parameters with the merged effects on
//! top. A symmetric velocity-limit effect is the motor's V_max (folded into it when read, written
//! back as the effect so that the simulator runs the same limit); an asymmetric one stays an
//! effect.

use crate::config::{ActuatorConfig, ServoGains, WorldConfig};
use crate::effects::{EffectSet, VelocityLimit};
use crate::error::{Result, SimError};
use crate::joints::Joint;
use crate::motor::chain::JointModel;
use crate::motor::model::{default_motor_params, MotorParams};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The ball-on-turf part of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurfModel {
    /// Rolling-resistance coefficient: a rolling ball decelerates at coefficient·g.
    pub rolling_resistance: f64,
    /// Viscous drag, 1/s: the ball's speed also decays as exp(−c·t).
    #[serde(default)]
    pub viscous_drag_per_s: f64,
}

/// A model file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Free text: where the model comes from.
    #[serde(default)]
    pub source: String,
    /// Motor-model parameters by joint name.
    pub motors: BTreeMap<String, MotorParams>,
    /// Actuator and sensor effects, as in the world config.
    pub actuator: ActuatorConfig,
    /// Ball on turf.
    pub turf: TurfModel,
    /// Simulated servo gains by joint name, over the world's (none: the world's own).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub servo: BTreeMap<String, ServoGains>,
}

impl ModelFile {
    /// The shipped model: configs/motors.toml and the actuator and turf sections of
    /// configs/world.toml.
    pub fn default_model() -> ModelFile {
        Self::from_world(&WorldConfig::embedded(), &default_motor_params())
    }

    /// A model from a world config and motor parameters.
    pub fn from_world(cfg: &WorldConfig, motors: &BTreeMap<Joint, MotorParams>) -> ModelFile {
        ModelFile {
            source: "configs/motors.toml + configs/world.toml [actuator] and [turf]".into(),
            motors: motors
                .iter()
                .map(|(j, p)| (j.name().to_string(), *p))
                .collect(),
            actuator: cfg.actuator.clone(),
            turf: TurfModel {
                rolling_resistance: cfg.turf.rolling_resistance,
                viscous_drag_per_s: cfg.turf.viscous_drag_per_s,
            },
            servo: BTreeMap::new(),
        }
    }

    /// Parses and checks a model file; errors name the file and field.
    pub fn parse(text: &str, file: &str) -> Result<ModelFile> {
        let m: ModelFile = toml::from_str(text).map_err(|e| SimError::ConfigParse {
            file: file.into(),
            message: e.to_string(),
        })?;
        let bad = |field: String, reason: String| SimError::InvalidConfig {
            file: file.into(),
            field,
            reason,
        };
        for (name, p) in &m.motors {
            if Joint::from_name(name).is_none() {
                return Err(bad(format!("motors.{name}"), "unknown joint".into()));
            }
            if !p.is_valid() {
                return Err(bad(
                    format!("motors.{name}"),
                    format!("T_s, D, v_max_rad_s must be positive and delay_s in [0, 1] s: {p:?}"),
                ));
            }
        }
        m.actuator
            .default
            .validate()
            .map_err(|(f, r)| bad(format!("actuator.default.{f}"), r))?;
        for (name, e) in &m.actuator.joints {
            if Joint::from_name(name).is_none() {
                return Err(bad(
                    format!("actuator.joints.{name}"),
                    "unknown joint".into(),
                ));
            }
            e.validate()
                .map_err(|(f, r)| bad(format!("actuator.joints.{name}.{f}"), r))?;
        }
        for (name, g) in &m.servo {
            if Joint::from_name(name).is_none() {
                return Err(bad(format!("servo.{name}"), "unknown joint".into()));
            }
            g.validate()
                .map_err(|(f, why)| bad(format!("servo.{name}.{f}"), why))?;
        }
        for (f, v) in [
            ("turf.rolling_resistance", m.turf.rolling_resistance),
            ("turf.viscous_drag_per_s", m.turf.viscous_drag_per_s),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(bad(f.into(), format!("must be finite and ≥ 0, got {v}")));
            }
        }
        Ok(m)
    }

    /// Reads a model file.
    pub fn load(path: &Path) -> Result<ModelFile> {
        let text = std::fs::read_to_string(path).map_err(|e| SimError::Io {
            path: path.into(),
            source: e,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The model as read from `file`: its `source` names the file first, then what the file
    /// says of itself, so that a report and the model written from it say which file was tested.
    pub fn read_from(mut self, file: &str) -> ModelFile {
        self.source = if self.source.trim().is_empty() {
            file.to_string()
        } else {
            format!("{file} ({})", self.source)
        };
        self
    }

    /// TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("plain data serialises")
    }

    /// The merged effects of one joint.
    pub fn effects_for(&self, j: Joint) -> EffectSet {
        match self.actuator.joints.get(j.name()) {
            Some(e) => self.actuator.default.merged_with(e),
            None => self.actuator.default.clone(),
        }
    }

    /// The working model of one joint; an error when the file has no motor parameters for it.
    pub fn joint_model(&self, j: Joint) -> Result<JointModel> {
        let mut motor = *self.motors.get(j.name()).ok_or_else(|| {
            SimError::InvalidInput(format!(
                "the model has no motor parameters for {} (add [motors.{}])",
                j.name(),
                j.name()
            ))
        })?;
        let mut effects = self.effects_for(j).in_force();
        if let Some(v) = effects.velocity_limit.clone() {
            if v.v_pos_rad_s == v.v_neg_rad_s {
                motor.v_max_rad_s = v.v_pos_rad_s;
                effects.velocity_limit = None;
            }
        } else {
            effects.velocity_limit = None;
        }
        // the dead time in force is one number: keep the motor's in step with the effect
        motor.delay_s = JointModel {
            effects: effects.clone(),
            ..JointModel::plain(motor)
        }
        .delay_s();
        Ok(JointModel {
            effects,
            ..JointModel::plain(motor)
        })
    }

    /// Writes a joint's working model back: motor parameters, and the joint's effect entry as
    /// what differs from the default set (an effect the default has and the joint lacks is
    /// written switched off).
    pub fn set_joint_model(&mut self, j: Joint, m: &JointModel) {
        let mut motor = m.motor;
        motor.delay_s = m.delay_s();
        self.motors.insert(j.name().to_string(), motor);
        let mut e = m.effects.clone();
        if e.velocity_limit.is_none() {
            e.velocity_limit = Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: motor.v_max_rad_s,
                v_neg_rad_s: motor.v_max_rad_s,
                in_servo: false,
            });
        }
        let d = &self.actuator.default;
        macro_rules! diff {
            ($f:ident) => {
                match (&e.$f, &d.$f) {
                    (a, b) if a == b => None,
                    (Some(a), _) => Some(a.clone()),
                    (None, Some(b)) => {
                        let mut off = b.clone();
                        off.enabled = false;
                        Some(off)
                    }
                    (None, None) => None,
                }
            };
        }
        let entry = EffectSet {
            delay: diff!(delay),
            velocity_limit: diff!(velocity_limit),
            backlash: diff!(backlash),
            coulomb_friction: diff!(coulomb_friction),
            sensor_offset: diff!(sensor_offset),
            gain: diff!(gain),
            quantisation: diff!(quantisation),
            noise: diff!(noise),
        };
        if entry == EffectSet::default() {
            self.actuator.joints.remove(j.name());
        } else {
            self.actuator.joints.insert(j.name().to_string(), entry);
        }
    }

    /// Gives joint `j` the actuator velocity limit it has in `input` (its own entry, or none, so
    /// that the default set's or the URDF's applies), leaving the motor model's V_max as it is.
    /// The two are one number in a [`JointModel`], but in the simulator the actuator's limit caps
    /// how fast the servo's target may move, ahead of its PD lag and torque limits, while the
    /// motor model's V_max shapes a lag fitted to the readings: on the simulator's own data it
    /// comes out near half the limit the data were recorded with.
    pub fn keep_velocity_limit_of(&mut self, j: Joint, input: &ModelFile) {
        let v = input
            .actuator
            .joints
            .get(j.name())
            .and_then(|e| e.velocity_limit.clone());
        let entry = self
            .actuator
            .joints
            .entry(j.name().to_string())
            .or_default();
        entry.velocity_limit = v;
        if *entry == EffectSet::default() {
            self.actuator.joints.remove(j.name());
        }
    }

    /// The world config with this model's actuator effects and turf coefficients.
    pub fn apply_to_world(&self, cfg: &WorldConfig) -> WorldConfig {
        let mut c = cfg.clone();
        c.actuator = self.actuator.clone();
        c.turf.rolling_resistance = self.turf.rolling_resistance;
        c.turf.viscous_drag_per_s = self.turf.viscous_drag_per_s;
        for (name, g) in &self.servo {
            c.servo.joints.insert(name.clone(), g.clone());
        }
        c
    }

    /// The motor parameters by joint.
    pub fn motor_params(&self) -> BTreeMap<Joint, MotorParams> {
        self.motors
            .iter()
            .filter_map(|(n, p)| Joint::from_name(n).map(|j| (j, *p)))
            .collect()
    }

    /// The same model without any dead time (the paper's starting point: a model that does not
    /// know commands take 30 ms to show).
    pub fn without_dead_time(&self) -> ModelFile {
        let mut m = self.clone();
        m.actuator.default.delay = None;
        for e in m.actuator.joints.values_mut() {
            e.delay = None;
        }
        for p in m.motors.values_mut() {
            p.delay_s = 0.0;
        }
        m.source = format!("{} — dead time removed", self.source);
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_model_round_trips_through_its_file() {
        let m = ModelFile::default_model();
        let back = ModelFile::parse(&m.to_toml(), "x.toml").unwrap();
        assert_eq!(m, back);
        let k = m.joint_model(Joint::LKneePitch).unwrap();
        assert!((k.delay_s() - 0.03).abs() < 1e-12);
        assert!(
            k.effects.velocity_limit.is_none(),
            "symmetric limit folded into V_max"
        );
        assert!((k.motor.v_max_rad_s - 38.82).abs() < 1e-9);
    }

    #[test]
    fn a_models_servo_gains_round_trip_and_are_the_simulated_robots() {
        let mut m = ModelFile::default_model();
        let cfg = WorldConfig::embedded();
        assert!(
            !m.to_toml().contains("[servo"),
            "no section when the world's gains stand"
        );
        let mut g = cfg.servo.leg.clone();
        g.kp_nm_per_rad *= 0.8;
        g.kd_nms_per_rad *= 1.3;
        m.servo.insert("LKneePitch".into(), g.clone());
        let back = ModelFile::parse(&m.to_toml(), "x.toml").unwrap();
        assert_eq!(back, m);
        let w = back.apply_to_world(&cfg);
        assert_eq!(w.gains_for(Joint::LKneePitch), &g);
        assert_eq!(
            w.gains_for(Joint::RKneePitch),
            &cfg.servo.leg,
            "others keep the world's"
        );
        // bad gains are refused, naming the field
        for (from, to, field) in [
            ("[servo.LKneePitch]", "[servo.LKneeRoll]", "servo.LKneeRoll"),
            (
                "kp_nm_per_rad = 64.0",
                "kp_nm_per_rad = nan",
                "servo.LKneePitch.kp_nm_per_rad",
            ),
            (
                "kd_nms_per_rad = 1.3",
                "kd_nms_per_rad = -1.0",
                "servo.LKneePitch.kd_nms_per_rad",
            ),
        ] {
            let text = m.to_toml();
            assert!(text.contains(from), "{from} in {text}");
            let err = ModelFile::parse(&text.replace(from, to), "m.toml")
                .unwrap_err()
                .to_string();
            assert!(err.contains(field) && err.contains("m.toml"), "{err}");
        }
    }

    #[test]
    fn a_model_read_from_a_file_names_the_file_before_its_own_source() {
        let m = ModelFile::default_model();
        let read = m.clone().read_from("runs/gap/model.toml");
        assert_eq!(
            read.source,
            format!("runs/gap/model.toml ({})", m.source),
            "the file, then what it says of itself"
        );
        assert_eq!(read.motors, m.motors, "only the source changes");
        let mut bare = m;
        bare.source = " ".into();
        assert_eq!(bare.read_from("m.toml").source, "m.toml");
    }

    #[test]
    fn a_working_model_leaves_out_the_effects_its_file_switches_off() {
        let mut m = ModelFile::default_model();
        let e = m
            .actuator
            .joints
            .entry(Joint::LKneePitch.name().to_string())
            .or_default();
        e.sensor_offset = Some(crate::effects::SensorOffset {
            enabled: false,
            offset_rad: 0.3,
        });
        e.backlash = Some(crate::effects::Backlash {
            enabled: false,
            width_rad: 0.02,
            after_motor: false,
        });
        let back = ModelFile::parse(&m.to_toml(), "x.toml").unwrap();
        let k = back.joint_model(Joint::LKneePitch).unwrap();
        assert!(k.effects.sensor_offset.is_none() && k.effects.backlash.is_none());
        assert_eq!(
            k,
            ModelFile::default_model()
                .joint_model(Joint::LKneePitch)
                .unwrap()
        );
    }

    #[test]
    fn writing_a_joint_back_keeps_the_file_loadable_by_the_world() {
        let mut m = ModelFile::default_model();
        let mut k = m.joint_model(Joint::LKneePitch).unwrap();
        k.effects.backlash = Some(crate::effects::Backlash {
            enabled: true,
            width_rad: 0.02,
            after_motor: true,
        });
        k.motor.t_s = 0.025;
        m.set_joint_model(Joint::LKneePitch, &k);
        let back = ModelFile::parse(&m.to_toml(), "x.toml").unwrap();
        assert_eq!(back.joint_model(Joint::LKneePitch).unwrap(), k);
        let cfg = back.apply_to_world(&WorldConfig::embedded());
        let play = cfg.effects_for(Joint::LKneePitch).backlash.unwrap();
        assert_eq!((play.width_rad, play.after_motor), (0.02, true));
        let mut w = crate::World::new(&cfg).unwrap();
        w.control_step(&w.stand_pose().clone()).unwrap();
    }

    #[test]
    fn model_file_errors_name_the_field() {
        let error_of = |m: &ModelFile| {
            ModelFile::parse(&m.to_toml(), "bad.toml")
                .unwrap_err()
                .to_string()
        };
        let mut m = ModelFile::default_model();
        m.turf.rolling_resistance = -1.0;
        let e = error_of(&m);
        assert!(
            e.contains("bad.toml") && e.contains("turf.rolling_resistance"),
            "{e}"
        );
        let t = ModelFile::default_model()
            .to_toml()
            .replace("[motors.LKneePitch]", "[motors.LKnee]");
        let e = ModelFile::parse(&t, "bad.toml").unwrap_err().to_string();
        assert!(e.contains("motors.LKnee"), "{e}");
        // a dead time of 1e300 s (it once reached the ZMP estimator's buffer and aborted there)
        let mut m = ModelFile::default_model();
        m.motors.get_mut("LKneePitch").unwrap().delay_s = 1e300;
        let e = error_of(&m);
        assert!(
            e.contains("motors.LKneePitch") && e.contains("delay_s in [0, 1] s"),
            "{e}"
        );
    }
}
