//! A hand-crafted kick as phases of cubic Bézier segments, the way B-Human's KickEngine
//! describes its kicks (`.kmc` files).
//!
//! Phase k runs for `duration` from the end of phase k−1 to its via point `tra2`, with `tra1` as
//! its second control point:
//! `p0 = end of the previous phase`, `p1 = p0 + (prev.tra2 − prev.tra1)·r`, `p2 = tra1`,
//! `p3 = tra2`, parameter u = elapsed/duration.
//!
//! With [`Continuity::C1`] (the default) r = dur_k/dur_{k−1}, which makes the velocity continuous
//! across phases for any via points. B-Human's KickEngine uses r = dur_{k−1}/dur_k
//! ([`Continuity::Bhuman`]); the two agree wherever the previous phase has tra1 = tra2. In the
//! sampled kickForwardFast (shared/reference/kicks) phase 2 has tra1 = (−10, −70, −230) ≠ tra2, and
//! B-Human's factor makes the foot's x velocity jump from −150 to −37.5 mm/s at t = 0.4 s.
//! Positions in the kick file are mm (the KickEngine's unit); this module works in metres.

use crate::error::{Result, SimError};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One phase as written in a kick file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseSpec {
    /// Duration, ms.
    pub duration_ms: f64,
    /// Second control point of the segment, mm.
    pub tra1_mm: [f64; 3],
    /// Via point reached at the end of the phase, mm.
    pub tra2_mm: [f64; 3],
    /// What the phase does (free text).
    #[serde(default)]
    pub role: String,
}

/// How the first tangent of a phase is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Continuity {
    /// Velocity-continuous: p1 = p0 + (prev.tra2 − prev.tra1)·dur_k/dur_{k−1}.
    #[default]
    C1,
    /// B-Human KickEngine's rule: p1 = p0 + (prev.tra2 − prev.tra1)·dur_{k−1}/dur_k.
    Bhuman,
}

/// A Bézier kick file (`configs/kicks/*.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BezierKickSpec {
    /// Name of the kick.
    pub name: String,
    /// Where it comes from.
    #[serde(default)]
    pub source: String,
    /// Kick foot for which the positions are written (`left` or `right`).
    pub foot: String,
    /// Frame of the positions.
    #[serde(default)]
    pub frame: String,
    /// Kick-foot position at the start, mm.
    pub origin_mm: [f64; 3],
    /// Tangent rule between phases.
    #[serde(default)]
    pub continuity: Continuity,
    /// The phases in order.
    pub phase: Vec<PhaseSpec>,
}

/// The shipped forward kick (`configs/kicks/bezier_forward.toml`).
pub const DEFAULT_BEZIER_KICK: &str = include_str!("../../../configs/kicks/bezier_forward.toml");

#[derive(Clone, Debug, PartialEq)]
struct Segment {
    start: f64,
    duration: f64,
    p: [Vector3<f64>; 4],
}

/// A Bézier kick ready to sample, in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct BezierKick {
    /// The specification it was built from.
    pub spec: BezierKickSpec,
    segments: Vec<Segment>,
}

fn mm(v: [f64; 3]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2]) * 1e-3
}

impl BezierKick {
    /// Builds the curve; `file` names the source in errors.
    pub fn from_spec(spec: BezierKickSpec, file: &str) -> Result<Self> {
        let bad = |field: String, reason: String| SimError::InvalidConfig {
            file: file.into(),
            field,
            reason,
        };
        if spec.phase.is_empty() {
            return Err(bad(
                "phase".into(),
                "a kick needs at least one phase".into(),
            ));
        }
        if spec.foot != "left" && spec.foot != "right" {
            return Err(bad(
                "foot".into(),
                format!("must be `left` or `right`, got `{}`", spec.foot),
            ));
        }
        if spec.origin_mm.iter().any(|x| !x.is_finite()) {
            return Err(bad("origin_mm".into(), "must be finite".into()));
        }
        let mut segments: Vec<Segment> = Vec::new();
        let mut start = 0.0;
        let origin = mm(spec.origin_mm);
        for (i, ph) in spec.phase.iter().enumerate() {
            if !(ph.duration_ms.is_finite() && ph.duration_ms > 0.0) {
                return Err(bad(
                    format!("phase[{i}].duration_ms"),
                    format!("must be positive, got {}", ph.duration_ms),
                ));
            }
            if ph
                .tra1_mm
                .iter()
                .chain(ph.tra2_mm.iter())
                .any(|x| !x.is_finite())
            {
                return Err(bad(
                    format!("phase[{i}]"),
                    "via points must be finite".into(),
                ));
            }
            let dur = ph.duration_ms * 1e-3;
            let p0 = segments.last().map_or(origin, |s| s.p[3]);
            let p1 = match segments.last() {
                Some(prev) => {
                    let r = match spec.continuity {
                        Continuity::C1 => dur / prev.duration,
                        Continuity::Bhuman => prev.duration / dur,
                    };
                    p0 + (prev.p[3] - prev.p[2]) * r
                }
                None => p0,
            };
            segments.push(Segment {
                start,
                duration: dur,
                p: [p0, p1, mm(ph.tra1_mm), mm(ph.tra2_mm)],
            });
            start += dur;
        }
        Ok(BezierKick { spec, segments })
    }

    /// Parses a kick file's text.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self> {
        let spec: BezierKickSpec = toml::from_str(text).map_err(|e| SimError::ConfigParse {
            file: file.into(),
            message: e.to_string(),
        })?;
        Self::from_spec(spec, file)
    }

    /// Reads a kick file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The shipped forward kick.
    pub fn default_forward() -> Self {
        Self::from_toml_str(
            DEFAULT_BEZIER_KICK,
            "<embedded configs/kicks/bezier_forward.toml>",
        )
        .expect("the shipped kick file is valid (checked by a test)")
    }

    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.start + s.duration)
    }

    /// Start and end time of each phase, s.
    pub fn phase_times(&self) -> Vec<(f64, f64)> {
        self.segments
            .iter()
            .map(|s| (s.start, s.start + s.duration))
            .collect()
    }

    /// Position (m) and velocity (m/s) at time t (clamped to the kick's duration).
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let t = t.clamp(0.0, self.duration());
        let seg = self
            .segments
            .iter()
            .find(|s| t < s.start + s.duration - 1e-9) // a boundary instant belongs to the next phase
            .unwrap_or_else(|| self.segments.last().expect("non-empty"));
        let u = ((t - seg.start) / seg.duration).clamp(0.0, 1.0);
        let [p0, p1, p2, p3] = seg.p;
        let v = 1.0 - u;
        let pos = p0 * v * v * v + p1 * 3.0 * v * v * u + p2 * 3.0 * v * u * u + p3 * u * u * u;
        let dpos = ((p1 - p0) * 3.0 * v * v + (p2 - p1) * 6.0 * v * u + (p3 - p2) * 3.0 * u * u)
            / seg.duration;
        (pos, dpos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_kick_parses() {
        let k = BezierKick::default_forward();
        assert_eq!(k.spec.phase.len(), 6);
        assert!((k.duration() - 1.8).abs() < 1e-12);
    }

    #[test]
    fn zero_duration_phase_is_rejected_with_its_field() {
        let text = DEFAULT_BEZIER_KICK.replacen("duration_ms = 300", "duration_ms = 0", 1);
        let e = BezierKick::from_toml_str(&text, "k.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("k.toml") && e.contains("phase[0].duration_ms"),
            "{e}"
        );
    }
}
