//! Localising a residual: where in a joint's data the model's error sits. Each feature is the
//! RMS (degrees) of the residual over the ticks of one condition, so a person (and the evidence
//! line) can see whether the error comes after steps, at reversals, in one direction, at steady
//! state, and whether it is a constant or proportional to the command.

use super::fit::Segment;
use serde::Serialize;

/// The measured features of one joint's residual.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Features {
    /// RMS over all ticks, deg.
    pub all_deg: f64,
    /// Within 0.25 s after a command step (a jump of more than 0.5° in one tick), deg.
    pub transient_deg: f64,
    /// Within 0.2 s after the command reverses direction, deg.
    pub reversal_deg: f64,
    /// Where the command has held still for 0.3 s or more, deg.
    pub steady_deg: f64,
    /// Where the joint moves faster than half its fastest recorded speed, deg.
    pub high_velocity_deg: f64,
    /// While the joint moves in the positive direction (> 0.2 rad/s), deg.
    pub moving_pos_deg: f64,
    /// While it moves in the negative direction, deg.
    pub moving_neg_deg: f64,
    /// Mean residual at steady state, deg (a constant offset shows here).
    pub steady_mean_deg: f64,
    /// Slope of the steady-state residual over the command, deg per rad (a gain error).
    pub proportional_deg_per_rad: f64,
    /// Fraction of the sum of squares at steady state that the offset and slope explain.
    pub steady_explained: f64,
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64)
            .sqrt()
            .to_degrees()
    }
}

/// Features of residuals `res` (measured − predicted, rad) of segments `segs` at `dt` per tick.
pub fn features(segs: &[Segment], res: &[Vec<f64>], dt: f64) -> Features {
    let (mut all, mut tr, mut rev, mut st, mut hv, mut mp, mut mn) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut steady_pairs: Vec<(f64, f64)> = vec![];
    let vmax = segs
        .iter()
        .flat_map(|s| s.measured.windows(2).map(|w| ((w[1] - w[0]) / dt).abs()))
        .fold(0.0f64, f64::max);
    let (n_tr, n_rev, n_st) = (
        (0.25 / dt).round() as usize,
        (0.2 / dt).round() as usize,
        (0.3 / dt).round() as usize,
    );
    for (s, r) in segs.iter().zip(res) {
        let mut since_step = usize::MAX;
        let mut since_rev = usize::MAX;
        let mut still = 0usize;
        let mut last_dir = 0.0f64;
        for i in 1..s.command.len().min(r.len()) {
            let du = s.command[i] - s.command[i - 1];
            if du.abs() > 0.5f64.to_radians() {
                since_step = 0;
            } else {
                since_step = since_step.saturating_add(1);
            }
            if du.abs() > 1e-5 {
                let dir = du.signum();
                if last_dir != 0.0 && dir != last_dir {
                    since_rev = 0;
                } else {
                    since_rev = since_rev.saturating_add(1);
                }
                last_dir = dir;
                still = 0;
            } else {
                since_rev = since_rev.saturating_add(1);
                still += 1;
            }
            let e = r[i];
            all.push(e);
            if since_step < n_tr {
                tr.push(e);
            }
            if since_rev < n_rev {
                rev.push(e);
            }
            if still >= n_st {
                st.push(e);
                steady_pairs.push((s.command[i], e));
            }
            let v = (s.measured[i] - s.measured[i - 1]) / dt;
            if vmax > 0.0 && v.abs() > 0.5 * vmax {
                hv.push(e);
            }
            if v > super::fit::MOVING_RAD_S {
                mp.push(e);
            } else if v < -super::fit::MOVING_RAD_S {
                mn.push(e);
            }
        }
    }
    let mut f = Features {
        all_deg: rms(&all),
        transient_deg: rms(&tr),
        reversal_deg: rms(&rev),
        steady_deg: rms(&st),
        high_velocity_deg: rms(&hv),
        moving_pos_deg: rms(&mp),
        moving_neg_deg: rms(&mn),
        ..Default::default()
    };
    if steady_pairs.len() > 2 {
        let n = steady_pairs.len() as f64;
        let mu = steady_pairs.iter().map(|p| p.0).sum::<f64>() / n;
        let me = steady_pairs.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = steady_pairs.iter().map(|p| (p.0 - mu).powi(2)).sum();
        let sxy: f64 = steady_pairs.iter().map(|p| (p.0 - mu) * (p.1 - me)).sum();
        let slope = if sxx > 1e-12 { sxy / sxx } else { 0.0 };
        let ss: f64 = steady_pairs.iter().map(|p| p.1 * p.1).sum();
        let left: f64 = steady_pairs
            .iter()
            .map(|p| (p.1 - me - slope * (p.0 - mu)).powi(2))
            .sum();
        f.steady_mean_deg = me.to_degrees();
        f.proportional_deg_per_rad = slope.to_degrees();
        f.steady_explained = if ss > 0.0 { 1.0 - left / ss } else { 0.0 };
    }
    f
}

impl Features {
    /// The condition where the residual is largest relative to the whole, as words.
    pub fn summary(&self) -> String {
        let mut parts = [
            (self.transient_deg, "after steps"),
            (self.reversal_deg, "at reversals"),
            (self.steady_deg, "at steady state"),
            (self.high_velocity_deg, "at high velocity"),
        ];
        parts.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut s = format!(
            "residual {:.2}° overall, {:.2}° {}",
            self.all_deg, parts[0].0, parts[0].1
        );
        let (p, n) = (self.moving_pos_deg, self.moving_neg_deg);
        if p.max(n) > 1.5 * p.min(n) && p.max(n) > 0.2 {
            s += &format!(
                ", {:.2}° moving {} vs {:.2}°",
                p.max(n),
                if p > n { "up" } else { "down" },
                p.min(n)
            );
        }
        if self.steady_explained > 0.5 {
            s += &format!(
                ", steady-state mean {:+.2}° slope {:+.1}°/rad",
                self.steady_mean_deg, self.proportional_deg_per_rad
            );
        }
        s
    }
}
