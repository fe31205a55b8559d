//! A kick whose foot path is a DMP (imitated from a hand-crafted kick, or learned), and its kick
//! file: DMP settings, basis, weights and boundary states, written as TOML.
//!
//! As in the paper, the DMP covers the kick up to the end of the strike: its goal g is where the
//! foot is when the strike ends and its goal velocity ġ is the foot's velocity there (the kick's
//! speed). The way back (retract, set down) is a chain of quintic segments from wherever the DMP
//! ended to fixed via points, each reached at rest. A [`KickContext`] adapts the kick without
//! retraining: the goal moves with the ball, and the goal velocity scales with the requested kick
//! speed (through the DMP's A factor).

use super::bezier::BezierKick;
use super::dmp::{Demonstration, Dmp, DmpSettings};
use super::kick_engine::KickTrajectory;
use super::quintic::Quintic;
use crate::error::{Result, SimError};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One segment of the way back: reach `to_m` at rest after `duration_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReturnPhase {
    /// Duration, s.
    pub duration_s: f64,
    /// Target, m (right-foot kick, support-foot frame): the offset from the kick's start, or for
    /// a follow-through the displacement from where the DMP ended.
    pub to_m: [f64; 3],
    /// A follow-through: `to_m` is a displacement from the DMP's end that scales with the
    /// context's kick speed (the foot runs out as far as its speed carries it).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub follow_through: bool,
}

/// A DMP kick file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpKickFile {
    /// Name.
    pub name: String,
    /// Where the weights come from (imitation of which kick, or which optimisation run).
    pub source: String,
    /// The DMP (m, s): foot-ankle offsets in the support-foot frame, for a right-foot kick, from
    /// the start to the end of the strike.
    pub dmp: Dmp,
    /// The way back after the strike.
    #[serde(default, rename = "return")]
    pub return_phases: Vec<ReturnPhase>,
}

/// How a kick is adapted to the situation, without retraining.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KickContext {
    /// Ball displacement from its nominal place (x forward, y left; for a right-foot kick), m:
    /// the DMP goal moves by the same amount.
    pub ball_offset_m: [f64; 2],
    /// Requested kick speed as a fraction of the demonstrated one: the goal velocity is scaled.
    pub speed: f64,
}

impl Default for KickContext {
    fn default() -> Self {
        KickContext {
            ball_offset_m: [0.0, 0.0],
            speed: 1.0,
        }
    }
}

impl KickContext {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !self.ball_offset_m.iter().all(|v| v.is_finite())
            || self.ball_offset_m.iter().any(|v| v.abs() > 0.15)
        {
            return Err(SimError::InvalidInput(format!(
                "context ball offset {:?} m is out of reach (|offset| ≤ 0.15 m per axis)",
                self.ball_offset_m
            )));
        }
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 2.0) {
            return Err(SimError::InvalidInput(format!(
                "context speed {} must be in (0, 2]",
                self.speed
            )));
        }
        Ok(())
    }
}

/// A DMP rolled out at the control cycle, used as a kick trajectory.
#[derive(Clone, Debug)]
pub struct DmpKick {
    /// The file it came from.
    pub file: DmpKickFile,
    /// The context it was rolled out for.
    pub context: KickContext,
    samples: Vec<Vector3<f64>>,
    strike_end: usize,
    dt: f64,
}

impl DmpKick {
    /// Rolls the DMP out once (demonstrated goal and goal velocity).
    pub fn new(file: DmpKickFile) -> Result<Self> {
        Self::with_context(file, KickContext::default())
    }

    /// Rolls the DMP out for a context: goal moved by the ball offset, goal velocity × speed.
    pub fn with_context(file: DmpKickFile, context: KickContext) -> Result<Self> {
        context.validate()?;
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
        for (i, r) in file.return_phases.iter().enumerate() {
            if !(r.duration_s.is_finite() && r.duration_s > 0.0)
                || !r.to_m.iter().all(|v| v.is_finite())
            {
                return Err(SimError::InvalidInput(format!(
                    "return phase {i}: duration must be positive and the target finite"
                )));
            }
        }
        let mut e = dmp.start();
        if context != KickContext::default() {
            let mut goal = dmp.goal.clone();
            goal[0] += context.ball_offset_m[0];
            goal[1] += context.ball_offset_m[1];
            e.set_goal(&goal)?;
            let gd: Vec<f64> = dmp
                .goal_velocity
                .iter()
                .map(|v| v * context.speed)
                .collect();
            e.set_goal_velocity(&gd)?;
        }
        let dt = dmp.settings.dt_s;
        let r = dmp.rollout(&mut e, dmp.tau);
        let mut samples: Vec<Vector3<f64>> = r
            .iter()
            .map(|s| Vector3::new(s.1[0], s.1[1], s.1[2]))
            .collect();
        let strike_end = samples.len() - 1;
        // the way back, from the DMP's end state (acceleration from the last two velocities)
        let last = &r[r.len() - 1];
        let prev = &r[r.len().saturating_sub(2)];
        let mut state: Vec<(f64, f64, f64)> = (0..3)
            .map(|k| (last.1[k], last.2[k], (last.2[k] - prev.2[k]) / dt))
            .collect();
        for ph in &file.return_phases {
            let to: Vec<f64> = if ph.follow_through {
                (0..3)
                    .map(|k| state[k].0 + ph.to_m[k] * context.speed)
                    .collect()
            } else {
                ph.to_m.to_vec()
            };
            let q: Vec<Quintic> = (0..3)
                .map(|k| Quintic::new(0.0, ph.duration_s, state[k], (to[k], 0.0, 0.0)))
                .collect();
            let n = (ph.duration_s / dt).round().max(1.0) as usize;
            for i in 1..=n {
                let t = (i as f64 * dt).min(ph.duration_s);
                samples.push(Vector3::new(q[0].eval(t).0, q[1].eval(t).0, q[2].eval(t).0));
            }
            state = (0..3).map(|k| (to[k], 0.0, 0.0)).collect();
        }
        if samples.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(SimError::InvalidInput(
                "the kick DMP's rollout is not finite".into(),
            ));
        }
        Ok(DmpKick {
            dt,
            samples,
            strike_end,
            file,
            context,
        })
    }

    /// Imitates a Bézier kick. The DMP learns the foot offsets from the start to the moment of
    /// greatest forward foot speed in the phase whose role is "strike" (where the foot meets the
    /// ball; the whole kick if no phase is a strike), sampled at the DMP's cycle, so its goal
    /// velocity is the strike's speed. The rest of the strike (the follow-through) and the phases
    /// after it become the return via points.
    pub fn imitate(kick: &BezierKick, settings: &DmpSettings) -> Result<Self> {
        let times = kick.phase_times();
        let strike = kick.spec.phase.iter().position(|p| p.role == "strike");
        let dt = settings.dt_s;
        let n_end = match strike {
            Some(i) => {
                let (a, b) = times[i];
                let (k0, k1) = ((a / dt).round() as usize, (b / dt).round() as usize);
                (k0..=k1)
                    .max_by(|x, y| {
                        kick.sample(*x as f64 * dt)
                            .1
                            .x
                            .total_cmp(&kick.sample(*y as f64 * dt).1.x)
                    })
                    .unwrap_or(k1)
            }
            None => (kick.duration() / dt).round() as usize,
        };
        let (p0, _) = kick.sample(0.0);
        let mut demo = Demonstration {
            yd: Some(Vec::new()),
            ..Default::default()
        };
        for k in 0..=n_end {
            let t = k as f64 * dt;
            let (p, v) = kick.sample(t);
            demo.t.push(t);
            demo.y.push((p - p0).iter().copied().collect());
            demo.yd
                .as_mut()
                .expect("set")
                .push(v.iter().copied().collect());
        }
        let dmp = Dmp::imitate(&demo, settings)?;
        let t_contact = n_end as f64 * dt;
        let return_phases = match strike {
            Some(i) => {
                let mut v = Vec::new();
                let t_end = times[i].1;
                if t_end - t_contact > 1e-9 {
                    let d = kick.sample(t_end).0 - kick.sample(t_contact).0;
                    v.push(ReturnPhase {
                        duration_s: t_end - t_contact,
                        to_m: [d.x, d.y, d.z],
                        follow_through: true,
                    });
                }
                for (a, b) in &times[i + 1..] {
                    let d = kick.sample(*b).0 - p0;
                    v.push(ReturnPhase {
                        duration_s: b - a,
                        to_m: [d.x, d.y, d.z],
                        follow_through: false,
                    });
                }
                v
            }
            None => Vec::new(),
        };
        Self::new(DmpKickFile {
            name: format!("{}_dmp", kick.spec.name),
            source: format!(
                "imitation of {} (DMP up to the strike's fastest point)",
                kick.spec.name
            ),
            dmp,
            return_phases,
        })
    }

    /// Reads a DMP kick file.
    pub fn from_file(path: &Path) -> Result<Self> {
        Self::from_file_with_context(path, KickContext::default())
    }

    /// Reads a DMP kick file and rolls it out for a context.
    pub fn from_file_with_context(path: &Path, context: KickContext) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.into(),
            source,
        })?;
        let f: DmpKickFile = toml::from_str(&text).map_err(|e| SimError::ConfigParse {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::with_context(f, context)
    }

    /// The kick file's TOML text.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(&self.file)
            .map_err(|e| SimError::InvalidInput(format!("cannot write the kick file: {e}")))
    }

    /// Time at which the DMP part (the strike) ends, s.
    pub fn strike_end_s(&self) -> f64 {
        self.strike_end as f64 * self.dt
    }

    /// The foot offset and velocity at the end of the strike (m, m/s).
    pub fn strike_end_state(&self) -> (Vector3<f64>, Vector3<f64>) {
        let i = self.strike_end;
        let v = if i > 0 {
            (self.samples[i] - self.samples[i - 1]) / self.dt
        } else {
            Vector3::zeros()
        };
        (self.samples[i] - self.samples[0], v)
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
        // 5 mm: the strike's sharp corners are smoothed by the basis; the way back is a chain of
        // quintics through the Bézier's phase ends, not its curves, so it is held to 15 mm
        assert!(worst < 0.015, "imitation error {worst} m");
        let mut worst_strike: f64 = 0.0;
        for i in 0..=(k.strike_end_s() / 0.01).round() as usize {
            let t = i as f64 * 0.01;
            let (p, _) = bez.sample(t);
            let (p0, _) = bez.sample(0.0);
            worst_strike = worst_strike.max((k.offset(t) - (p - p0)).norm());
        }
        assert!(
            worst_strike < 0.005,
            "imitation error up to the strike's end {worst_strike} m"
        );
        let text = k.to_toml().unwrap();
        let back: DmpKickFile = toml::from_str(&text).unwrap();
        assert_eq!(back.dmp, k.file.dmp);
    }

    fn imitated() -> DmpKick {
        let bez = BezierKick::from_toml_str(
            include_str!("../../../configs/kicks/sim_forward.toml"),
            "sim_forward",
        )
        .unwrap();
        DmpKick::imitate(
            &bez,
            &DmpSettings {
                n_weights: 30,
                final_phase: 0.1,
                ..Default::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn the_imitated_dmp_ends_mid_strike_with_the_strike_speed_as_goal_velocity() {
        let k = imitated();
        let gd = &k.file.dmp.goal_velocity;
        // the fastest point of the 120 ms strike over 165 mm: well above the mean 1.4 m/s
        assert!(gd[0] > 1.4, "goal velocity {gd:?}");
        let (_, v) = k.strike_end_state();
        // the rollout's own end velocity (backward difference over one 10 ms cycle) within 10 %
        assert!(
            (v.x - gd[0]).abs() < 0.1 * gd[0],
            "rollout end velocity {v:?} vs goal velocity {gd:?}"
        );
        assert!(!k.file.return_phases.is_empty());
    }

    #[test]
    fn a_context_moves_the_goal_with_the_ball_and_scales_the_goal_velocity() {
        let k = imitated();
        let (p1, v1) = k.strike_end_state();
        let c = KickContext {
            ball_offset_m: [0.04, -0.03],
            speed: 1.0,
        };
        let moved = DmpKick::with_context(k.file.clone(), c).unwrap();
        let (p2, _) = moved.strike_end_state();
        // the DMP converges onto its (moved) goal: 1 mm
        assert!(
            (p2 - p1 - Vector3::new(0.04, -0.03, 0.0)).norm() < 1e-3,
            "{p1:?} → {p2:?}"
        );
        let slow = DmpKick::with_context(
            k.file.clone(),
            KickContext {
                speed: 0.5,
                ..Default::default()
            },
        )
        .unwrap();
        let (p3, v3) = slow.strike_end_state();
        assert!((p3 - p1).norm() < 1e-3);
        // backward-difference velocity at the end: within 10 % of half the original
        assert!((v3.x - 0.5 * v1.x).abs() < 0.1 * v1.x, "{v1:?} → {v3:?}");
        // both return to the start at rest
        assert!(
            moved.offset(moved.duration()).norm() < 1e-9
                && slow.offset(slow.duration()).norm() < 1e-9
        );
    }

    #[test]
    fn an_out_of_range_context_is_an_error() {
        let k = imitated();
        for c in [
            KickContext {
                ball_offset_m: [f64::NAN, 0.0],
                speed: 1.0,
            },
            KickContext {
                ball_offset_m: [0.5, 0.0],
                speed: 1.0,
            },
            KickContext {
                ball_offset_m: [0.0, 0.0],
                speed: 0.0,
            },
            KickContext {
                ball_offset_m: [0.0, 0.0],
                speed: -1.0,
            },
        ] {
            let e = DmpKick::with_context(k.file.clone(), c)
                .unwrap_err()
                .to_string();
            assert!(e.contains("context"), "{e}");
        }
    }
}
