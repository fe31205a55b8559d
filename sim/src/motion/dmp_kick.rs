//! A kick whose foot path is a DMP (imitated from a hand-crafted kick, or learned), and its kick
//! file: DMP settings, basis, weights and boundary states, written as TOML.

use super::bezier::BezierKick;
use super::dmp::{Demonstration, Dmp, DmpSettings};
use super::kick_engine::KickTrajectory;
use crate::error::{Result, SimError};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A DMP kick file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpKickFile {
    /// Name.
    pub name: String,
    /// Where the weights come from (imitation of which kick, or which optimisation run).
    pub source: String,
    /// The DMP (m, s): foot-ankle offsets in the support-foot frame, for a right-foot kick.
    pub dmp: Dmp,
}

/// A DMP rolled out at the control cycle, used as a kick trajectory.
#[derive(Clone, Debug)]
pub struct DmpKick {
    /// The file it came from.
    pub file: DmpKickFile,
    samples: Vec<Vector3<f64>>,
    dt: f64,
}

impl DmpKick {
    /// Rolls the DMP out once (demonstrated goal and goal velocity).
    pub fn new(file: DmpKickFile) -> Result<Self> {
        let dmp = &file.dmp;
        if dmp.dims() != 3 {
            return Err(SimError::InvalidInput(format!(
                "a kick DMP needs 3 dimensions, got {}",
                dmp.dims()
            )));
        }
        dmp.settings.validate()?;
        if dmp.flat_weights().iter().any(|w| !w.is_finite()) {
            return Err(SimError::InvalidInput(
                "kick DMP weights must be finite".into(),
            ));
        }
        let mut e = dmp.start();
        let r = dmp.rollout(&mut e, dmp.tau);
        let samples = r
            .iter()
            .map(|s| Vector3::new(s.1[0], s.1[1], s.1[2]))
            .collect::<Vec<_>>();
        if samples.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(SimError::InvalidInput(
                "the kick DMP's rollout is not finite".into(),
            ));
        }
        Ok(DmpKick {
            dt: dmp.settings.dt_s,
            samples,
            file,
        })
    }

    /// Imitates a Bézier kick (its foot offsets sampled at the DMP's cycle).
    pub fn imitate(kick: &BezierKick, settings: &DmpSettings) -> Result<Self> {
        let n = (kick.duration() / settings.dt_s).round() as usize;
        let (p0, _) = kick.sample(0.0);
        let mut demo = Demonstration {
            yd: Some(Vec::new()),
            ..Default::default()
        };
        for k in 0..=n {
            let t = k as f64 * settings.dt_s;
            let (p, v) = kick.sample(t);
            demo.t.push(t);
            demo.y.push((p - p0).iter().copied().collect());
            demo.yd
                .as_mut()
                .expect("set")
                .push(v.iter().copied().collect());
        }
        let dmp = Dmp::imitate(&demo, settings)?;
        Self::new(DmpKickFile {
            name: format!("{}_dmp", kick.spec.name),
            source: format!("imitation of {}", kick.spec.name),
            dmp,
        })
    }

    /// Reads a DMP kick file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.into(),
            source,
        })?;
        let f: DmpKickFile = toml::from_str(&text).map_err(|e| SimError::ConfigParse {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::new(f)
    }

    /// The kick file's TOML text.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(&self.file)
            .map_err(|e| SimError::InvalidInput(format!("cannot write the kick file: {e}")))
    }
}

impl KickTrajectory for DmpKick {
    fn duration(&self) -> f64 {
        (self.samples.len() - 1) as f64 * self.dt
    }
    fn offset(&self, t: f64) -> Vector3<f64> {
        let x = (t / self.dt).clamp(0.0, (self.samples.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.samples.len() - 2);
        let w = x - i as f64;
        self.samples[i] * (1.0 - w) + self.samples[i + 1] * w - self.samples[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_imitated_kick_follows_the_bezier_kick_and_round_trips_through_its_file() {
        let bez = BezierKick::from_toml_str(
            include_str!("../../../configs/kicks/sim_forward.toml"),
            "sim_forward",
        )
        .unwrap();
        let k = DmpKick::imitate(
            &bez,
            &DmpSettings {
                n_weights: 60,
                final_phase: 0.1,
                ..Default::default()
            },
        )
        .unwrap();
        let mut worst: f64 = 0.0;
        for i in 0..=180 {
            let t = i as f64 * 0.01;
            let (p, _) = bez.sample(t);
            let (p0, _) = bez.sample(0.0);
            worst = worst.max((k.offset(t) - (p - p0)).norm());
        }
        // 5 mm: the strike's sharp corners are smoothed by the basis
        assert!(worst < 0.005, "imitation error {worst} m");
        let text = k.to_toml().unwrap();
        let back: DmpKickFile = toml::from_str(&text).unwrap();
        assert_eq!(back.dmp, k.file.dmp);
    }
}
