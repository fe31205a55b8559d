//! Motor identification (Section 2 of the paper): the delay experiment, the step-response fit
//! of (T, D, V_max) minimising J = Σ_s Σ_i 0.85^i (m(i) − s(i))² with the first 3 samples
//! skipped, and the prediction-error evaluation; plus the simulated-robot experiments that
//! produce data in the recorded format.

use super::chain::JointModel;
use super::data::{Recording, Series, Trial};
use super::model::{predict_ahead, Discretisation, MotorParams};
use crate::config::WorldConfig;
use crate::error::{Result, SimError};
use crate::joints::{Joint, JointArray};
use crate::world::World;
use nao_kick_optim::cmaes::{minimize, CmaOptions, Restarts};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;

/// The leg motors (RHipYawPitch is driven by LHipYawPitch's motor).
pub fn leg_motors() -> Vec<Joint> {
    Joint::LEGS
        .iter()
        .copied()
        .filter(|j| *j != Joint::RHipYawPitch)
        .collect()
}

fn record(world: &mut World, joints: &[Joint], commands: &[JointArray], id: u64) -> Result<Trial> {
    let dt = world.config().physics.control_dt_s;
    let mut tr = Trial {
        id,
        ..Default::default()
    };
    for j in joints {
        tr.joints.insert(*j, Series::default());
    }
    for (k, cmd) in commands.iter().enumerate() {
        tr.time.push(k as f64 * dt);
        for j in joints {
            let s = tr.joints.get_mut(j).expect("inserted");
            s.command.push(cmd[j.index()]);
            s.measured.push(world.sensors().joint_angles[j.index()]);
        }
        world.control_step(cmd)?;
    }
    Ok(tr)
}

/// Keeps a step target within the joint's limits (flips the direction when needed).
fn step_target(world: &World, j: Joint, from: f64, delta: f64) -> f64 {
    let spec = world.description().spec(j);
    let t = from + delta;
    if t > spec.upper - 0.02 || t < spec.lower + 0.02 {
        from - delta
    } else {
        t
    }
}

/// The delay experiment on the simulated robot, hung on a stand: each motor, from rest, steps in
/// a random direction by a random 0.05–0.3 rad, `trials` times; recorded 0.15 s before and 0.15 s
/// after the step.
pub fn simulate_delay_experiment(
    cfg: &WorldConfig,
    joints: &[Joint],
    trials: usize,
    seed: u64,
) -> Result<Recording> {
    let mut world = World::new(cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rec = Recording::default();
    let mut id = 0;
    for j in joints {
        for _ in 0..trials {
            world.reset(rng.random());
            world.set_suspended(true);
            let stand = *world.stand_pose();
            for _ in 0..50 {
                world.control_step(&stand)?;
            }
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let amp: f64 = rng.random_range(0.05..0.3);
            let mut stepped = stand;
            stepped[j.index()] = step_target(&world, *j, stand[j.index()], sign * amp);
            let mut cmds = vec![stand; 15];
            cmds.extend(std::iter::repeat_n(stepped, 15));
            rec.trials.push(record(&mut world, &[*j], &cmds, id)?);
            id += 1;
        }
    }
    Ok(rec)
}

/// Step responses of several heights per motor on the hung-up robot, for fitting: each trial
/// holds 0.1 s, steps by `height` (both signs), and records 0.6 s.
pub fn simulate_step_responses(
    cfg: &WorldConfig,
    joints: &[Joint],
    heights: &[f64],
) -> Result<Recording> {
    let mut world = World::new(cfg)?;
    let mut rec = Recording::default();
    let mut id = 0;
    for j in joints {
        for h in heights {
            for sign in [1.0, -1.0] {
                world.reset(id);
                world.set_suspended(true);
                let stand = *world.stand_pose();
                for _ in 0..50 {
                    world.control_step(&stand)?;
                }
                let mut stepped = stand;
                stepped[j.index()] = step_target(&world, *j, stand[j.index()], sign * h);
                let mut cmds = vec![stand; 10];
                cmds.extend(std::iter::repeat_n(stepped, 60));
                rec.trials.push(record(&mut world, &[*j], &cmds, id)?);
                id += 1;
            }
        }
    }
    Ok(rec)
}

/// One sine of a walking-like command: frequency (Hz), amplitude (rad), phase (rad).
type Wave = (f64, f64, f64);

/// A walking-like 5 s motion of all leg motors on the hung-up robot: sums of two sines per joint
/// (0.6–2.1 Hz, 0.03–0.15 rad), different for every joint; the recording holds all leg joints.
pub fn walking_like_commands(
    stand: &JointArray,
    seconds: f64,
    dt: f64,
    seed: u64,
) -> Vec<JointArray> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let waves: Vec<(Joint, [Wave; 2])> = leg_motors()
        .into_iter()
        .map(|j| {
            let mut w = [(0.0, 0.0, 0.0); 2];
            for x in &mut w {
                *x = (
                    rng.random_range(0.6..2.1),
                    rng.random_range(0.03..0.15),
                    rng.random_range(0.0..std::f64::consts::TAU),
                );
            }
            (j, w)
        })
        .collect();
    let n = (seconds / dt).round() as usize;
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            let ramp = (t / 0.5).min(1.0); // start from rest
            let mut q = *stand;
            for (j, w) in &waves {
                let v: f64 = w
                    .iter()
                    .map(|(f, a, p)| a * ((std::f64::consts::TAU * f * t + p).sin() - p.sin()))
                    .sum();
                q[j.index()] += ramp * v;
            }
            q
        })
        .collect()
}

/// Records the walking-like motion on the hung-up robot of `cfg`.
pub fn simulate_walking(cfg: &WorldConfig, seconds: f64, seed: u64) -> Result<Recording> {
    let mut world = World::new(cfg)?;
    world.set_suspended(true);
    let stand = *world.stand_pose();
    for _ in 0..50 {
        world.control_step(&stand)?;
    }
    let mut cmds = walking_like_commands(&stand, seconds, cfg.physics.control_dt_s, seed);
    for c in &mut cmds {
        for j in Joint::ALL {
            let s = world.description().spec(j);
            c[j.index()] = c[j.index()].clamp(s.lower, s.upper);
        }
    }
    let tr = record(&mut world, &leg_motors(), &cmds, 0)?;
    Ok(Recording { trials: vec![tr] })
}

/// Delays measured in a recording.
#[derive(Clone, Debug, Serialize)]
pub struct DelayStats {
    /// Every measured delay, s.
    pub samples_s: Vec<f64>,
    /// The most frequent value, s.
    pub mode_s: f64,
    /// Mean, s.
    pub mean_s: f64,
    /// Steps whose movement never showed.
    pub not_seen: usize,
}

/// The delay experiment's analysis: in each trial and joint, the first tick whose command
/// differs from the one before is the step; the delay is the time until the reading first
/// differs from the reading at the step (no threshold).
pub fn measure_delays(rec: &Recording) -> BTreeMap<Joint, DelayStats> {
    let mut out: BTreeMap<Joint, (Vec<f64>, usize)> = BTreeMap::new();
    for tr in &rec.trials {
        for (j, s) in &tr.joints {
            let Some(k) = (1..s.command.len()).find(|&k| s.command[k] != s.command[k - 1]) else {
                continue;
            };
            let entry = out.entry(*j).or_default();
            match (k + 1..s.measured.len()).find(|&i| s.measured[i] != s.measured[k]) {
                Some(i) => entry
                    .0
                    .push(((tr.time[i] - tr.time[k]) * 1e3).round() / 1e3),
                None => entry.1 += 1,
            }
        }
    }
    out.into_iter()
        .map(|(j, (samples, not_seen))| {
            let mut counts: BTreeMap<i64, usize> = BTreeMap::new();
            for s in &samples {
                *counts.entry((s * 1e3).round() as i64).or_default() += 1;
            }
            let mode_ms = counts
                .iter()
                .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
                .map_or(0, |(ms, _)| *ms);
            let mean = if samples.is_empty() {
                f64::NAN
            } else {
                samples.iter().sum::<f64>() / samples.len() as f64
            };
            (
                j,
                DelayStats {
                    mode_s: mode_ms as f64 * 1e-3,
                    mean_s: mean,
                    samples_s: samples,
                    not_seen,
                },
            )
        })
        .collect()
}

/// The step responses of one joint in a recording: (commands, readings) from the step tick on.
fn step_segments(rec: &Recording, joint: Joint, len: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut segs = Vec::new();
    for tr in &rec.trials {
        let Some(s) = tr.joints.get(&joint) else {
            continue;
        };
        let Some(k) = (1..s.command.len()).find(|&k| s.command[k] != s.command[k - 1]) else {
            continue;
        };
        let end = (k + len).min(s.command.len());
        if end - k < 10 {
            continue;
        }
        // start one tick before the step so the model starts from the pre-step command
        segs.push((
            s.command[k - 1..end].to_vec(),
            s.measured[k - 1..end].to_vec(),
        ));
    }
    segs
}

/// The paper's cost J = Σ_s Σ_i 0.85^i (m(i) − s(i))², i counted from the step, first 3 skipped.
pub fn step_cost(p: &MotorParams, disc: &Discretisation, segments: &[(Vec<f64>, Vec<f64>)]) -> f64 {
    weighted_cost(p, disc, segments, 3)
}

fn weighted_cost(
    p: &MotorParams,
    disc: &Discretisation,
    segments: &[(Vec<f64>, Vec<f64>)],
    skip: usize,
) -> f64 {
    // every segment's response at once, in lockstep (the same readings as one `simulate` each)
    let runs: Vec<(&[f64], f64)> = segments.iter().map(|(u, s)| (u.as_slice(), s[0])).collect();
    let responses = JointModel::plain(*p).predict_many(disc, &runs);
    let mut j = 0.0;
    for ((_, s), m) in segments.iter().zip(&responses) {
        let mut w = 1.0;
        for i in 1..s.len() {
            let step_index = i - 1;
            if step_index >= skip {
                j += w * (m[i] - s[i]).powi(2);
            }
            w *= 0.85;
        }
    }
    j
}

/// Fitted parameters of one joint.
#[derive(Clone, Debug, Serialize)]
pub struct Fit {
    /// The parameters.
    pub params: MotorParams,
    /// Final cost J.
    pub cost: f64,
    /// Step responses used.
    pub steps: usize,
    /// Cost evaluations used.
    pub evaluations: usize,
}

/// Fits (T, D, V_max) of `joint` to its step responses with CMA-ES over (ln T, ln D, ln V), the
/// dead time `delay_s` held fixed (from the delay experiment), K = 1.
pub fn fit_joint(rec: &Recording, joint: Joint, delay_s: f64, seed: u64) -> Result<Fit> {
    let disc = Discretisation::default();
    let segments = step_segments(rec, joint, 60);
    if segments.is_empty() {
        return Err(SimError::InvalidInput(format!(
            "no step responses of {} in the data",
            joint.name()
        )));
    }
    let to_params = |x: &[f64]| MotorParams {
        t_s: x[0].exp(),
        d: x[1].exp(),
        k: 1.0,
        v_max_rad_s: x[2].exp(),
        delay_s,
        compliance_rad_per_nm: 0.0,
    };
    let x0 = [0.02f64.ln(), 1.0f64.ln(), 10.0f64.ln()];
    let opts = CmaOptions {
        seed,
        max_fevals: Some(12_000),
        tolfun: 1e-16,
        tolx: 1e-8,
        ..Default::default()
    };
    // keep the search in a physical range: 1 ms < T < 1 s, 0.05 < D < 20, 0.1 < V < 200 rad/s
    let lim = [(1e-3f64, 1.0f64), (0.05, 20.0), (0.1, 200.0)];
    let cost = |x: &[f64]| {
        let out: f64 = x
            .iter()
            .zip(lim)
            .map(|(v, (lo, hi))| (lo.ln() - v).max(0.0) + (v - hi.ln()).max(0.0))
            .sum();
        step_cost(&to_params(x), &disc, &segments) + out * 1e3
    };
    // IPOP restarts: the cost has local optima (a slow, lightly damped lag against a fast one)
    let r = minimize(cost, &x0, 1.0, opts, Restarts::Ipop(4))
        .map_err(|e| SimError::InvalidInput(e.to_string()))?;
    Ok(Fit {
        params: to_params(&r.x),
        cost: r.f,
        steps: segments.len(),
        evaluations: r.evaluations,
    })
}

/// Prediction errors of one joint, degrees.
#[derive(Clone, Debug, Serialize)]
pub struct PredictionError {
    /// Mean absolute error of the model, 30 ms ahead.
    pub model_mean_deg: f64,
    /// Variance of the model's absolute error, deg².
    pub model_var_deg2: f64,
    /// Mean absolute error of "the angle stays as last measured".
    pub last_measured_mean_deg: f64,
    /// Mean absolute error of "the command is reached".
    pub command_reached_mean_deg: f64,
    /// Samples.
    pub samples: usize,
}

/// Table 1's measure: the model predicts, from commands and readings up to tick i, the reading
/// at tick i + ahead (30 ms: the measured values shifted by the delay); compared with the two
/// naive predictors.
pub fn prediction_errors(
    rec: &Recording,
    params: &BTreeMap<Joint, MotorParams>,
    ahead: usize,
) -> BTreeMap<Joint, PredictionError> {
    let disc = Discretisation::default();
    let mut out = BTreeMap::new();
    for j in rec.joints() {
        let Some(p) = params.get(&j) else { continue };
        let (mut e_model, mut e_last, mut e_cmd) = (Vec::new(), Vec::new(), Vec::new());
        for tr in &rec.trials {
            let Some(s) = tr.joints.get(&j) else { continue };
            let pred = predict_ahead(p, &disc, &s.command, &s.measured, ahead);
            for i in 2..s.measured.len().saturating_sub(ahead) {
                let truth = s.measured[i + ahead];
                e_model.push((pred[i] - truth).abs().to_degrees());
                e_last.push((s.measured[i] - truth).abs().to_degrees());
                e_cmd.push((s.command[i] - truth).abs().to_degrees());
            }
        }
        if e_model.is_empty() {
            continue;
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let m = mean(&e_model);
        let var = e_model.iter().map(|e| (e - m).powi(2)).sum::<f64>() / e_model.len() as f64;
        out.insert(
            j,
            PredictionError {
                model_mean_deg: m,
                model_var_deg2: var,
                last_measured_mean_deg: mean(&e_last),
                command_reached_mean_deg: mean(&e_cmd),
                samples: e_model.len(),
            },
        );
    }
    out
}

/// A robot whose servos differ from `cfg`'s: leg kp and kd each scaled by a seeded factor in
/// [1 − spread, 1 + spread], per joint.
pub fn perturbed_robot(cfg: &WorldConfig, spread: f64, seed: u64) -> WorldConfig {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut c = cfg.clone();
    for j in leg_motors() {
        let mut g = cfg.gains_for(j).clone();
        g.kp_nm_per_rad *= 1.0 + rng.random_range(-spread..spread);
        g.kd_nms_per_rad *= 1.0 + rng.random_range(-spread..spread);
        c.servo.joints.insert(j.name().to_string(), g);
    }
    c
}

/// Fits (T, D, V_max) with the paper's J for every candidate dead time, and keeps the candidate
/// whose fit best explains the whole response *including* the first samples that J skips (they
/// are what tells one dead time from the next): the dead time is identified from the step
/// responses themselves, which is robust where sensor noise makes the first changed reading come
/// early.
pub fn fit_joint_and_delay(
    rec: &Recording,
    joint: Joint,
    delays_s: &[f64],
    seed: u64,
) -> Result<Fit> {
    let disc = Discretisation::default();
    let segments = step_segments(rec, joint, 60);
    let mut best: Option<(f64, Fit)> = None;
    for &d in delays_s {
        let f = fit_joint(rec, joint, d, seed)?;
        let full = weighted_cost(&f.params, &disc, &segments, 0);
        if best.as_ref().is_none_or(|b| full < b.0) {
            best = Some((full, f));
        }
    }
    best.map(|b| b.1)
        .ok_or_else(|| SimError::InvalidInput("no candidate dead times".into()))
}
