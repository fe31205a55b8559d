//! The gap workflow on ball data: positions after a kick, `trial,time_s,x_m,y_m` at 100 Hz from
//! the moment the ball leaves the foot.
//!
//! The model is the turf's: a rolling ball slows at `rolling_resistance`·g against its velocity
//! and its speed decays at `viscous_drag_per_s`; it rolls straight. Each trial's start (position
//! and velocity) comes from a quadratic fit to its first 10 samples (0.1 s), so the prediction
//! depends on the turf model alone. Catalogue: `rolling_resistance` (`coefficient`) and
//! `viscous_drag` (`coefficient_per_s`).

use super::fit::lag1_autocorrelation;
use super::model::ModelFile;
use super::{Calibration, Finding, GapOptions, Report, Rmse};
use crate::error::{Result, SimError};
use crate::io::{data_error, CsvData};
use crate::world::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Gravity the model assumes, m/s².
pub const G: f64 = 9.81;

/// One ball trial.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BallTrial {
    /// Trial id.
    pub id: u64,
    /// Times, s.
    pub time: Vec<f64>,
    /// Positions, m.
    pub x: Vec<f64>,
    /// Positions, m.
    pub y: Vec<f64>,
}

/// A ball recording.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BallRecording {
    /// Trials in file order.
    pub trials: Vec<BallTrial>,
}

impl BallRecording {
    /// Parses `trial,time_s,x_m,y_m`; errors name the file and line.
    pub fn parse(text: &str, file: &str) -> Result<BallRecording> {
        let mut csv = CsvData::new(text, file)?;
        let col = |name: &str| csv.require(name, "trial,time_s,x_m,y_m");
        let (ct, cs, cx, cy) = (col("trial")?, col("time_s")?, col("x_m")?, col("y_m")?);
        let mut rec = BallRecording::default();
        let mut index: BTreeMap<u64, usize> = BTreeMap::new();
        for r in csv.rows() {
            let r = r?;
            let id = r.trial(ct)?;
            let (t, x, y) = (
                r.number(cs, "time_s")?,
                r.number(cx, "x_m")?,
                r.number(cy, "y_m")?,
            );
            let k = *index.entry(id).or_insert_with(|| {
                rec.trials.push(BallTrial {
                    id,
                    ..Default::default()
                });
                rec.trials.len() - 1
            });
            let tr = &mut rec.trials[k];
            if let Some(p) = tr.time.last() {
                if t <= *p {
                    return Err(r.error(format!(
                        "column `time_s`: {t} does not increase in trial {id} (previous {p})"
                    )));
                }
            }
            tr.time.push(t);
            tr.x.push(x);
            tr.y.push(y);
        }
        for tr in &rec.trials {
            if tr.time.len() < 12 {
                return Err(data_error(
                    file,
                    0,
                    format!(
                        "trial {} has {} samples; the start state needs the first 10 and a prediction more",
                        tr.id,
                        tr.time.len()
                    ),
                ));
            }
        }
        Ok(rec)
    }

    /// The recording as a reader of its CSV sees it (written and parsed back).
    pub fn as_written(&self) -> Result<BallRecording> {
        BallRecording::parse(&self.to_csv(), "ball data (as written to CSV)")
    }

    /// The CSV text.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("trial,time_s,x_m,y_m\n");
        for tr in &self.trials {
            for i in 0..tr.time.len() {
                let _ = writeln!(
                    s,
                    "{},{:.3},{:.6},{:.6}",
                    tr.id, tr.time[i], tr.x[i], tr.y[i]
                );
            }
        }
        s
    }
}

/// Start position and velocity from a quadratic least-squares fit to the first samples.
fn start_state(tr: &BallTrial, n: usize) -> ([f64; 2], [f64; 2]) {
    let n = n.min(tr.time.len());
    let t0 = tr.time[0];
    // normal equations of p = a + b t + c t² per axis
    let mut m = [[0.0f64; 3]; 3];
    let mut rx = [0.0f64; 3];
    let mut ry = [0.0f64; 3];
    for i in 0..n {
        let t = tr.time[i] - t0;
        let phi = [1.0, t, t * t];
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += phi[a] * phi[b];
            }
            rx[a] += phi[a] * tr.x[i];
            ry[a] += phi[a] * tr.y[i];
        }
    }
    let solve = |r: [f64; 3]| -> [f64; 3] {
        let mat = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
        mat.lu()
            .solve(&nalgebra::Vector3::new(r[0], r[1], r[2]))
            .map_or([r[0] / n as f64, 0.0, 0.0], |v| [v[0], v[1], v[2]])
    };
    let (x, y) = (solve(rx), solve(ry));
    ([x[0], y[0]], [x[1], y[1]])
}

/// Distance rolled after `t` seconds from speed `v0` (m, m/s).
fn rolled(v0: f64, t: f64, c_rr: f64, c_v: f64) -> f64 {
    let a = c_rr * G;
    if c_v > 1e-9 {
        let k = a / c_v;
        // v(t) = (v0 + k) e^{−ct} − k, stops at t* = ln((v0 + k)/k)/c
        let t_stop = if a > 0.0 {
            ((v0 + k) / k).ln() / c_v
        } else {
            f64::INFINITY
        };
        let tt = t.min(t_stop);
        (v0 + k) * (1.0 - (-c_v * tt).exp()) / c_v - k * tt
    } else if a > 0.0 {
        let tt = t.min(v0 / a);
        v0 * tt - 0.5 * a * tt * tt
    } else {
        v0 * t
    }
}

/// Predicted positions of a trial.
pub fn predict(tr: &BallTrial, c_rr: f64, c_v: f64) -> Vec<[f64; 2]> {
    let (p0, v0) = start_state(tr, 10);
    let speed = (v0[0] * v0[0] + v0[1] * v0[1]).sqrt();
    let dir = if speed > 0.0 {
        [v0[0] / speed, v0[1] / speed]
    } else {
        [1.0, 0.0]
    };
    tr.time
        .iter()
        .map(|t| {
            let s = rolled(speed, t - tr.time[0], c_rr, c_v);
            [p0[0] + dir[0] * s, p0[1] + dir[1] * s]
        })
        .collect()
}

fn sse(trials: &[&BallTrial], c_rr: f64, c_v: f64) -> (f64, usize) {
    let (mut s, mut n) = (0.0, 0);
    for tr in trials {
        let p = predict(tr, c_rr, c_v);
        for i in 1..p.len() {
            s += (p[i][0] - tr.x[i]).powi(2) + (p[i][1] - tr.y[i]).powi(2);
        }
        n += p.len() - 1;
    }
    (s, n)
}

fn residual_series(trials: &[&BallTrial], c_rr: f64, c_v: f64) -> Vec<Vec<f64>> {
    trials
        .iter()
        .map(|tr| {
            let p = predict(tr, c_rr, c_v);
            // the along-track error carries the signal
            (0..p.len())
                .map(|i| ((tr.x[i] - p[i][0]).powi(2) + (tr.y[i] - p[i][1]).powi(2)).sqrt())
                .collect()
        })
        .collect()
}

/// Minimises `f` over [lo, hi]: a grid, then golden-section refinement around the best point.
fn minimise_1d(f: impl Fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
    let n = 80;
    let h = (hi - lo) / n as f64;
    let best = (0..=n)
        .map(|i| {
            let x = lo + i as f64 * h;
            (x, f(x))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(lo, |p| p.0);
    let (mut a, mut b) = ((best - h).max(lo), (best + h).min(hi));
    let gr = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - gr * (b - a), a + gr * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..60 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - gr * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + gr * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// Runs the ball channel.
pub fn analyse(
    rec: &BallRecording,
    model: &ModelFile,
    opts: &GapOptions,
) -> Result<(Report, ModelFile)> {
    if rec.trials.len() < 2 {
        return Err(SimError::InvalidInput(format!(
            "the gap workflow needs at least 2 trials (one to hold out), the data have {}",
            rec.trials.len()
        )));
    }
    let every = opts.heldout_every.clamp(2, rec.trials.len());
    let (mut train, mut test) = (vec![], vec![]);
    for (i, t) in rec.trials.iter().enumerate() {
        if i % every == every - 1 {
            test.push(t);
        } else {
            train.push(t);
        }
    }
    let rm = |s: f64, n: usize| (s / n.max(1) as f64).sqrt();
    let pair = |c_rr: f64, c_v: f64| {
        let (a, na) = sse(&train, c_rr, c_v);
        let (b, nb) = sse(&test, c_rr, c_v);
        Rmse {
            rmse: rm(a, na),
            heldout_rmse: rm(b, nb),
        }
    };
    let (mut c_rr, mut c_v) = (model.turf.rolling_resistance, model.turf.viscous_drag_per_s);
    let baseline = pair(c_rr, c_v);
    let rho = lag1_autocorrelation(&residual_series(&train, c_rr, c_v));
    let (_, n) = sse(&train, c_rr, c_v);
    let n_eff = (n as f64 * (1.0 - rho) / (1.0 + rho)).clamp(20.0_f64.min(n as f64), n as f64);
    let (_, n_test) = sse(&test, c_rr, c_v);
    let mut findings = vec![];
    let floor_m = 0.002;
    let mut used: Vec<&str> = vec![];
    for _round in 0..2 {
        let (s0, _) = sse(&train, c_rr, c_v);
        let (t0, _) = sse(&test, c_rr, c_v);
        if rm(t0, n_test) < floor_m {
            break;
        }
        let mut best: Option<(f64, &str, f64, f64, f64, f64)> = None; // score, name, c_rr, c_v, dbic, t1
        for name in ["rolling_resistance", "viscous_drag"] {
            if used.contains(&name) {
                continue;
            }
            let (a, b) = if name == "rolling_resistance" {
                (minimise_1d(|c| sse(&train, c, c_v).0, 0.0, 1.0), c_v)
            } else {
                (c_rr, minimise_1d(|c| sse(&train, c_rr, c).0, 0.0, 5.0))
            };
            let (s1, _) = sse(&train, a, b);
            let (t1, _) = sse(&test, a, b);
            let dbic = n_eff * (s1.max(1e-300) / s0.max(1e-300)).ln() + n_eff.ln();
            let ratio = (t1 / t0.max(1e-300)).sqrt();
            if dbic < -opts.bic_threshold
                && ratio <= opts.heldout_ratio
                && rm(t0, n_test) - rm(t1, n_test) >= floor_m
            {
                let score = t1;
                if best.is_none_or(|x| score < x.0) {
                    best = Some((score, name, a, b, dbic, t1));
                }
            }
        }
        let Some((_, name, a, b, dbic, t1)) = best else {
            break;
        };
        let mut params = BTreeMap::new();
        if name == "rolling_resistance" {
            params.insert("coefficient".to_string(), a);
        } else {
            params.insert("coefficient_per_s".to_string(), b);
        }
        findings.push(Finding {
            effect: name.to_string(),
            joints: vec![],
            params,
            heldout_rmse_before: rm(t0, n_test),
            heldout_rmse_after: rm(t1, n_test),
            evidence: format!(
                "balls end {:.3} m from the model's prediction on average over the held-out trials; {} = {:.4} cuts it to {:.3} m (training ΔBIC {:.0})",
                rm(t0, n_test),
                if name == "rolling_resistance" { "coefficient" } else { "coefficient_per_s" },
                if name == "rolling_resistance" { a } else { b },
                rm(t1, n_test),
                dbic
            ),
        });
        used.push(name);
        c_rr = a;
        c_v = b;
    }
    let final_ = pair(c_rr, c_v);
    let mut out = model.clone();
    out.turf.rolling_resistance = c_rr;
    out.turf.viscous_drag_per_s = c_v;
    out.source = format!(
        "{} — turf refitted by `nao-kick gap --channel ball` ({} finding(s))",
        model.source,
        findings.len()
    );
    let unexplained = final_.heldout_rmse > 0.05;
    Ok((
        Report {
            channel: "ball".into(),
            baseline,
            calibration: Calibration {
                delay_s: None,
                joints: BTreeMap::new(),
                multibody: None,
                left_out: Default::default(),
            },
            findings,
            final_,
            unexplained,
            model_out: "model.toml".into(),
        },
        out,
    ))
}

/// Records ball roll-outs on the simulated turf of `cfg`: per trial a ball starts 0.3 m in front
/// of the standing robot rolling without slip at 1–3 m/s, up to ±20° off straight, and is logged
/// every 10 ms until it rests or 8 s have passed.
pub fn record(cfg: &crate::WorldConfig, trials: usize, seed: u64) -> Result<BallRecording> {
    let mut world = World::new(cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let r = 0.5 * cfg.ball.diameter_m;
    let mut rec = BallRecording::default();
    for id in 0..trials {
        world.reset(seed.wrapping_add(id as u64));
        let stand = *world.stand_pose();
        let speed: f64 = rng.random_range(1.0..3.0);
        let ang: f64 = rng.random_range(-20f64..20.0).to_radians();
        let v = nalgebra::Vector3::new(speed * ang.cos(), speed * ang.sin(), 0.0);
        world.set_ball(nalgebra::Vector3::new(0.3, 0.0, r), v, true)?;
        let mut tr = BallTrial {
            id: id as u64,
            ..Default::default()
        };
        let mut still = 0;
        for k in 0..800 {
            let p = world.ball_position();
            tr.time.push(k as f64 * 0.01);
            tr.x.push(p.x);
            tr.y.push(p.y);
            world.control_step(&stand)?;
            let q = world.ball_position();
            if (q - p).norm() < 1e-5 {
                still += 1;
                if still > 10 {
                    break;
                }
            } else {
                still = 0;
            }
        }
        rec.trials.push(tr);
    }
    Ok(rec)
}
