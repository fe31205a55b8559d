//! The gap workflow on joint data (`trial,time_s,joint,command_rad,measured_rad`).

use super::features::{features, Features};
use super::fit::{
    calibrate_lag, effective_n, fit, fit_lag, residuals, sse, sse_moving_towards, Effect, FitSpec,
    Segment,
};
use super::model::ModelFile;
use super::screen::{screen, without, LeftOut};
use super::{Calibration, Finding, GapOptions, JointCalibration, Report, Rmse};
use crate::effects::EffectSet;
use crate::error::{Result, SimError};
use crate::joints::Joint;
use crate::motor::chain::JointModel;
use crate::motor::data::Recording;
use crate::motor::model::{Discretisation, MotorParams};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

/// One joint's data split into training and held-out trials.
#[derive(Clone, Debug)]
pub struct JointData {
    /// The joint.
    pub joint: Joint,
    /// Training trials.
    pub train: Vec<Segment>,
    /// Held-out trials.
    pub test: Vec<Segment>,
}

/// One accepted step of a joint's search.
#[derive(Clone, Debug, Serialize)]
pub struct Step {
    /// The effect added.
    pub effect: Effect,
    /// Its fitted parameters.
    pub params: Vec<(&'static str, f64)>,
    /// Held-out SSE and sample count before and after (rad²).
    pub heldout_sse_before: f64,
    /// After.
    pub heldout_sse_after: f64,
    /// Held-out samples.
    pub heldout_n: usize,
    /// Change of the training BIC.
    pub delta_bic: f64,
    /// Training RMSE before → after, deg.
    pub train_rmse_deg: (f64, f64),
    /// A candidate that explains the data nearly as well (held-out ratio within 15 %).
    pub runner_up: Option<(Effect, f64)>,
    /// A dead time common to the joints (the model had none): the median of the joints' own
    /// fits, set on this joint with its motor refitted.
    pub common: bool,
    /// Accepted on a second look, with the multibody term of a robot that has the effect
    /// (`GapOptions::second_look_ratio`).
    pub second_look: bool,
    /// The runner-up's fitted model and its training ΔBIC, when it explains the data nearly as
    /// well: both are replayed on the robot before one is kept (`analyse`).
    #[serde(skip)]
    pub alternative: Option<(Effect, JointModel, f64)>,
    /// The runner-up and this effect each replayed on the model's robot: the other effect, the
    /// held-out RMSE (deg) with this effect and with the other, and how far apart the two
    /// models' predictions of the held-out readings are (RMS, deg).
    pub replayed: Option<(Effect, f64, f64, f64)>,
    /// Judged on the simulated robot (`gap::replayfit`): the joint's fitted servo gains (kp, kd
    /// multiples) with the effect, and the held-out RMSE (deg) of the replayed joint without and
    /// with it.
    pub on_robot: Option<(f64, f64, f64, f64)>,
    /// Held-out RMSE (deg) before → after as the step was judged when it was found, when a later
    /// multibody term (the robot with the effects found) has replaced that of the search.
    pub found_heldout_rmse: Option<(f64, f64)>,
    /// The parameters as the search fitted them, when the final refit (with the term of the
    /// robot with the effects found) has moved them.
    pub found_params: Option<Vec<(&'static str, f64)>>,
    /// The model after the step.
    #[serde(skip)]
    pub model: JointModel,
}

/// A rejected or considered candidate, for the report.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// Round (0-based).
    pub round: usize,
    /// The effect.
    pub effect: Effect,
    /// Fitted parameters.
    pub params: Vec<(&'static str, f64)>,
    /// Change of the training BIC.
    pub delta_bic: f64,
    /// Held-out RMSE after / before.
    pub heldout_ratio: f64,
    /// Whether it passed every test (`why_not` is empty).
    pub passed: bool,
    /// Held-out RMSE without it minus with it, deg.
    pub gain_deg: f64,
    /// The tests it failed, in words (a second look on the robot given up before its fit with
    /// the candidate ended says so, with robot A's held-out error; its ratio and ΔBIC are then the
    /// look's own, on the lag model).
    pub why_not: Vec<String>,
    /// Whether the fit placed the effect at its second place (`gap::fit::fit_at`): for
    /// `backlash` the play after the motor, for `velocity_limit` the limit in the servo.
    pub after_motor: bool,
    /// Judged on a second look (`GapOptions::second_look_ratio`).
    pub second_look: bool,
    /// The robot-wide dead time, tried on every joint when the model has none.
    pub robot_wide: bool,
}

/// Everything the workflow learnt about one joint.
#[derive(Clone, Debug, Serialize)]
pub struct JointResult {
    /// The joint.
    pub joint: Joint,
    /// Input model's RMSE (training, held-out), deg.
    pub baseline: Rmse,
    /// Calibrated model's RMSE, deg.
    pub calibrated: Rmse,
    /// Final RMSE, deg.
    pub final_: Rmse,
    /// Residual features of the calibrated model (training trials).
    pub features_before: Features,
    /// … and of the final model.
    pub features_after: Features,
    /// Effective sample count used by the BIC.
    pub n_eff: f64,
    /// Accepted steps.
    pub steps: Vec<Step>,
    /// Every candidate tried.
    pub candidates: Vec<Candidate>,
    /// The candidate that passed the BIC test but not the held-out one by a small margin, for a
    /// second look with the multibody term recomputed (`GapOptions::second_look_ratio`); its
    /// model, and the training and held-out SSE of the joint's model before it.
    #[serde(skip)]
    pub second_look: Option<(Step, f64)>,
    /// Models: input, calibrated, final.
    #[serde(skip)]
    pub models: [JointModel; 3],
    /// The joint replayed on the final robot (`GapOptions::delay_on_robot`).
    pub on_robot_final: Option<RobotFinal>,
    /// Steps the search accepted that the final refit did not bear out (its held-out error not
    /// cut on the final term), dropped with their figures on that term (`drop_uncut`).
    pub dropped: Vec<Step>,
}

/// A joint with a dead time of its own, replayed on the final robot: the model's robot with the
/// effects found and every servo of the joint's limb fitted through replays to the training
/// readings of the limb's recorded joints, all together, the servos the recording does not show
/// too (`replayfit::fit_servos_on_robot`; the neighbours move this joint too, the recorded ones'
/// lag matching is only a first step, and the others are at the model's gains). A lag
/// plus the multibody term cannot always carry a dead time the robot-wide one does not have
/// (the term is the replayed leg's motion, and a joint that carries the leg below it moves that
/// leg later than its lag alone says); the replayed robot has the dead time in its structure.
#[derive(Clone, Debug, Serialize)]
pub struct RobotFinal {
    /// The joint's fitted stiffness and damping, multiples of the model's.
    pub kp_scale: f64,
    /// …
    pub kd_scale: f64,
    /// The replayed joint against its readings, deg.
    pub robot: Rmse,
    /// The joint's final chain model against the same readings (with the final term), deg.
    pub chain: Rmse,
    /// The robot follows the training readings closer than the chain model: its errors are the
    /// joint's final ones (`JointResult::final_`), and the plot shows its replay.
    pub used: bool,
    /// Replays the fit took.
    pub replays: usize,
    /// The servos fitted beside it, recorded or not (name, kp and kd as multiples of the
    /// model's, recorded), in the robot's joint order.
    pub servos: Vec<(String, f64, f64, bool)>,
    /// The replayed angles (rad) of the first held-out trial, for the plot.
    #[serde(skip)]
    pub heldout_trace: Vec<f64>,
}

/// The whole analysis.
#[derive(Clone, Debug)]
pub struct Analysis {
    /// report.json.
    pub report: Report,
    /// The output model.
    pub model_out: ModelFile,
    /// Per joint.
    pub joints: Vec<JointResult>,
    /// The split data.
    pub data: Vec<JointData>,
    /// Cumulative held-out RMSE (deg) over all joints after each stage: input, calibrated, then
    /// each finding.
    pub stages: Vec<(String, Rmse)>,
    /// The robot's dead time of a first analysis, when the effects it found moved the
    /// calibration and this analysis was run again at the new one (`analyse_with_progress`).
    pub delay_recalibrated_from: Option<f64>,
}

/// Fitted parameters as `name = value, …` (four decimals), as the report writes them.
fn params_text(p: &[(&'static str, f64)]) -> String {
    p.iter()
        .map(|(k, v)| format!("{k} = {v:.4}"))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Analysis {
    /// Each step dropped after the replays (`JointResult::dropped`) in one line: the effect,
    /// its joint and parameters, and its held-out RMSE on the final term, with what the search
    /// had seen.
    pub fn dropped_lines(&self) -> Vec<String> {
        self.joints
            .iter()
            .flat_map(|j| j.dropped.iter().map(move |s| (j.joint.name(), s)))
            .map(|(joint, s)| {
                format!(
                    "{} on {joint} ({}): held-out RMSE {:.3}° → {:.3}° with the final multibody \
                     term{}",
                    s.effect.name(),
                    params_text(&s.params),
                    rmse_deg(s.heldout_sse_before, s.heldout_n),
                    rmse_deg(s.heldout_sse_after, s.heldout_n),
                    s.found_heldout_rmse.map_or(String::new(), |(b, a)| format!(
                        "; the search had seen {b:.3}° → {a:.3}°"
                    )),
                )
            })
            .collect()
    }
}

/// Splits a recording by joint into training and held-out trials.
pub fn split(rec: &Recording, every: usize) -> Result<Vec<JointData>> {
    if rec.trials.len() < 2 {
        return Err(SimError::InvalidInput(format!(
            "the gap workflow needs at least 2 trials (one to hold out), the data have {}",
            rec.trials.len()
        )));
    }
    let every = every.clamp(2, rec.trials.len());
    let mut out: BTreeMap<Joint, JointData> = BTreeMap::new();
    for (i, tr) in rec.trials.iter().enumerate() {
        for (j, s) in &tr.joints {
            if s.command.len() < 3 {
                continue;
            }
            let d = out.entry(*j).or_insert_with(|| JointData {
                joint: *j,
                train: vec![],
                test: vec![],
            });
            let seg = Segment {
                trial: tr.id,
                command: s.command.clone(),
                measured: s.measured.clone(),
                multibody: vec![],
            };
            if i % every == every - 1 {
                d.test.push(seg);
            } else {
                d.train.push(seg);
            }
        }
    }
    let data: Vec<JointData> = out.into_values().collect();
    if data.is_empty() {
        return Err(SimError::InvalidInput(
            "the data hold no joint series".into(),
        ));
    }
    for d in &data {
        if d.train.is_empty() || d.test.is_empty() {
            return Err(SimError::InvalidInput(format!(
                "{} needs trials both for training and held out (has {} / {})",
                d.joint.name(),
                d.train.len(),
                d.test.len()
            )));
        }
    }
    Ok(data)
}

fn rmse_deg(s: f64, n: usize) -> f64 {
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt().to_degrees()
    }
}

/// Where an effect's error lives, for its second look: `Some(None)` wherever the joint moves,
/// `Some(Some(d))` where it moves in direction `d` only, `None` everywhere.
///
/// A dead time shifts every motion by the same time and changes nothing at rest. A one-sided
/// velocity limit (its fitted limits more than 15 % apart, or it is no finding) slows the joint
/// only where it moves towards the slower side. Judged over every sample, the time a recording
/// holds the joint still, or moves it the other way, dilutes such an effect's gain by a share
/// the commands alone set: a 1.3 rad/s limit on an ankle roll of the independent generator
/// (seed 2, set 13) cut the joint's held-out error to 0.59× but by only 0.07° overall, 0.34°
/// where the joint moves towards the limit. A limit judged on every moving sample, either way,
/// would let a stand-in for another mismatch gain there too (an 11.7 / 23.5 rad/s limit on a
/// gain joint of the simulator benchmark took 0.21° off the moving samples and 0.02° overall),
/// so a limit is judged on its slow side alone. Every other effect acts at rest too and is
/// judged over every sample. The first look at any effect, on the term of a robot without it,
/// is judged over every sample: judged on the moving samples there, the demo's ankle roll took
/// a spurious 35.4 ms dead time (the robot's 31.3 ms) whose second look, on a robot with it, is
/// 4× worse held out.
fn acts_where(eff: Effect, params: &[(&'static str, f64)]) -> Option<Option<f64>> {
    match eff {
        Effect::Delay => Some(None),
        Effect::VelocityLimit => {
            let (p, n) = (params[0].1, params[1].1);
            Some(Some(if p <= n { 1.0 } else { -1.0 }))
        }
        _ => None,
    }
}

/// The held-out gain a second look at `eff` is judged by, degrees: `before`'s RMSE on
/// `test_before` less `after`'s on `test_after` (the same trials; the term may differ), over every
/// sample, or over the samples where the measured joint moves as `acts_where` says. With no such
/// sample the gain is the overall one.
fn heldout_gain(
    eff: Effect,
    before: &JointModel,
    test_before: &[Segment],
    after: &JointModel,
    test_after: &[Segment],
    overall: f64,
    disc: &Discretisation,
) -> f64 {
    let Some(dir) = acts_where(eff, &eff.params_of(after)) else {
        return overall;
    };
    let (b, nb) = sse_moving_towards(before, disc, test_before, dir);
    let (a, na) = sse_moving_towards(after, disc, test_after, dir);
    if nb == 0 || na == 0 {
        return overall;
    }
    rmse_deg(b, nb) - rmse_deg(a, na)
}

fn pair(m: &JointModel, disc: &Discretisation, d: &JointData) -> Rmse {
    let (a, na) = sse(m, disc, &d.train);
    let (b, nb) = sse(m, disc, &d.test);
    Rmse {
        rmse: rmse_deg(a, na),
        heldout_rmse: rmse_deg(b, nb),
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn joint_seed(seed: u64, j: Joint, k: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ ((j.index() as u64) << 32)
        ^ k.wrapping_mul(0xBF58_476D_1CE4_E5B9)
}

/// Told, as each stage of a long analysis starts, what it is doing (one short line).
pub type Progress<'a> = &'a (dyn Fn(&str) + Sync);

/// Runs the workflow on `rec` with the model `model`.
pub fn analyse(rec: &Recording, model: &ModelFile, opts: &GapOptions) -> Result<Analysis> {
    analyse_with_progress(rec, model, opts, &|_| {})
}

/// [`analyse`], telling `progress` each stage as it starts.
///
/// Joints whose command never moves, or whose readings do not follow their commands, are left
/// out first (`gap::screen`), and so are joints the model has no motor for; the report says
/// which and why. A left-out joint stays commanded in every replay of the robot.
///
/// When the model has a dead time, the robot's is calibrated as the median of the joints' own
/// fits, each fitted without effects. A joint with a missing effect can fit a dead time far from
/// its true one (play or a slow side stands in for part of the lag), and where such joints are
/// half of those recorded the median follows them: then the healthy joints depart from it and
/// read as joints with dead times of their own. So after the search the joints with findings
/// fit their own dead times again with those effects in place, and when the median then moves
/// by as much as a joint's dead time must depart to be a finding (4 ms), the whole analysis is
/// run again at the new value. The report says so. This happens once: the second analysis
/// stands as it is.
pub fn analyse_with_progress(
    rec: &Recording,
    model: &ModelFile,
    opts: &GapOptions,
    progress: Progress,
) -> Result<Analysis> {
    let mut left_out = screen(rec);
    // a joint whose readings the model cannot explain leaves a residual no effect explains
    let unexplained = !left_out.is_empty();
    // a joint the model has no motor for (an arm in a whole robot's log) cannot be simulated
    let recorded: BTreeSet<Joint> = rec
        .trials
        .iter()
        .flat_map(|t| t.joints.keys().copied())
        .collect();
    for j in recorded {
        if !model.motors.contains_key(j.name()) && !left_out.iter().any(|l| l.joint == j) {
            left_out.push(LeftOut {
                joint: j,
                reason: format!(
                    "the model has no motor parameters for it (add [motors.{}] to analyse it)",
                    j.name()
                ),
            });
        }
    }
    left_out.sort_by_key(|l| l.joint);
    let kept;
    let rec = if left_out.is_empty() {
        rec
    } else {
        for l in &left_out {
            progress(&format!("leaving {} out: {}", l.joint.name(), l.reason));
        }
        kept = without(rec, &left_out);
        if kept.trials.iter().all(|t| t.joints.is_empty()) {
            return Err(SimError::InvalidInput(format!(
                "no joint of the data can be analysed: {}",
                left_out
                    .iter()
                    .map(|l| format!("{} — {}", l.joint.name(), l.reason))
                    .collect::<Vec<_>>()
                    .join("; ")
            )));
        }
        &kept
    };
    let mut an = analyse_kept(rec, model, opts, progress)?;
    an.report.unexplained |= unexplained;
    if !left_out.is_empty() {
        an.report.calibration.left_out = left_out
            .iter()
            .map(|l| (l.joint.name().to_string(), l.reason.clone()))
            .collect();
    }
    Ok(an)
}

/// [`analyse_with_progress`] on the joints the screen kept.
fn analyse_kept(
    rec: &Recording,
    model: &ModelFile,
    opts: &GapOptions,
    progress: Progress,
) -> Result<Analysis> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()
        .map_err(|e| SimError::InvalidInput(format!("thread pool: {e}")))?;
    let first = analyse_at(rec, model, opts, progress, &pool, None)?;
    let Some(d0) = first.report.calibration.delay_s else {
        return Ok(first);
    };
    let d1 = recalibrated_delay(rec, model, &first, opts, &pool)?;
    if (d1 - d0).abs() < DELAY_DEPARTS_S {
        return Ok(first);
    }
    progress(&format!(
        "recalibrating: with the effects found the robot's dead time is {:.1} ms, not {:.1} ms; \
         analysing again",
        d1 * 1e3,
        d0 * 1e3
    ));
    let mut again = analyse_at(rec, model, opts, progress, &pool, Some(d1))?;
    again.delay_recalibrated_from = Some(d0);
    Ok(again)
}

/// A joint's own dead time is a finding when it is longer than the robot's by this much, s; the
/// robot's is calibrated again when its median moves by as much.
const DELAY_DEPARTS_S: f64 = 0.004;

/// The robot's dead time as calibration would find it with the effects `a` found: the median of
/// the joints' own fits on the training readings, a joint with findings fitted with its found
/// effects in place (a dead time of its own left out), the others as calibration fitted them.
fn recalibrated_delay(
    rec: &Recording,
    model: &ModelFile,
    a: &Analysis,
    opts: &GapOptions,
    pool: &rayon::ThreadPool,
) -> Result<f64> {
    let disc = Discretisation::default();
    let raw = split(rec, opts.heldout_every)?;
    let fits: Vec<Result<f64>> = pool.install(|| {
        raw.par_iter()
            .map(|d| {
                let mut m = model.joint_model(d.joint)?;
                // the joint's found effects but a dead time of its own, from its final model
                let found: Vec<(Effect, &JointModel)> = a
                    .joints
                    .iter()
                    .filter(|r| r.joint == d.joint)
                    .flat_map(|r| r.steps.iter().map(move |s| (s.effect, &r.models[2])))
                    .filter(|&(e, _)| e != Effect::Delay)
                    .collect();
                for &(e, fin) in &found {
                    copy_effect(&fin.effects, e, &mut m.effects);
                }
                let seed = joint_seed(opts.seed, d.joint, if found.is_empty() { 1 } else { 7 });
                Ok(own_dead_time(&m, &disc, &d.train, seed))
            })
            .collect()
    });
    let mut ds = fits.into_iter().collect::<Result<Vec<f64>>>()?;
    Ok(median(&mut ds))
}

/// A joint's own dead time: `m`'s lag and dead time fitted on `train`, its effects as they are.
fn own_dead_time(m: &JointModel, disc: &Discretisation, train: &[Segment], seed: u64) -> f64 {
    let spec = FitSpec {
        delay: true,
        effect: None,
        refit_delay: false,
    };
    fit_lag(m, disc, train, spec, seed).0.delay_s()
}

/// The analysis, with the robot's dead time calibrated (`None`) or set.
fn analyse_at(
    rec: &Recording,
    model: &ModelFile,
    opts: &GapOptions,
    progress: Progress,
    pool: &rayon::ThreadPool,
    robot_delay_at: Option<f64>,
) -> Result<Analysis> {
    let disc = Discretisation::default();
    let dt = rec
        .trials
        .iter()
        .find(|t| t.time.len() > 1)
        .map_or(disc.control_dt, |t| t.time[1] - t.time[0]);
    if (dt - disc.control_dt).abs() > 1e-6 {
        return Err(SimError::InvalidInput(format!(
            "the data are sampled every {:.4} s; the motor model runs at the 10 ms control cycle",
            dt
        )));
    }
    let data = split(rec, opts.heldout_every)?;
    let input: Vec<JointModel> = data
        .iter()
        .map(|d| model.joint_model(d.joint))
        .collect::<Result<_>>()?;
    let has_delay = input.iter().any(|m| m.delay_s() > 0.0);
    let seed = opts.seed;
    progress(&format!(
        "calibrating dead time, T, D and V_max on {} joints",
        data.len()
    ));
    // 2. calibration: first each joint with its own dead time, the robot's is their median
    let (robot_delay, calibrated): (f64, Vec<JointModel>) = pool.install(|| {
        let robot_delay = if let Some(d) = robot_delay_at {
            d
        } else {
            let mut ds: Vec<f64> = data
                .par_iter()
                .zip(&input)
                .map(|(d, m)| own_dead_time(m, &disc, &d.train, joint_seed(seed, d.joint, 1)))
                .collect();
            median(&mut ds)
        };
        let cal = data
            .par_iter()
            .zip(&input)
            .map(|(d, m)| {
                let mut m = m.clone();
                if has_delay {
                    super::fit::set_delay(&mut m, robot_delay);
                }
                calibrate_lag(&m, &disc, &d.train, joint_seed(seed, d.joint, 2)).0
            })
            .collect();
        (robot_delay, cal)
    });
    // the model's multibody term, calibrated like T and D (not a finding)
    let raw = data.clone();
    let (mut data, calibrated, mut multibody) = if opts.multibody {
        progress("replaying the commands on the simulated robot (the multibody term)");
        let (d, r, c) = pool.install(|| {
            let (d, r) = super::multibody::apply(
                rec,
                model,
                &data,
                &calibrated,
                opts.heldout_every,
                seed,
                &BTreeMap::new(),
            )?;
            // the joint models recalibrated with the term in place
            let c = super::multibody::calibrate(&d, &calibrated, seed ^ 0x5EED);
            Ok::<_, SimError>((d, r, c))
        })?;
        (d, c, Some(r))
    } else {
        (data, calibrated, None)
    };
    // a model without dead time: the joints' common one (their median) is the first candidate
    // of every joint, as the paper found it common to healthy motors
    let (robot_delay, common) = if has_delay {
        (Some(robot_delay), vec![])
    } else {
        let mut c: Vec<CommonDelay> = pool.install(|| {
            data.par_iter()
                .zip(&calibrated)
                .map(|(d, m)| common_delay(d, m, robot_delay, &disc, opts))
                .collect()
        });
        // one parameter for the robot, so one test on all joints where it helps: pooled
        // training BIC with a single penalty; each such joint must also gain on its held-out
        // trials as any finding must
        let helps = |c: &CommonDelay| {
            let before = rmse_deg(c.test_before, c.test.1);
            let after = rmse_deg(c.test.0, c.test.1);
            c.train.0 < c.train_before
                && before >= opts.floor
                && after <= opts.heldout_ratio * before
                && before - after >= opts.min_gain
        };
        let (mut ll, mut ne) = (0.0, 0.0);
        for c in c.iter().filter(|c| helps(c)) {
            ll += c.n_eff * (c.train.0.max(1e-300) / c.train_before.max(1e-300)).ln();
            ne += c.n_eff;
        }
        let pooled = ll + if ne > 0.0 { ne.ln() } else { 0.0 };
        let accept = ne > 0.0 && pooled < -opts.bic_threshold;
        for x in c.iter_mut() {
            x.accepted = accept && helps(x);
            x.delta_bic = pooled;
        }
        (None, c)
    };
    // 3–4. per joint: features and the search
    progress("searching the catalogue joint by joint");
    let results: Vec<JointResult> = pool.install(|| {
        data.par_iter()
            .zip(input.par_iter().zip(calibrated.par_iter()))
            .zip(
                data.par_iter()
                    .map(|d| common.iter().find(|c| c.joint == d.joint)),
            )
            .map(|((d, (m_in, m_cal)), c)| {
                search_joint(d, m_in, m_cal, &disc, dt, opts, has_delay, c)
            })
            .collect()
    });
    // the input model is judged as given: on the readings, without the multibody term
    let mut results = results;
    for (r, (d, m)) in results.iter_mut().zip(raw.iter().zip(&input)) {
        r.baseline = pair(m, &disc, d);
    }
    // a joint with findings: its multibody term again, from the simulated robot with the found
    // effects and its servo matched to the final lag; every model of the joint is refitted
    // (T, D, V_max) and judged with that term
    if let Some(rep) = multibody.as_mut() {
        // servo gains fitted through replays for a joint judged on the robot (`replayfit`)
        let mut fixed: BTreeMap<Joint, (f64, f64)> = BTreeMap::new();
        let key = |results: &[JointResult]| -> Vec<Vec<Effect>> {
            results
                .iter()
                .map(|r| r.steps.iter().map(|s| s.effect).collect())
                .collect()
        };
        // the joints judged again on a robot B: the same robot with every second-look candidate
        // switched on and every look-alike runner-up in place of the effect it trails
        let looks: Vec<usize> = (0..results.len())
            .filter(|&i| results[i].second_look.is_some())
            .collect();
        let alts: Vec<usize> = (0..results.len())
            .filter(|&i| {
                results[i]
                    .steps
                    .last()
                    .is_some_and(|s| s.alternative.is_some() && !s.common)
            })
            .collect();
        // A: the robot with the found effects, and the joints judged again refitted on its term
        // (the joints that stay as they are get their final refit once, at the end)
        let mut a: Option<(Vec<JointData>, TermReport, Vec<Vec<Effect>>)> = None;
        let mut on_a: Vec<Option<JointResult>> = vec![None; results.len()];
        if results.iter().any(|r| !r.steps.is_empty()) {
            progress("replaying the robot with the effects found");
            let (d, rep) =
                pool.install(|| term_with(rec, model, &raw, &results, false, opts, &fixed))?;
            for &i in looks.iter().chain(&alts) {
                on_a[i] = Some(refit_on(&results[i], &d[i], &disc, dt, seed));
            }
            a = Some((d, rep, key(&results)));
        }
        let mut b: Option<(Vec<JointData>, TermReport, Vec<Vec<Effect>>)> = None;
        if !looks.is_empty() || !alts.is_empty() {
            let mut trial = results.clone();
            for &i in &alts {
                let r = &mut trial[i];
                let Some(last) = r.steps.last_mut() else {
                    continue;
                };
                let Some((e, m, _)) = last.alternative.clone() else {
                    continue;
                };
                last.effect = e;
                last.model = m.clone();
                r.models[2] = m;
            }
            let kb: Vec<Vec<Effect>> = trial
                .iter()
                .map(|r| {
                    r.steps
                        .iter()
                        .map(|s| s.effect)
                        .chain(r.second_look.as_ref().map(|l| l.0.effect))
                        .collect()
                })
                .collect();
            // a second-look candidate's parameter and the term it is replayed with depend on
            // each other: replay again while the refit moves the parameter (a gain's k − 1) by
            // more than 5 %
            let mut pass = 0;
            let (d, rep) = loop {
                progress(&format!(
                    "second looks: replaying a robot with the candidates (pass {})",
                    pass + 1
                ));
                let (d, rep) =
                    pool.install(|| term_with(rec, model, &raw, &trial, true, opts, &fixed))?;
                pass += 1;
                if pass == SECOND_LOOK_PASSES {
                    break (d, rep);
                }
                let mut moved = false;
                for &i in &looks {
                    let r = &mut trial[i];
                    let delay_found = r
                        .steps
                        .iter()
                        .any(|s| s.effect == Effect::Delay && !s.common);
                    let Some((look, _)) = r.second_look.as_mut() else {
                        continue;
                    };
                    let (m1, _) = fit(
                        &look.model,
                        &disc,
                        &d[i].train,
                        FitSpec {
                            delay: false,
                            effect: Some(look.effect),
                            refit_delay: delay_found,
                        },
                        joint_seed(seed, r.joint, 5),
                    );
                    let (q0, q1) = (
                        look.effect.params_of(&look.model),
                        look.effect.params_of(&m1),
                    );
                    moved |= moved_by_more_than(0.05, &q0, &q1, look.effect);
                    look.model = m1;
                }
                if !moved {
                    break (d, rep);
                }
            };
            // the joint's final model and SSEs without the change (on A, or as first found)
            let without = |i: usize| -> (&JointModel, &JointData) {
                match (&on_a[i], &a) {
                    (Some(r), Some((da, _, _))) => (&r.models[2], &da[i]),
                    _ => (&results[i].models[2], &data[i]),
                }
            };
            let base: Vec<(f64, f64)> = (0..results.len())
                .map(|i| {
                    let (m, dd) = without(i);
                    (sse(m, &disc, &dd.train).0, sse(m, &disc, &dd.test).0)
                })
                .collect();
            let withouts: BTreeMap<usize, (JointModel, JointData)> = looks
                .iter()
                .map(|&i| {
                    let (m, dd) = without(i);
                    (i, (m.clone(), dd.clone()))
                })
                .collect();
            // the held-out predictions of each model an alternative trails, to tell how far apart
            // the two models' readings are (residuals of the same readings: their difference is
            // the difference of the predictions)
            let kept_res: BTreeMap<usize, Vec<Vec<f64>>> = alts
                .iter()
                .map(|&i| {
                    let (m, dd) = without(i);
                    (i, residuals(m, &disc, &dd.test))
                })
                .collect();
            // (before the second looks, which may add a step after the one an alternative trails)
            for &i in &alts {
                let dd = &d[i];
                let test0 = base[i].1;
                let r = &mut results[i];
                let Some(last) = r.steps.last_mut() else {
                    continue;
                };
                let Some((e, m, alt_dbic)) = last.alternative.take() else {
                    continue;
                };
                let (m1, s1) = fit(
                    &m,
                    &disc,
                    &dd.train,
                    FitSpec {
                        delay: false,
                        effect: Some(e),
                        refit_delay: false,
                    },
                    joint_seed(seed, r.joint, 4),
                );
                let (t1, n_test) = sse(&m1, &disc, &dd.test);
                let n = dd.train.iter().map(|s| s.measured.len()).sum::<usize>();
                let (kept, other) = (rmse_deg(test0, n_test), rmse_deg(t1, n_test));
                let apart =
                    prediction_distance_deg(&kept_res[&i], &residuals(&m1, &disc, &dd.test));
                last.replayed = Some((e, kept, other, apart));
                // the one that explains the held-out trials better on its own robot stays
                if t1 < test0 {
                    let before = last.heldout_sse_before;
                    last.runner_up = Some((
                        last.effect,
                        (last.heldout_sse_after / before.max(1e-300)).sqrt(),
                    ));
                    last.replayed = Some((last.effect, other, kept, apart));
                    // with the training ΔBIC this effect's own fit gave in the search
                    last.delta_bic = alt_dbic;
                    last.effect = e;
                    last.params = e.params_of(&m1);
                    last.heldout_sse_after = t1;
                    last.train_rmse_deg.1 = rmse_deg(s1, n);
                    last.model = m1.clone();
                    r.models[2] = m1;
                }
            }
            for &i in &looks {
                let Some((look, _)) = trial[i].second_look.clone() else {
                    continue;
                };
                let dd = &d[i];
                let eff = look.effect;
                let p_look = super::replayfit::param(&look.model.effects, eff)
                    .filter(|_| super::replayfit::judged_by_replay(eff));
                if let Some(p_look) = p_look {
                    // judged on the simulated robot, the joint's servo fitted to the readings
                    // with and without the candidate (`replayfit`)
                    let j = results[i].joint;
                    progress(&format!(
                        "judging {} on {} on the robot: its servo fitted with and without it",
                        eff.name(),
                        j.name()
                    ));
                    let (with_a, _) = robot_with(model, &results, false);
                    let mut with_b = with_a.clone();
                    let mut only = EffectSet::default();
                    copy_effect(&look.model.effects, eff, &mut only);
                    let entry = with_b
                        .actuator
                        .joints
                        .get(j.name())
                        .cloned()
                        .unwrap_or_default()
                        .merged_with(&only);
                    with_b.actuator.joints.insert(j.name().to_string(), entry);
                    let emb = crate::config::WorldConfig::embedded();
                    let (mut cfg_a, mut cfg_b) =
                        (with_a.apply_to_world(&emb), with_b.apply_to_world(&emb));
                    let base_cfg = model.apply_to_world(&emb);
                    // every recorded servo as the term's matching left it (the neighbours'
                    // gains move this joint too); this one's is fitted
                    let matched: &TermReport = a.as_ref().map_or(&rep, |(_, r, _)| r);
                    for (name, g) in matched_gains(&base_cfg, matched) {
                        cfg_a.servo.joints.insert(name.clone(), g.clone());
                        cfg_b.servo.joints.insert(name, g);
                    }
                    let start = matched
                        .get(j.name())
                        .map_or((1.0, 1.0), |m| (m.kp_scale, m.kd_scale));
                    let test_ids: BTreeSet<u64> = raw[i].test.iter().map(|s| s.trial).collect();
                    // B is given up as soon as A shows that no candidate could gain enough
                    let stop = AtomicBool::new(false);
                    let (fa, fb) = pool.install(|| {
                        rayon::join(
                            || {
                                let fa = super::replayfit::fit_on_robot(
                                    &cfg_a, &base_cfg, rec, j, &test_ids, start, None, None,
                                )
                                .map(|f| f.expect("a fit without a stop flag ends"));
                                if fa
                                    .as_ref()
                                    .is_ok_and(|f| rmse_deg(f.test.0, f.test.1) < opts.min_gain)
                                {
                                    stop.store(true, Ordering::Relaxed);
                                }
                                fa
                            },
                            || {
                                super::replayfit::fit_on_robot(
                                    &cfg_b,
                                    &base_cfg,
                                    rec,
                                    j,
                                    &test_ids,
                                    start,
                                    Some((eff, p_look)),
                                    Some(&stop),
                                )
                            },
                        )
                    });
                    let fa = fa?;
                    let ra = rmse_deg(fa.test.0, fa.test.1);
                    if ra < opts.min_gain {
                        // robot A already follows the held-out readings closer than any finding
                        // must improve them: B cannot pass, and was given up
                        let r = &mut results[i];
                        r.candidates.push(Candidate {
                            round: r.steps.len(),
                            effect: eff,
                            params: eff.params_of(&look.model),
                            delta_bic: look.delta_bic,
                            heldout_ratio: (look.heldout_sse_after
                                / look.heldout_sse_before.max(1e-300))
                            .sqrt(),
                            passed: false,
                            gain_deg: f64::NAN,
                            why_not: vec![format!(
                                "given up: the robot without it is {ra:.3}° off the held-out \
                                 readings, below the {}° gain",
                                opts.min_gain
                            )],
                            after_motor: play_after_motor(eff, &look.model),
                            second_look: true,
                            robot_wide: false,
                        });
                        r.second_look = None;
                        continue;
                    }
                    let Some(fb) = fb? else {
                        unreachable!("B is stopped only when A leaves nothing to gain")
                    };
                    let r = &mut results[i];
                    let k_extra = eff.extra_params() as f64;
                    let dbic = r.n_eff * (fb.train.0.max(1e-300) / fa.train.0.max(1e-300)).ln()
                        + k_extra * r.n_eff.ln();
                    let ratio = (fb.test.0 / fa.test.0.max(1e-300)).sqrt();
                    let rb = rmse_deg(fb.test.0, fb.test.1);
                    let mut m1 = look.model.clone();
                    super::replayfit::set_param(&mut m1.effects, eff, fb.param.unwrap_or(p_look));
                    let params = eff.params_of(&m1);
                    let why = why_not(
                        not_departing(eff, &params, None, opts),
                        dbic,
                        ratio,
                        ra - rb,
                        opts,
                    );
                    let passed = why.is_empty();
                    r.candidates.push(Candidate {
                        round: r.steps.len(),
                        effect: eff,
                        params: params.clone(),
                        delta_bic: dbic,
                        heldout_ratio: ratio,
                        passed,
                        gain_deg: ra - rb,
                        why_not: why,
                        after_motor: play_after_motor(eff, &m1),
                        second_look: true,
                        robot_wide: false,
                    });
                    r.second_look = None;
                    if passed {
                        // the joint model with the effect at the robot's value, on B's term
                        let (m1, _) = fit_lag(
                            &m1,
                            &disc,
                            &dd.train,
                            FitSpec::MOTOR,
                            joint_seed(seed, r.joint, 6),
                        );
                        r.steps.push(Step {
                            params,
                            heldout_sse_before: fa.test.0,
                            heldout_sse_after: fb.test.0,
                            delta_bic: dbic,
                            train_rmse_deg: (
                                rmse_deg(fa.train.0, fa.train.1),
                                rmse_deg(fb.train.0, fb.train.1),
                            ),
                            second_look: true,
                            on_robot: Some((fb.kp_scale, fb.kd_scale, ra, rb)),
                            model: m1.clone(),
                            ..look
                        });
                        r.models[2] = m1;
                        fixed.insert(j, (fb.kp_scale, fb.kd_scale));
                    }
                    continue;
                }
                let (mut train0, mut test0) = base[i];
                let (m_without, d_without) = &withouts[&i];
                let r = &mut results[i];
                let delay_found = r
                    .steps
                    .iter()
                    .any(|s| s.effect == Effect::Delay && !s.common);
                let (m1, s1) = fit(
                    &look.model,
                    &disc,
                    &dd.train,
                    FitSpec {
                        delay: false,
                        effect: Some(look.effect),
                        refit_delay: delay_found,
                    },
                    joint_seed(seed, r.joint, 6),
                );
                let (t1, n_test) = sse(&m1, &disc, &dd.test);
                // the model without the candidate, refitted from where the candidate's fit
                // ended, as the joint would be without it: a fit that only converged better
                // with one more parameter is no evidence for the effect
                let mut m0 = m_without.clone();
                m0.motor = MotorParams {
                    delay_s: m_without.motor.delay_s,
                    ..m1.motor
                };
                m0.term_weight = m1.term_weight;
                let (m0, s0) = fit_lag(
                    &m0,
                    &disc,
                    &d_without.train,
                    FitSpec::MOTOR,
                    joint_seed(seed, r.joint, 3),
                );
                let improved = s0 < train0;
                if improved {
                    train0 = s0;
                    test0 = sse(&m0, &disc, &d_without.test).0;
                }
                let n = dd.train.iter().map(|s| s.measured.len()).sum::<usize>();
                let k_extra = look.effect.extra_params_in(&m1) as f64;
                let dbic =
                    r.n_eff * (s1.max(1e-300) / train0.max(1e-300)).ln() + k_extra * r.n_eff.ln();
                let ratio = (t1 / test0.max(1e-300)).sqrt();
                let gain = heldout_gain(
                    look.effect,
                    if improved { &m0 } else { m_without },
                    &d_without.test,
                    &m1,
                    &dd.test,
                    rmse_deg(test0, n_test) - rmse_deg(t1, n_test),
                    &disc,
                );
                let params = look.effect.params_of(&m1);
                let own = Some(r.models[2].delay_s()).filter(|&d| d > 0.0);
                let why = why_not(
                    not_departing(look.effect, &params, own, opts),
                    dbic,
                    ratio,
                    gain,
                    opts,
                );
                let passed = why.is_empty();
                r.candidates.push(Candidate {
                    round: r.steps.len(),
                    effect: look.effect,
                    params: params.clone(),
                    delta_bic: dbic,
                    heldout_ratio: ratio,
                    passed,
                    gain_deg: gain,
                    why_not: why,
                    after_motor: play_after_motor(look.effect, &m1),
                    second_look: true,
                    robot_wide: false,
                });
                r.second_look = None;
                if passed {
                    r.steps.push(Step {
                        params,
                        heldout_sse_before: test0,
                        heldout_sse_after: t1,
                        delta_bic: dbic,
                        train_rmse_deg: (rmse_deg(train0, n), rmse_deg(s1, n)),
                        second_look: true,
                        model: m1.clone(),
                        ..look
                    });
                    r.models[2] = m1;
                }
            }
            for r in results.iter_mut() {
                r.second_look = None;
            }
            b = Some((d, rep, kb));
        }
        // each joint as it stood before the final term, for one whose findings are all dropped
        let (unrefit, data_unrefit, rep_unrefit) = (results.clone(), data.clone(), rep.clone());
        // the final term: from whichever robot has exactly the effects kept, else replayed anew
        let want = key(&results);
        let (d2, rep2) = match (a, b) {
            (_, Some((d, rep, k))) if k == want && fixed.is_empty() => (d, rep),
            (Some((d, rep, k)), _) if k == want && fixed.is_empty() => (d, rep),
            _ => {
                progress("replaying the robot with the final effects");
                pool.install(|| term_with(rec, model, &raw, &results, false, opts, &fixed))?
            }
        };
        refit_with_term(&mut results, &mut data, rep, (&d2, &rep2), &disc, dt, seed);
        if opts.delay_on_robot {
            on_final_robot(rec, model, &raw, &mut results, &rep2, pool, progress)?;
        }
        // a finding must bear out on the final term: one whose refit there leaves its joint's
        // held-out error where it was or worse is dropped, and the robot replayed without it
        for _ in 0..DROP_PASSES {
            let emptied = drop_uncut(&mut results, &mut fixed);
            if emptied.is_none() {
                break;
            }
            for i in emptied.into_iter().flatten() {
                // nothing left on the joint: it is as it was before the final term
                let r = &mut results[i];
                let u = &unrefit[i];
                r.models[1] = u.models[1].clone();
                r.models[2] = u.models[1].clone();
                r.calibrated = u.calibrated;
                r.final_ = u.calibrated;
                r.features_after = u.features_before.clone();
                r.on_robot_final = None;
                data[i] = data_unrefit[i].clone();
                let name = r.joint.name();
                match rep_unrefit.get(name) {
                    Some(m) => rep.insert(name.to_string(), m.clone()),
                    None => rep.remove(name),
                };
            }
            if results.iter().all(|r| r.steps.is_empty()) {
                break;
            }
            progress("replaying the robot without the findings its final term does not bear out");
            let (d3, rep3) =
                pool.install(|| term_with(rec, model, &raw, &results, false, opts, &fixed))?;
            refit_with_term(&mut results, &mut data, rep, (&d3, &rep3), &disc, dt, seed);
            if opts.delay_on_robot {
                on_final_robot(rec, model, &raw, &mut results, &rep3, pool, progress)?;
            }
        }
    }
    let mut a = assemble(model, &raw, data, results, robot_delay, &disc);
    if let Some(rep) = multibody.as_mut() {
        let cal: Vec<JointModel> = a.joints.iter().map(|r| r.models[1].clone()).collect();
        let fin: Vec<JointModel> = a.joints.iter().map(|r| r.models[2].clone()).collect();
        super::multibody::set_weights(rep, &a.data, &cal, &fin);
        a.model_out
            .servo
            .extend(written_servos(model, rep, &a.joints));
    }
    a.report.calibration.multibody = multibody;
    Ok(a)
}

/// The simulated servo gains the written model carries, by joint: each recorded joint's as the
/// final term `rep` had them (matched to its lag, or fitted through replays for a candidate
/// judged on the robot), so that the simulator runs the robot the final errors were judged
/// with. A joint whose final errors are its replay on the final robot (`RobotFinal::used`) gets
/// that fit's gains instead. Left out (the model's gains stand): a gain at the end of the range
/// the fits allow, which the readings did not pin down, and the servos the recording does not
/// show, which the final robot's fit can move to those ends (a hip roll's kp × 5 beside a
/// knee's own dead time, simulator seed 1's set 6).
fn written_servos(
    model: &ModelFile,
    rep: &TermReport,
    joints: &[JointResult],
) -> Vec<(String, crate::config::ServoGains)> {
    let base = model.apply_to_world(&crate::config::WorldConfig::embedded());
    let mut scales: BTreeMap<String, (f64, f64)> = rep
        .iter()
        .map(|(n, m)| (n.clone(), (m.kp_scale, m.kd_scale)))
        .collect();
    for r in joints {
        if let Some(f) = r.on_robot_final.as_ref().filter(|f| f.used) {
            scales.insert(r.joint.name().to_string(), (f.kp_scale, f.kd_scale));
        }
    }
    scales
        .into_iter()
        .filter(|(_, (kp, kd))| {
            !super::multibody::at_scale_bound(*kp) && !super::multibody::at_scale_bound(*kd)
        })
        .filter_map(|(name, (kp, kd))| scaled_gains(&base, &name, kp, kd))
        .collect()
}

/// `name`'s servo gains in `base`, kp and kd scaled (None for a name that is no joint).
fn scaled_gains(
    base: &crate::config::WorldConfig,
    name: &str,
    kp: f64,
    kd: f64,
) -> Option<(String, crate::config::ServoGains)> {
    let mut g = base.gains_for(Joint::from_name(name)?).clone();
    g.kp_nm_per_rad *= kp;
    g.kd_nms_per_rad *= kd;
    Some((name.to_string(), g))
}

/// Each recorded servo's gains as the term's lag matching scaled them from `base`'s.
fn matched_gains(
    base: &crate::config::WorldConfig,
    term: &TermReport,
) -> Vec<(String, crate::config::ServoGains)> {
    term.iter()
        .filter_map(|(name, m)| scaled_gains(base, name, m.kp_scale, m.kd_scale))
        .collect()
}

/// Refits every joint with findings on the multibody term `(d, term)` (`refit_on`), and makes
/// that term its data and its entry in `rep`.
fn refit_with_term(
    results: &mut [JointResult],
    data: &mut [JointData],
    rep: &mut TermReport,
    (d, term): (&[JointData], &TermReport),
    disc: &Discretisation,
    dt: f64,
    seed: u64,
) {
    for i in 0..results.len() {
        if results[i].steps.is_empty() {
            continue;
        }
        results[i] = refit_on(&results[i], &d[i], disc, dt, seed);
        if let Some(m) = term.get(results[i].joint.name()) {
            rep.insert(results[i].joint.name().to_string(), m.clone());
        }
        data[i] = d[i].clone();
    }
}

/// Most rounds of dropping findings the final term does not bear out (each replays the robot).
const DROP_PASSES: usize = 3;

/// Whether a step's refit on the final term cuts its joint's held-out error. The robot-wide
/// dead time is judged over all its joints together, as it was found, and is not asked.
fn bears_out(st: &Step) -> bool {
    st.common || st.heldout_sse_after < st.heldout_sse_before
}

/// Drops from each joint the steps that the final term does not bear out (`bears_out`),
/// keeping them in `JointResult::dropped`. A dropped effect is taken out of the joint's later
/// steps too (a dead time back to the one before it, and its replay on the final robot gone),
/// and a joint judged on the robot gives up its fitted servo when no step judged there is
/// left. `None` when nothing was dropped, else the joints left with no step.
fn drop_uncut(
    results: &mut [JointResult],
    fixed: &mut BTreeMap<Joint, (f64, f64)>,
) -> Option<Vec<usize>> {
    let mut any = false;
    let mut emptied = vec![];
    for (i, r) in results.iter_mut().enumerate() {
        let had = !r.steps.is_empty();
        while let Some(s) = r.steps.iter().position(|st| !bears_out(st)) {
            any = true;
            let gone = r.steps.remove(s);
            let from = if s == 0 {
                r.models[1].clone()
            } else {
                r.steps[s - 1].model.clone()
            };
            for st in &mut r.steps[s..] {
                undo_effect(&from, gone.effect, &mut st.model);
            }
            if gone.on_robot.is_some() && r.steps.iter().all(|st| st.on_robot.is_none()) {
                fixed.remove(&r.joint);
            }
            if gone.effect == Effect::Delay {
                // its replay on the final robot was for the dead time of its own
                r.on_robot_final = None;
            }
            r.dropped.push(gone);
        }
        if let Some(last) = r.steps.last() {
            r.models[2] = last.model.clone();
        }
        if had && r.steps.is_empty() {
            emptied.push(i);
        }
    }
    any.then_some(emptied)
}

/// Puts effect `eff` of `to` back as `from` has it (a dead time with the motor's).
fn undo_effect(from: &JointModel, eff: Effect, to: &mut JointModel) {
    copy_effect(&from.effects, eff, &mut to.effects);
    if eff == Effect::Delay {
        to.motor.delay_s = from.motor.delay_s;
    }
}

/// Most replays of the fit of a limb's servos on the final robot.
const SERVOS_MAX_REPLAYS: usize = 80;

/// Replays each joint with a dead time of its own on the final robot (see [`RobotFinal`]),
/// and makes the replay's errors the joint's final ones where it follows the training readings
/// closer than the chain model: the joint's final step then reports the replay's held-out
/// error. The choice is made on the training trials alone.
fn on_final_robot(
    rec: &Recording,
    model: &ModelFile,
    raw: &[JointData],
    results: &mut [JointResult],
    term: &TermReport,
    pool: &rayon::ThreadPool,
    progress: Progress,
) -> Result<()> {
    let own: Vec<usize> = (0..results.len())
        .filter(|&i| {
            results[i]
                .steps
                .iter()
                .any(|s| s.effect == Effect::Delay && !s.common)
        })
        .collect();
    if own.is_empty() {
        return Ok(());
    }
    let (with, _) = robot_with(model, results, false);
    let emb = crate::config::WorldConfig::embedded();
    let cfg = with.apply_to_world(&emb);
    let base_cfg = model.apply_to_world(&emb);
    // every recorded servo that can move such a joint (those of its limb: the hung-up robot's
    // torso is fixed), from the gains the final term matched to its lag, and the leg servos the
    // recording does not show that can, from the model's gains
    let targets: Vec<Joint> = own.iter().map(|&i| results[i].joint).collect();
    let recorded: Vec<Joint> = results.iter().map(|r| r.joint).collect();
    let joints: Vec<Joint> = recorded
        .iter()
        .copied()
        .filter(|&j| targets.iter().any(|&t| super::replayfit::moves(j, t)))
        .collect();
    let unseen = super::replayfit::unseen_leg_servos(&recorded, &targets);
    let start: BTreeMap<Joint, (f64, f64)> = joints
        .iter()
        .map(|j| {
            let s = term
                .get(j.name())
                .map_or((1.0, 1.0), |m| (m.kp_scale, m.kd_scale));
            (*j, s)
        })
        .collect();
    let test_ids: BTreeSet<u64> = raw
        .iter()
        .flat_map(|d| d.test.iter().map(|s| s.trial))
        .collect();
    progress(&format!(
        "replaying {} (a dead time of its own) on the final robot, {} recorded and {} \
         unrecorded servo(s) of its limb fitted to the readings",
        own.iter()
            .map(|&i| results[i].joint.name())
            .collect::<Vec<_>>()
            .join(", "),
        joints.len(),
        unseen.len()
    ));
    let all = pool.install(|| {
        super::replayfit::fit_servos_on_robot(
            &cfg,
            &base_cfg,
            rec,
            &joints,
            &unseen,
            &test_ids,
            &start,
            SERVOS_MAX_REPLAYS,
        )
    })?;
    for &i in &own {
        let j = results[i].joint;
        let (kp_scale, kd_scale) = all.scales[&j];
        let (train, test) = all.sse[&j];
        let robot = Rmse {
            rmse: rmse_deg(train.0, train.1),
            heldout_rmse: rmse_deg(test.0, test.1),
        };
        let r = &mut results[i];
        let chain = r.final_;
        let used = robot.rmse < chain.rmse;
        let mut heldout_trace = vec![];
        if used {
            if let Some(seg) = raw[i].test.first() {
                heldout_trace = super::replayfit::replayed_angles(&all.robot, rec, j, seg.trial)?;
            }
            r.final_ = robot;
            if let Some(last) = r.steps.last_mut() {
                // in the step's own sample count, so that findings pool it as before
                let n = last.heldout_n as f64;
                last.heldout_sse_after = robot.heldout_rmse.to_radians().powi(2) * n;
            }
        }
        r.on_robot_final = Some(RobotFinal {
            kp_scale,
            kd_scale,
            robot,
            chain,
            used,
            replays: all.replays,
            servos: all
                .scales
                .iter()
                .filter(|(s, _)| **s != j)
                .map(|(s, &(kp, kd))| (s.name().to_string(), kp, kd, recorded.contains(s)))
                .collect(),
            heldout_trace,
        });
    }
    Ok(())
}

/// Whether `eff` is play that `m` places after the motor (for the report).
fn play_after_motor(eff: Effect, m: &JointModel) -> bool {
    super::fit::second_placement(eff, m)
}

/// The multibody term's servo matching per joint, as `multibody::apply` reports it.
type TermReport = BTreeMap<String, super::multibody::MultibodyJoint>;

/// `r` with its calibrated model and every step's model refitted on `d`: T, D, V_max, and the
/// parameters of each effect the search found (fitted there with the search's term, which for a
/// joint beside a missing effect is the term of a robot that moves unlike the data), each step
/// from the one before it; with the held-out errors and residual features that go with them. A
/// parameter fitted through replays on the robot (`on_robot`) stays as it is.
fn refit_on(
    r: &JointResult,
    d: &JointData,
    disc: &Discretisation,
    dt: f64,
    seed: u64,
) -> JointResult {
    let refit = |m: &JointModel, effect: Option<Effect>, own_delay: bool| {
        let spec = FitSpec {
            effect,
            refit_delay: own_delay,
            ..FitSpec::MOTOR
        };
        let seed = joint_seed(seed, d.joint, 7);
        match effect {
            None => fit_lag(m, disc, &d.train, spec, seed).0,
            // a stick band has a valley per size, and play and a velocity limit two placements:
            // from where it is, and afresh from the search's sizes in either placement (the
            // search chose with its own term), the better in training
            Some(e @ (Effect::Backlash | Effect::CoulombFriction | Effect::VelocityLimit)) => {
                let here = fit(m, disc, &d.train, spec, seed);
                let mut bare = m.clone();
                match e {
                    Effect::Backlash => bare.effects.backlash = None,
                    Effect::CoulombFriction => bare.effects.coulomb_friction = None,
                    _ => bare.effects.velocity_limit = None,
                }
                let fresh = fit(&bare, disc, &d.train, spec, seed);
                if fresh.1 < here.1 {
                    fresh.0
                } else {
                    here.0
                }
            }
            Some(_) => fit(m, disc, &d.train, spec, seed).0,
        }
    };
    let mut r = r.clone();
    // the calibration, as calibration fits it
    r.models[1] = calibrate_lag(&r.models[1], disc, &d.train, joint_seed(seed, d.joint, 7)).0;
    r.calibrated = pair(&r.models[1], disc, d);
    let mut before = sse(&r.models[1], disc, &d.test).0;
    let mut own_delay = false;
    let mut prev: Option<JointModel> = None;
    let mut done: Vec<Effect> = vec![];
    for st in r.steps.iter_mut() {
        let n = st.heldout_n;
        st.found_heldout_rmse.get_or_insert((
            rmse_deg(st.heldout_sse_before, n),
            rmse_deg(st.heldout_sse_after, n),
        ));
        // the effects of the steps before as they were refitted
        if let Some(p) = &prev {
            for &e in &done {
                copy_effect(&p.effects, e, &mut st.model.effects);
            }
            if own_delay {
                super::fit::set_delay(&mut st.model, p.delay_s());
            }
        }
        let own = st.effect == Effect::Delay && !st.common;
        own_delay |= own;
        // a dead time of the joint's own is refitted from where it is, beside the lag
        let effect = (!st.common && !own && st.on_robot.is_none()).then_some(st.effect);
        st.model = refit(&st.model, effect, own_delay);
        if !st.common && st.on_robot.is_none() {
            let p = st.effect.params_of(&st.model);
            st.found_params
                .get_or_insert(std::mem::replace(&mut st.params, p));
        }
        st.heldout_sse_before = before;
        st.heldout_sse_after = sse(&st.model, disc, &d.test).0;
        before = st.heldout_sse_after;
        if st.effect != Effect::Delay {
            done.push(st.effect);
        }
        prev = Some(st.model.clone());
    }
    // two effects on the joint: the first was refitted without the second, so each is fitted
    // once more in the final model, in the order found
    let refittable: Vec<usize> = (0..r.steps.len())
        .filter(|&i| {
            let st = &r.steps[i];
            st.effect != Effect::Delay && !st.common && st.on_robot.is_none()
        })
        .collect();
    if let (true, Some(last)) = (refittable.len() >= 2, r.steps.last()) {
        let mut m = last.model.clone();
        for &i in &refittable {
            m = refit(&m, Some(r.steps[i].effect), own_delay);
        }
        for &i in &refittable {
            let st = &mut r.steps[i];
            let p = st.effect.params_of(&m);
            st.found_params
                .get_or_insert(std::mem::replace(&mut st.params, p));
        }
        if let Some(last) = r.steps.last_mut() {
            last.heldout_sse_after = sse(&m, disc, &d.test).0;
            last.model = m;
        }
    }
    if let Some(last) = r.steps.last() {
        r.models[2] = last.model.clone();
    }
    r.final_ = pair(&r.models[2], disc, d);
    r.features_after = features(&d.train, &residuals(&r.models[2], disc, &d.train), dt);
    r
}

/// Whether a fitted stick band or offset is large enough to be a finding: play, a friction
/// threshold or an offset smaller than the least error the workflow names (`min_gain`) cannot
/// account for a gain that large, and a fit that lands there has used the parameter for
/// something else (a model with one more parameter that converged better, or a simulated joint
/// that a vanishing friction holds at every stop).
fn visible(eff: Effect, params: &[(&'static str, f64)], opts: &GapOptions) -> bool {
    match eff {
        Effect::Backlash | Effect::CoulombFriction | Effect::SensorOffset => params
            .first()
            .is_some_and(|p| p.1.abs().to_degrees() >= opts.min_gain),
        _ => true,
    }
}

/// The tests a candidate fails, in the report's words (empty: it is a finding). `departs` is
/// `None` when the candidate is something the model can already express, with why.
fn why_not(
    departs: Option<&str>,
    delta_bic: f64,
    ratio: f64,
    gain_deg: f64,
    opts: &GapOptions,
) -> Vec<String> {
    let mut v = vec![];
    if let Some(why) = departs {
        v.push(why.to_string());
    }
    // written so that a NaN fails each test
    if delta_bic.is_nan() || delta_bic >= -opts.bic_threshold {
        v.push(format!("ΔBIC not below −{}", opts.bic_threshold));
    }
    if ratio.is_nan() || ratio > opts.heldout_ratio {
        v.push(format!("held-out ratio above {}", opts.heldout_ratio));
    }
    if gain_deg.is_nan() || gain_deg < opts.min_gain {
        v.push(format!("gain below {}°", opts.min_gain));
    }
    v
}

/// Why a fitted effect does not depart from what calibration already expresses, if it does not.
fn not_departing(
    eff: Effect,
    params: &[(&'static str, f64)],
    own_delay: Option<f64>,
    opts: &GapOptions,
) -> Option<&'static str> {
    match eff {
        // a joint-specific dead time is a finding only when it is longer than the robot's: every
        // command reaches its motor through the robot's own dead time, and a worn or slow joint
        // adds to that. A shorter one is a lag that the chain model fits badly (a slow start
        // traded for an early one), not a missing effect
        Effect::Delay
            if own_delay.is_some_and(|d| main_param(params, eff) <= d - DELAY_DEPARTS_S) =>
        {
            Some("shorter than the robot's dead time (no command acts before it arrives)")
        }
        Effect::Delay
            if own_delay.is_some_and(|d| (main_param(params, eff) - d).abs() < DELAY_DEPARTS_S) =>
        {
            Some("within 4 ms of the joint's dead time")
        }
        // a limit the same both ways (within the 15 % that joins findings) is the joint's V_max,
        // which calibration sets; only a one-sided limit is a finding
        Effect::VelocityLimit => {
            let (p, q) = (params[0].1, params[1].1);
            ((p - q).abs() <= 0.15 * p.max(q)).then_some("the same both ways (V_max, calibrated)")
        }
        Effect::Delay => None,
        _ => (!visible(eff, params, opts)).then_some("parameter too small"),
    }
}

/// Most replays of a second look (the term and the candidate's parameter refitted in turn).
const SECOND_LOOK_PASSES: usize = 4;

/// Copies effect `eff` of `from` into `to`.
fn copy_effect(from: &EffectSet, eff: Effect, to: &mut EffectSet) {
    match eff {
        Effect::Delay => to.delay = from.delay.clone(),
        Effect::VelocityLimit => to.velocity_limit = from.velocity_limit.clone(),
        Effect::Backlash => to.backlash = from.backlash.clone(),
        Effect::CoulombFriction => to.coulomb_friction = from.coulomb_friction.clone(),
        Effect::SensorOffset => to.sensor_offset = from.sensor_offset.clone(),
        Effect::Gain => to.gain = from.gain.clone(),
    }
}

/// The model's robot with each joint's found effects switched on (and, with `looks`, its
/// second-look candidate), and the joint models the servos are matched to.
fn robot_with(
    model: &ModelFile,
    results: &[JointResult],
    looks: bool,
) -> (ModelFile, Vec<JointModel>) {
    // the model's robot with only the found effects switched on (the joint models' own lags
    // and rate limits are not the simulated servo's)
    let mut with = model.clone();
    let mut finals: Vec<JointModel> = Vec::with_capacity(results.len());
    for r in results {
        let look = r.second_look.as_ref().filter(|_| looks).map(|l| &l.0);
        let source = look.map_or(&r.models[2], |l| &l.model);
        finals.push(source.clone());
        let mut only = EffectSet::default();
        for eff in r.steps.iter().chain(look).map(|st| st.effect) {
            copy_effect(&source.effects, eff, &mut only);
        }
        if only == EffectSet::default() {
            continue;
        }
        let name = r.joint.name().to_string();
        let entry = with
            .actuator
            .joints
            .get(&name)
            .cloned()
            .unwrap_or_default()
            .merged_with(&only);
        with.actuator.joints.insert(name, entry);
    }
    (with, finals)
}

/// The multibody term of every joint from [`robot_with`]'s robot, its servos matched to the
/// joints' final models (`multibody::apply`) except those in `fixed`. Runs on the caller's
/// rayon pool.
fn term_with(
    rec: &Recording,
    model: &ModelFile,
    raw: &[JointData],
    results: &[JointResult],
    looks: bool,
    opts: &GapOptions,
    fixed: &BTreeMap<Joint, (f64, f64)>,
) -> Result<(Vec<JointData>, TermReport)> {
    let (with, finals) = robot_with(model, results, looks);
    super::multibody::apply(
        rec,
        &with,
        raw,
        &finals,
        opts.heldout_every,
        opts.seed,
        fixed,
    )
}

/// A dead time common to the joints, tried on one joint of a model that has none.
#[derive(Clone, Debug)]
pub struct CommonDelay {
    /// The joint.
    pub joint: Joint,
    /// The calibrated model with the common dead time and its motor refitted.
    pub model: JointModel,
    /// Training SSE and samples with it.
    pub train: (f64, usize),
    /// Training SSE of the calibrated model.
    pub train_before: f64,
    /// Held-out SSE and samples with it.
    pub test: (f64, usize),
    /// Held-out SSE of the calibrated model.
    pub test_before: f64,
    /// Effective sample count of the calibrated residual.
    pub n_eff: f64,
    /// The pooled training ΔBIC over the joints it helps.
    pub delta_bic: f64,
    /// Set on this joint.
    pub accepted: bool,
}

fn common_delay(
    d: &JointData,
    m_cal: &JointModel,
    dc: f64,
    disc: &Discretisation,
    opts: &GapOptions,
) -> CommonDelay {
    let mut m = m_cal.clone();
    super::fit::set_delay(&mut m, dc);
    let (m1, s1) = fit_lag(
        &m,
        disc,
        &d.train,
        FitSpec::MOTOR,
        joint_seed(opts.seed, d.joint, 3),
    );
    let (s0, n) = sse(m_cal, disc, &d.train);
    let (t0, _) = sse(m_cal, disc, &d.test);
    let test = sse(&m1, disc, &d.test);
    CommonDelay {
        joint: d.joint,
        train: (s1, n),
        train_before: s0,
        test,
        test_before: t0,
        n_eff: effective_n(m_cal, disc, &d.train),
        delta_bic: 0.0,
        accepted: false,
        model: m1,
    }
}

#[allow(clippy::too_many_arguments)]
fn search_joint(
    d: &JointData,
    m_in: &JointModel,
    m_cal: &JointModel,
    disc: &Discretisation,
    dt: f64,
    opts: &GapOptions,
    has_delay: bool,
    common: Option<&CommonDelay>,
) -> JointResult {
    let res0 = residuals(m_cal, disc, &d.train);
    let features_before = features(&d.train, &res0, dt);
    let (s0, n) = sse(m_cal, disc, &d.train);
    let n_eff = effective_n(m_cal, disc, &d.train);
    let mut current = m_cal.clone();
    let mut cur_train = s0;
    let (mut cur_test, n_test) = sse(m_cal, disc, &d.test);
    let mut steps: Vec<Step> = vec![];
    let mut candidates: Vec<Candidate> = vec![];
    let calibrated_rmse = pair(m_cal, disc, d);
    if let Some(c) = common {
        let before = rmse_deg(c.test_before, c.test.1);
        let after = rmse_deg(c.test.0, c.test.1);
        let why = if c.accepted {
            vec![]
        } else {
            let mut w = vec![];
            if c.train.0 >= c.train_before {
                w.push("no better in training".to_string());
            }
            if before < opts.floor {
                w.push("at the noise floor".to_string());
            }
            w.extend(why_not(
                None,
                c.delta_bic,
                after / before.max(1e-300),
                before - after,
                opts,
            ));
            w
        };
        candidates.push(Candidate {
            round: 0,
            effect: Effect::Delay,
            params: Effect::Delay.params_of(&c.model),
            delta_bic: c.delta_bic,
            heldout_ratio: (c.test.0 / c.test_before.max(1e-300)).sqrt(),
            passed: c.accepted,
            gain_deg: before - after,
            why_not: why,
            after_motor: false,
            second_look: false,
            robot_wide: true,
        });
        if c.accepted {
            steps.push(Step {
                effect: Effect::Delay,
                params: Effect::Delay.params_of(&c.model),
                heldout_sse_before: cur_test,
                heldout_sse_after: c.test.0,
                heldout_n: n_test,
                delta_bic: c.delta_bic,
                train_rmse_deg: (rmse_deg(cur_train, n), rmse_deg(c.train.0, n)),
                runner_up: None,
                common: true,
                second_look: false,
                alternative: None,
                replayed: None,
                on_robot: None,
                found_heldout_rmse: None,
                found_params: None,
                model: c.model.clone(),
            });
            current = c.model.clone();
            cur_train = c.train.0;
            cur_test = c.test.0;
        }
    }
    let has_delay = has_delay || !steps.is_empty();
    let mut second_look = None;
    for round in 0..opts.max_effects_per_joint {
        if rmse_deg(cur_test, n_test) < opts.floor {
            break;
        }
        let delay_found = steps.iter().any(|s| s.effect == Effect::Delay && !s.common);
        // the null candidate: the same model refitted from where the last step left it; if that
        // alone helps, the earlier fit had stopped short and it becomes the base to beat
        let (m_null, s_null) = fit_lag(
            &current,
            disc,
            &d.train,
            FitSpec {
                delay: false,
                effect: None,
                refit_delay: delay_found,
            },
            joint_seed(opts.seed, d.joint, 9 + 10 * round as u64),
        );
        if s_null < cur_train {
            current = m_null;
            cur_train = s_null;
            cur_test = sse(&current, disc, &d.test).0;
        }
        let mut best: Option<(f64, Step)> = None;
        let mut near: Option<(f64, Step)> = None;
        // (effect, held-out ratio, training ΔBIC, model)
        let mut passed_models: Vec<(Effect, f64, f64, JointModel)> = vec![];
        // play before the servo and play after the motor are two structures, as are a velocity
        // limit on the target and one in the servo: two candidates, chosen between by held-out
        // error like any two effects
        let variants = Effect::ALL.into_iter().enumerate().flat_map(|(k, eff)| {
            let spec = FitSpec {
                delay: false,
                effect: Some(eff),
                refit_delay: delay_found,
            };
            let places: &[Option<bool>] = if super::fit::placements(&current, spec) {
                &[Some(false), Some(true)]
            } else {
                &[None]
            };
            places.iter().map(move |&p| (k, eff, spec, p))
        });
        for (k, eff, spec, place) in variants {
            // each effect once; the joint's own dead time may still depart from a common one
            if steps.iter().any(|s| s.effect == eff && !s.common) {
                continue;
            }
            let fit_seed = joint_seed(opts.seed, d.joint, 10 + 10 * round as u64 + k as u64);
            let (m1, s1) = match place {
                Some(second) => {
                    super::fit::fit_at(&current, disc, &d.train, spec, fit_seed, second)
                }
                None => fit(&current, disc, &d.train, spec, fit_seed),
            };
            // (a joint-specific dead time is a finding only when longer than the robot's)
            let params = eff.params_of(&m1);
            let (t1, _) = sse(&m1, disc, &d.test);
            let k_extra = eff.extra_params_in(&m1) as f64;
            let dbic = n_eff * (s1.max(1e-300) / cur_train.max(1e-300)).ln() + k_extra * n_eff.ln();
            let ratio = (t1 / cur_test.max(1e-300)).sqrt();
            // (over every sample here: a dead time or a one-sided limit that gains enough only
            // where it acts is a near miss, confirmed or not by its second look, `heldout_gain`)
            let gain_deg = rmse_deg(cur_test, n_test) - rmse_deg(t1, n_test);
            let own = has_delay.then(|| current.delay_s());
            let reason = not_departing(eff, &params, own, opts);
            let departs = reason.is_none();
            let why = why_not(reason, dbic, ratio, gain_deg, opts);
            let passed = why.is_empty();
            candidates.push(Candidate {
                round,
                effect: eff,
                params: params.clone(),
                delta_bic: dbic,
                heldout_ratio: ratio,
                passed,
                gain_deg,
                why_not: why,
                after_motor: play_after_motor(eff, &m1),
                second_look: false,
                robot_wide: false,
            });
            // a candidate the training data support, which the held-out trials support only in
            // part, is looked at again with the multibody term of a robot that has it
            let nearly =
                !passed && departs && dbic < -opts.bic_threshold && ratio <= opts.second_look_ratio;
            if passed {
                passed_models.push((eff, ratio, dbic, m1.clone()));
            }
            if passed || nearly {
                // choose by held-out error with the parameter penalty
                let score = n_eff * (t1.max(1e-300) / n_test as f64).ln() + k_extra * n_eff.ln();
                // a second look goes to the one the training data support most
                let (slot, score) = if passed {
                    (&mut best, score)
                } else {
                    (&mut near, dbic)
                };
                if slot.as_ref().is_none_or(|b| score < b.0) {
                    *slot = Some((
                        score,
                        Step {
                            effect: eff,
                            params,
                            heldout_sse_before: cur_test,
                            heldout_sse_after: t1,
                            heldout_n: n_test,
                            delta_bic: dbic,
                            train_rmse_deg: (rmse_deg(cur_train, n), rmse_deg(s1, n)),
                            runner_up: None,
                            common: false,
                            second_look: false,
                            alternative: None,
                            replayed: None,
                            on_robot: None,
                            found_heldout_rmse: None,
                            found_params: None,
                            model: m1,
                        },
                    ));
                }
            }
        }
        let Some((_, mut step)) = best else {
            second_look = near.map(|(_, st)| (st, cur_train));
            break;
        };
        // say when another candidate explains the data almost as well (play and dry friction
        // both leave a stick band and are hard to tell apart on a servo that does not overshoot)
        if let Some(r) = candidates
            .iter()
            .filter(|c| c.round == round && c.passed && c.effect != step.effect)
            .min_by(|a, b| a.heldout_ratio.total_cmp(&b.heldout_ratio))
        {
            let mine = (step.heldout_sse_after / step.heldout_sse_before.max(1e-300)).sqrt();
            if r.heldout_ratio <= 1.15 * mine {
                step.runner_up = Some((r.effect, r.heldout_ratio));
                step.alternative = passed_models
                    .iter()
                    .filter(|(e, _, _, _)| *e == r.effect)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(e, _, dbic, m)| (*e, m.clone(), *dbic));
            }
        }
        if delay_found {
            // the joint's own dead time was fitted before this effect was known: scan it again
            // with the effect in place (one valley per tick, so a local refit cannot move it)
            let (m2, s2) = fit(
                &step.model,
                disc,
                &d.train,
                FitSpec {
                    delay: true,
                    effect: None,
                    refit_delay: false,
                },
                joint_seed(opts.seed, d.joint, 8 + 10 * round as u64),
            );
            if s2 < sse(&step.model, disc, &d.train).0 {
                step.heldout_sse_after = sse(&m2, disc, &d.test).0;
                step.train_rmse_deg.1 = rmse_deg(s2, n);
                step.model = m2;
            }
        }
        current = step.model.clone();
        let common_step = steps
            .iter_mut()
            .find(|c| c.common)
            .filter(|_| step.effect == Effect::Delay);
        if let Some(c) = common_step {
            // the joint's own dead time replaces the common one it departs from
            c.params = step.params.clone();
            c.heldout_sse_after = step.heldout_sse_after;
            c.train_rmse_deg.1 = step.train_rmse_deg.1;
            c.delta_bic += step.delta_bic;
            c.runner_up = step.runner_up;
            c.common = false;
            c.model = step.model.clone();
            cur_train = sse(&current, disc, &d.train).0;
            cur_test = c.heldout_sse_after;
            continue;
        }
        // earlier steps' parameters the fit left free (the joint's own dead time) are now
        // those of the joint's current model
        for s in steps.iter_mut().filter(|s| s.effect == Effect::Delay) {
            s.params = Effect::Delay.params_of(&current);
        }
        cur_train = sse(&current, disc, &d.train).0;
        cur_test = step.heldout_sse_after;
        steps.push(step);
    }
    let res1 = residuals(&current, disc, &d.train);
    JointResult {
        joint: d.joint,
        baseline: pair(m_in, disc, d),
        calibrated: calibrated_rmse,
        final_: pair(&current, disc, d),
        features_before,
        features_after: features(&d.train, &res1, dt),
        n_eff,
        steps,
        candidates,
        second_look: if opts.multibody { second_look } else { None },
        models: [m_in.clone(), m_cal.clone(), current],
        on_robot_final: None,
        dropped: vec![],
    }
}

/// Step overshoot of a second-order lag with damping `d` (0 from d = 1 on).
fn step_overshoot(d: f64) -> f64 {
    if d >= 1.0 {
        0.0
    } else {
        (-std::f64::consts::PI * d / (1.0 - d * d).sqrt()).exp()
    }
}

/// For play against dry friction (both leave a stick band of the same width): how far the two
/// can be told apart, which is by how much a step overshoots.
fn stick_band_note(found: Effect, other: Effect, d: f64) -> String {
    let pair = [found, other];
    if !(pair.contains(&Effect::Backlash) && pair.contains(&Effect::CoulombFriction)) {
        return String::new();
    }
    format!(
        " (the two part only where a step overshoots and the joint stops at the peak or rings \
         back, or where a command turns back while the joint still moves; with the fitted \
         D = {d:.2} a step overshoots by {:.1} %)",
        100.0 * step_overshoot(d)
    )
}

/// RMS distance (deg) between two models' predictions of the same readings, from their
/// residuals (each segment's first sample, the start both share, left out as in `sse`).
fn prediction_distance_deg(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (ra, rb) in a.iter().zip(b) {
        for (x, y) in ra.iter().zip(rb).skip(1) {
            s += (x - y).powi(2);
            n += 1;
        }
    }
    rmse_deg(s, n)
}

/// Whether two look-alike models can be told apart on the held-out commands: their predictions
/// `apart` (deg RMS) against the error each leaves (`mine`, `other`).
fn alike_note(apart: f64, mine: f64, other: f64) -> String {
    if apart < mine.min(other) {
        format!(
            "their predictions are {apart:.3}° RMS apart, closer than either comes to the \
             readings: the choice rests on less than the readings' own scatter"
        )
    } else {
        format!("their predictions are {apart:.3}° RMS apart")
    }
}

fn main_param(p: &[(&'static str, f64)], eff: Effect) -> f64 {
    match eff {
        // the limited direction is the informative one
        Effect::VelocityLimit => p[0].1.min(p[1].1),
        _ => p[0].1,
    }
}

/// How far an effect of `eff` with parameters `p` departs from none: its main parameter, but for
/// a gain, which departs by k − 1 (k = 1 is no gain). Relative changes of a fit are measured
/// against this: a gain of 1.02 that moves to 1.03 has moved by half, not by 1 %.
fn departure(p: &[(&'static str, f64)], eff: Effect) -> f64 {
    match eff {
        Effect::Gain => main_param(p, eff) - 1.0,
        _ => main_param(p, eff),
    }
}

/// Whether a refit of an effect of `eff` from parameters `p` to `q` moved it by more than
/// `frac` of its size (the larger of the two departures).
fn moved_by_more_than(
    frac: f64,
    p: &[(&'static str, f64)],
    q: &[(&'static str, f64)],
    eff: Effect,
) -> bool {
    let (v, w) = (departure(p, eff), departure(q, eff));
    (v - w).abs() > frac * v.abs().max(w.abs())
}

/// Whether two joints' fits of effect `eff` are one finding: their main parameters within 15 %
/// of each other and of one sign. A gain is compared by its departure k − 1, as the scorer
/// compares gains: k = 0.92 and k = 1.003 are within 15 % as ratios but depart opposite ways, and
/// their median would be right for neither joint. A velocity limit must also limit the same side,
/// or the median of each side would mix a slow side with a fast one.
fn one_finding(eff: Effect, p: &[(&'static str, f64)], q: &[(&'static str, f64)]) -> bool {
    let (v, w) = (departure(p, eff), departure(q, eff));
    let same_side = match eff {
        Effect::VelocityLimit => (p[0].1 < p[1].1) == (q[0].1 < q[1].1),
        _ => true,
    };
    same_side
        && (v - w).abs() <= 0.15 * v.abs().max(w.abs())
        && (v.signum() == w.signum() || v == 0.0)
}

fn assemble(
    model: &ModelFile,
    raw: &[JointData],
    data: Vec<JointData>,
    results: Vec<JointResult>,
    robot_delay: Option<f64>,
    disc: &Discretisation,
) -> Analysis {
    // group accepted steps: same effect and similar main parameter → one finding
    struct Group {
        effect: Effect,
        members: Vec<(usize, usize)>, // (joint result index, step index)
        first_step: usize,
    }
    let mut groups: Vec<Group> = vec![];
    for (ji, r) in results.iter().enumerate() {
        for (si, s) in r.steps.iter().enumerate() {
            let g = groups.iter_mut().find(|g| {
                g.effect == s.effect && {
                    let (gj, gs) = g.members[0];
                    one_finding(s.effect, &s.params, &results[gj].steps[gs].params)
                }
            });
            match g {
                Some(g) => {
                    g.members.push((ji, si));
                    g.first_step = g.first_step.min(si);
                }
                None => groups.push(Group {
                    effect: s.effect,
                    members: vec![(ji, si)],
                    first_step: si,
                }),
            }
        }
    }
    // order: by the round they were found in, then by the held-out error they removed
    groups.sort_by(|a, b| {
        let gain = |g: &Group| -> f64 {
            g.members
                .iter()
                .map(|&(j, s)| {
                    results[j].steps[s].heldout_sse_before - results[j].steps[s].heldout_sse_after
                })
                .sum()
        };
        a.first_step
            .cmp(&b.first_step)
            .then(gain(b).total_cmp(&gain(a)))
    });
    let mut findings = vec![];
    for g in &groups {
        let mut names: Vec<String> = g
            .members
            .iter()
            .map(|&(j, _)| results[j].joint.name().to_string())
            .collect();
        names.sort();
        let keys: Vec<&'static str> = results[g.members[0].0].steps[g.members[0].1]
            .params
            .iter()
            .map(|p| p.0)
            .collect();
        let mut params = BTreeMap::new();
        for (ki, k) in keys.iter().enumerate() {
            let mut v: Vec<f64> = g
                .members
                .iter()
                .map(|&(j, s)| results[j].steps[s].params[ki].1)
                .collect();
            params.insert(k.to_string(), median(&mut v));
        }
        let (mut sb, mut sa, mut n) = (0.0, 0.0, 0usize);
        for &(j, s) in &g.members {
            let st = &results[j].steps[s];
            sb += st.heldout_sse_before;
            sa += st.heldout_sse_after;
            n += st.heldout_n;
        }
        let (j0, s0) = g.members[0];
        let st = &results[j0].steps[s0];
        let evidence = if st.common {
            format!(
                "one dead time for the robot (the model had none): the median of the joints' own \
                 fits, delay_s = {:.4}, cuts the held-out RMSE {:.2}° → {:.2}° on {} joint(s) \
                 (pooled training ΔBIC {:.0}); {}: {}",
                st.params[0].1,
                rmse_deg(sb, n),
                rmse_deg(sa, n),
                g.members.len(),
                st.delta_bic,
                results[j0].joint.name(),
                results[j0].features_before.summary(),
            )
        } else {
            format!(
            "{}: {}; fitted {}{} {} its held-out RMSE {:.2}° → {:.2}° (training ΔBIC {:.0}){}{}{}{}{}{}",
            results[j0].joint.name(),
            results[j0].features_before.summary(),
            params_text(&st.params),
            match (st.effect, super::fit::second_placement(st.effect, &st.model)) {
                (Effect::Backlash, true) => " (play after the motor)",
                (Effect::Backlash, false) => " (play before the servo)",
                (Effect::VelocityLimit, true) => " (in the servo)",
                (Effect::VelocityLimit, false) => " (on the servo's target)",
                _ => "",
            },
            if st.heldout_sse_after < st.heldout_sse_before {
                "cuts"
            } else {
                "does not cut"
            },
            rmse_deg(st.heldout_sse_before, st.heldout_n),
            rmse_deg(st.heldout_sse_after, st.heldout_n),
            st.delta_bic,
            match st.found_heldout_rmse {
                // the search judged it with the term of the robot as calibrated (or, on a second
                // look, with the candidate); the final term is that of the robot with the effects
                // found
                Some((b, a)) if st.heldout_sse_after >= st.heldout_sse_before => format!(
                    " with the final multibody term (the robot with the effects found); it was \
                     found with the search's term, where it cut {b:.2}° → {a:.2}°"
                ),
                _ => String::new(),
            },
            match &st.found_params {
                // the parameters refitted with the final term moved
                Some(p0) if moved_by_more_than(0.01, p0, &st.params, st.effect) =>
                {
                    format!(
                        "; refitted with the final multibody term, from {} as the search fitted it",
                        params_text(p0)
                    )
                }
                _ => String::new(),
            },
            match (st.replayed, st.runner_up, st.on_robot) {
                (_, _, Some((kp, kd, without, with))) => format!(
                    "; judged again on the simulated robot with its servo fitted to the readings \
                     (kp × {kp:.2}, kd × {kd:.2}): held-out {without:.3}° without it against \
                     {with:.3}° with it"
                ),
                (Some((e, mine, other, apart)), _, _) => format!(
                    "; {} fits nearly as well, so each was replayed on the model's robot: \
                     held-out {:.3}° with {} against {:.3}° with {}; {}{}",
                    e.name(),
                    mine,
                    st.effect.name(),
                    other,
                    e.name(),
                    alike_note(apart, mine, other),
                    stick_band_note(st.effect, e, st.model.motor.d)
                ),
                (None, Some((e, r)), None) => format!(
                    "; {} fits nearly as well (held-out ratio {:.2} vs {:.2}){}",
                    e.name(),
                    r,
                    (st.heldout_sse_after / st.heldout_sse_before.max(1e-300)).sqrt(),
                    stick_band_note(st.effect, e, st.model.motor.d)
                ),
                (None, None, None) => String::new(),
            },
            if g.members.len() > 1 {
                format!("; the same on {} more joint(s)", g.members.len() - 1)
            } else {
                String::new()
            },
            match results[j0]
                .candidates
                .iter()
                .find(|c| c.second_look && c.passed && c.effect == st.effect)
            {
                Some(c) if st.second_look => match acts_where(st.effect, &st.params) {
                    Some(dir) => format!(
                        "; judged again with the term of a robot that has it: {:.2}° gained on \
                         the held-out samples where the joint moves{}",
                        c.gain_deg,
                        match dir {
                            None => "",
                            Some(d) if d > 0.0 => " in the positive direction",
                            Some(_) => " in the negative direction",
                        }
                    ),
                    None => String::new(),
                },
                _ => String::new(),
            },
            if g.effect == Effect::SensorOffset {
                // commands and readings alone cannot place a constant offset in the sensor
                "; a load that holds the joint off its command by a constant amount (a link's \
                 weight over a small range of angles) reads the same in these data"
            } else {
                ""
            }
            )
        };
        // a joint whose final errors are its replay on the final robot (`RobotFinal`)
        let mut evidence = evidence;
        if let Some(rf) = results[j0]
            .on_robot_final
            .as_ref()
            .filter(|rf| rf.used && s0 + 1 == results[j0].steps.len())
        {
            let _ = write!(
                evidence,
                "; replayed on the final robot with every servo of its limb fitted to the readings \
                 ({} of them not recorded; this one kp × {:.2}, kd × {:.2}) it is {:.3}° off its \
                 held-out readings (its chain model {:.3}°)",
                rf.servos.iter().filter(|s| !s.3).count(),
                rf.kp_scale,
                rf.kd_scale,
                rf.robot.heldout_rmse,
                rf.chain.heldout_rmse
            );
        }
        findings.push(Finding {
            effect: g.effect.name().to_string(),
            joints: names,
            params,
            heldout_rmse_before: rmse_deg(sb, n),
            heldout_rmse_after: rmse_deg(sa, n),
            evidence,
        });
    }
    // stages: cumulative error over all joints
    let total_on = |data: &[JointData], pick: &dyn Fn(usize) -> JointModel| -> Rmse {
        let (mut a, mut na, mut b, mut nb) = (0.0, 0, 0.0, 0);
        for (i, d) in data.iter().enumerate() {
            let m = pick(i);
            // a joint whose final errors are its replay's on the final robot
            let replayed = results[i]
                .on_robot_final
                .as_ref()
                .filter(|rf| rf.used && m == results[i].models[2]);
            let ((mut sa, n1), (mut sb, n2)) = (sse(&m, disc, &d.train), sse(&m, disc, &d.test));
            if let Some(rf) = replayed {
                // the replay's RMSE over the chain model's sample counts
                sa = rf.robot.rmse.to_radians().powi(2) * n1 as f64;
                sb = rf.robot.heldout_rmse.to_radians().powi(2) * n2 as f64;
            }
            a += sa;
            na += n1;
            b += sb;
            nb += n2;
        }
        Rmse {
            rmse: rmse_deg(a, na),
            heldout_rmse: rmse_deg(b, nb),
        }
    };
    let total = |pick: &dyn Fn(usize) -> JointModel| total_on(&data, pick);
    let mut stages = vec![
        (
            // the input model is judged as given: on the readings, without the multibody term
            "input model".to_string(),
            total_on(raw, &|i| results[i].models[0].clone()),
        ),
        (
            "calibrated".to_string(),
            total(&|i| results[i].models[1].clone()),
        ),
    ];
    for gi in 0..groups.len() {
        let included =
            |ji: usize, si: usize| groups[..=gi].iter().any(|h| h.members.contains(&(ji, si)));
        let m = total(&|ji| {
            let r = &results[ji];
            let mut m = r.models[1].clone();
            for (si, s) in r.steps.iter().enumerate() {
                if included(ji, si) {
                    m = s.model.clone();
                } else {
                    break;
                }
            }
            m
        });
        stages.push((format!("+ {}", findings[gi].effect), m));
    }
    // unexplained: a joint still far above the others' final error
    let mut finals: Vec<f64> = results.iter().map(|r| r.final_.heldout_rmse).collect();
    let med = median(&mut finals);
    let unexplained = results
        .iter()
        .any(|r| r.final_.heldout_rmse > (3.0 * med).max(0.5));
    let mut model_out = model.clone();
    for r in &results {
        model_out.set_joint_model(r.joint, &r.models[2]);
        // a symmetric V_max is calibration of the lag, not the servo's speed limit: the written
        // model keeps the input's limit unless a (one-sided) velocity_limit was found
        if r.models[2].effects.velocity_limit.is_none() {
            model_out.keep_velocity_limit_of(r.joint, model);
        }
    }
    model_out.source = format!(
        "{} — calibrated and extended by `nao-kick gap` ({} finding(s))",
        model.source,
        findings.len()
    );
    let calibration = Calibration {
        delay_s: robot_delay,
        joints: results
            .iter()
            .map(|r| {
                let m = &r.models[1].motor;
                (
                    r.joint.name().to_string(),
                    JointCalibration {
                        t_s: m.t_s,
                        d: m.d,
                        v_max_rad_s: m.v_max_rad_s,
                    },
                )
            })
            .collect(),
        multibody: None,
        left_out: BTreeMap::new(),
    };
    let report = Report {
        channel: "joints".into(),
        baseline: stages[0].1,
        calibration,
        findings,
        final_: total(&|i| results[i].models[2].clone()),
        unexplained,
        model_out: "model.toml".into(),
    };
    Analysis {
        report,
        model_out,
        joints: results,
        data,
        stages,
        delay_recalibrated_from: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gap::independent::{independent_case, record_independent};
    use std::sync::Mutex;

    #[test]
    fn look_alikes_closer_to_each_other_than_to_the_readings_are_said_to_differ_under_the_scatter()
    {
        // two models 0.012° apart (RMS), each 0.05° from the readings: the difference between
        // them is under the scatter
        let a = vec![vec![0.0, 0.001, -0.001], vec![0.0, 0.0005]];
        let b = vec![
            vec![0.0, 0.001 + 0.02f64.to_radians(), -0.001],
            vec![0.0, 0.0005],
        ];
        let apart = prediction_distance_deg(&a, &b);
        // three samples compared (the starts left out), one of them 0.02° off
        assert!((apart - 0.02 / 3f64.sqrt()).abs() < 1e-9, "{apart}");
        assert!(alike_note(apart, 0.05, 0.06).contains("less than the readings' own scatter"));
        // 0.2° apart with 0.05° errors: the data do tell them apart, and the note says no more
        let far = alike_note(0.2, 0.05, 0.06);
        assert!(!far.contains("scatter") && far.contains("0.200°"), "{far}");
    }

    #[test]
    fn a_refit_gain_has_moved_by_the_share_of_its_departure_from_one() {
        let k = |v: f64| vec![("k", v)];
        // independent seed 1's set 1: a knee's k of 1.00283 refitted at 1.00301 on the robot
        // with it has moved by 6 % of its departure, though by 0.02 % of k
        assert!(moved_by_more_than(
            0.05,
            &k(1.00283),
            &k(1.00301),
            Effect::Gain
        ));
        assert!(!moved_by_more_than(
            0.05,
            &k(1.00301),
            &k(1.00305),
            Effect::Gain
        ));
        assert!(moved_by_more_than(0.05, &k(0.92), &k(0.90), Effect::Gain));
        assert!(!moved_by_more_than(0.05, &k(0.92), &k(0.921), Effect::Gain));
        // other effects move by a share of their parameter
        let w = |v: f64| vec![("width_rad", v)];
        assert!(moved_by_more_than(
            0.05,
            &w(0.020),
            &w(0.022),
            Effect::Backlash
        ));
        assert!(!moved_by_more_than(
            0.05,
            &w(0.020),
            &w(0.0205),
            Effect::Backlash
        ));
        // a velocity limit by its limited side
        let v = |p: f64, n: f64| vec![("v_pos_rad_s", p), ("v_neg_rad_s", n)];
        assert!(!moved_by_more_than(
            0.05,
            &v(1.50, 9.0),
            &v(1.52, 6.0),
            Effect::VelocityLimit
        ));
    }

    #[test]
    fn gains_are_one_finding_by_their_departure_from_one_and_limits_only_on_the_same_side() {
        let k = |v: f64| vec![("k", v)];
        // independent seed 1's set 11: a hidden gain of 0.915 on an ankle roll and a sag-sized
        // k of 1.003 on a knee are 8 % apart as ratios, but depart opposite ways
        assert!(!one_finding(Effect::Gain, &k(0.9238), &k(1.0034)));
        // departures of −0.08 and −0.07 are within 15 % of each other; −0.08 and −0.10 are not
        assert!(one_finding(Effect::Gain, &k(0.92), &k(0.93)));
        assert!(!one_finding(Effect::Gain, &k(0.92), &k(0.90)));
        // other effects compare their parameter itself, and of one sign
        let o = |v: f64| vec![("offset_rad", v)];
        assert!(one_finding(Effect::SensorOffset, &o(0.020), &o(0.022)));
        assert!(!one_finding(Effect::SensorOffset, &o(0.020), &o(-0.020)));
        assert!(!one_finding(Effect::SensorOffset, &o(0.020), &o(0.025)));
        // a limit slow upwards and one slow downwards at the same speed are two findings
        let v = |p: f64, n: f64| vec![("v_pos_rad_s", p), ("v_neg_rad_s", n)];
        assert!(one_finding(
            Effect::VelocityLimit,
            &v(1.5, 9.0),
            &v(1.6, 7.0)
        ));
        assert!(!one_finding(
            Effect::VelocityLimit,
            &v(1.5, 9.0),
            &v(9.0, 1.5)
        ));
    }

    #[test]
    fn play_against_friction_is_judged_by_the_overshoot_of_the_fitted_lag() {
        // a critically damped lag does not overshoot: nothing in a step tells play from friction
        assert_eq!(step_overshoot(1.0), 0.0);
        // D = 0.5: the textbook 16.3 %
        assert!((step_overshoot(0.5) - 0.163).abs() < 1e-3);
        let note = stick_band_note(Effect::Backlash, Effect::CoulombFriction, 0.6);
        assert!(
            note.contains("D = 0.60") && note.contains("9.5 %"),
            "{note}"
        );
        assert_eq!(
            note,
            stick_band_note(Effect::CoulombFriction, Effect::Backlash, 0.6)
        );
        // other look-alike pairs get no such note
        assert!(stick_band_note(Effect::SensorOffset, Effect::Gain, 0.6).is_empty());
    }

    #[test]
    fn a_candidate_is_told_each_test_it_failed_and_passes_only_when_none_failed() {
        let o = GapOptions::default();
        // clears every threshold: a finding
        assert!(why_not(None, -50.0, 0.3, 0.2, &o).is_empty());
        // the set-21 shape: strong in training and held out, too small a gain
        let w = why_not(None, -315.0, 0.59, 0.042, &o);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("gain") && w[0].contains("0.08"), "{w:?}");
        // each threshold just missed, and one that does not depart
        let w = why_not(
            Some("parameter too small"),
            -o.bic_threshold,
            0.71,
            0.079,
            &o,
        );
        assert_eq!(w.len(), 4, "{w:?}");
        assert_eq!(w[0], "parameter too small");
        // a limit equal both ways is V_max; a one-sided one departs
        let same = [("v_pos_rad_s", 5.0), ("v_neg_rad_s", 5.5)];
        let one = [("v_pos_rad_s", 1.5), ("v_neg_rad_s", 5.5)];
        assert!(not_departing(Effect::VelocityLimit, &same, None, &o).is_some());
        assert!(not_departing(Effect::VelocityLimit, &one, None, &o).is_none());
        // a dead time is a finding only 4 ms or more longer than the joint's own
        let d = [("delay_s", 0.033)];
        assert!(not_departing(Effect::Delay, &d, Some(0.030), &o).is_some());
        assert!(not_departing(Effect::Delay, &d, Some(0.025), &o).is_none());
        assert!(not_departing(Effect::Delay, &d, None, &o).is_none());
        // and 4 ms or more shorter is no finding either: a command cannot act before it arrives
        let shorter = not_departing(Effect::Delay, &d, Some(0.040), &o);
        assert!(
            shorter.is_some_and(|w| w.starts_with("shorter")),
            "{shorter:?}"
        );
        assert!(not_departing(Effect::Delay, &d, Some(0.036), &o).is_some());
        // a NaN from a failed fit fails every test it reaches
        assert_eq!(why_not(None, f64::NAN, f64::NAN, f64::NAN, &o).len(), 3);
        // an offset smaller than the smallest gain cannot be one
        let tiny = [("offset_rad", 0.0004)];
        assert!(not_departing(Effect::SensorOffset, &tiny, None, &o).is_some());
    }

    /// Noise-free readings of `truth` on LKneePitch: holds and steps of seeded sizes, 3 s a
    /// trial, as the benchmark records them; trials 0–2 for training, 3 held out.
    fn refit_data(truth: &JointModel, disc: &Discretisation) -> JointData {
        use rand::{Rng, SeedableRng};
        let seg = |t: u64| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(t);
            let mut q = 0.0;
            let command: Vec<f64> = (0..300)
                .map(|k| {
                    if k % 30 == 10 {
                        q = rng.random_range(-0.3..0.3);
                    }
                    q
                })
                .collect();
            let measured = truth.predict(disc, &command, 0.0);
            Segment {
                trial: t,
                command,
                measured,
                multibody: vec![],
            }
        };
        JointData {
            joint: Joint::LKneePitch,
            train: (0..3).map(seg).collect(),
            test: vec![seg(3)],
        }
    }

    /// A joint's result as the search left it: `steps` (effect, model after it) on LKneePitch.
    fn found_steps(calibrated: &JointModel, steps: Vec<(Effect, JointModel)>) -> JointResult {
        let zero = Rmse {
            rmse: 0.0,
            heldout_rmse: 0.0,
        };
        let last = steps.last().map_or(calibrated.clone(), |s| s.1.clone());
        JointResult {
            joint: Joint::LKneePitch,
            baseline: zero,
            calibrated: zero,
            final_: zero,
            features_before: Features::default(),
            features_after: Features::default(),
            n_eff: 100.0,
            steps: steps
                .into_iter()
                .map(|(effect, model)| Step {
                    effect,
                    params: effect.params_of(&model),
                    heldout_sse_before: 0.0,
                    heldout_sse_after: 0.0,
                    heldout_n: 300,
                    delta_bic: -100.0,
                    train_rmse_deg: (0.0, 0.0),
                    runner_up: None,
                    common: false,
                    second_look: false,
                    alternative: None,
                    replayed: None,
                    on_robot: None,
                    found_heldout_rmse: None,
                    found_params: None,
                    model,
                })
                .collect(),
            candidates: vec![],
            second_look: None,
            models: [calibrated.clone(), calibrated.clone(), last],
            on_robot_final: None,
            dropped: vec![],
        }
    }

    /// The written model's servos are the final term's, a final-robot replay's where the joint's
    /// final errors are that replay, and none that sits at the end of the fits' range.
    #[test]
    fn the_written_servos_are_the_final_terms_or_the_used_final_robots_and_never_a_bound() {
        use super::super::multibody::MultibodyJoint;
        let plain = knee_30ms();
        let term = |kp: f64, kd: f64| MultibodyJoint {
            kp_scale: kp,
            kd_scale: kd,
            alpha: 1.0,
            alpha_final: 1.0,
            rms_deg: 0.1,
        };
        let rep: TermReport = [
            ("LKneePitch", term(5.0, 4.79)),
            ("LAnklePitch", term(0.9, 1.2)),
            ("RHipRoll", term(1.1, 0.2)),
            ("RKneePitch", term(0.8, 0.7)),
        ]
        .into_iter()
        .map(|(n, m)| (n.to_string(), m))
        .collect();
        let rmse = |x: f64| Rmse {
            rmse: x,
            heldout_rmse: x,
        };
        let final_robot = |kp: f64, kd: f64, used: bool| RobotFinal {
            kp_scale: kp,
            kd_scale: kd,
            robot: rmse(0.1),
            chain: rmse(0.2),
            used,
            replays: 10,
            servos: vec![("LHipRoll".into(), 5.0, 1.0, false)],
            heldout_trace: vec![],
        };
        let mut knee = found_steps(&plain, vec![(Effect::Delay, plain.clone())]);
        knee.on_robot_final = Some(final_robot(1.2, 1.35, true));
        let mut other = found_steps(&plain, vec![(Effect::Delay, plain.clone())]);
        other.joint = Joint::RKneePitch;
        other.on_robot_final = Some(final_robot(2.0, 2.0, false));
        let model = ModelFile::default_model();
        let leg = crate::config::WorldConfig::embedded().servo.leg;
        let got: BTreeMap<String, (f64, f64)> = written_servos(&model, &rep, &[knee, other])
            .into_iter()
            .map(|(n, g)| {
                let s = (
                    g.kp_nm_per_rad / leg.kp_nm_per_rad,
                    g.kd_nms_per_rad / leg.kd_nms_per_rad,
                );
                (n, s)
            })
            .collect();
        let near =
            |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12;
        // the knee's final errors are its final-robot replay: that fit's gains, not the term's
        // clamped ones; the other knee's replay was not used, so the term's stand
        assert!(near(got["LKneePitch"], (1.2, 1.35)), "{got:?}");
        assert!(near(got["RKneePitch"], (0.8, 0.7)), "{got:?}");
        assert!(near(got["LAnklePitch"], (0.9, 1.2)), "{got:?}");
        // a damping at the range's end, and a servo the recording does not show, are left out
        assert!(!got.contains_key("RHipRoll"), "{got:?}");
        assert!(!got.contains_key("LHipRoll"), "{got:?}");
        assert_eq!(got.len(), 3, "{got:?}");
    }

    /// Steps whose refit on the final term does not cut the held-out error are dropped: the
    /// effect leaves the joint's later models (a dead time goes back to the robot's), a joint
    /// judged on the robot gives up its fitted servo, and the robot-wide dead time is not asked.
    #[test]
    fn a_step_the_final_term_does_not_bear_out_is_dropped_and_leaves_the_later_models() {
        use crate::effects::SensorOffset;
        let plain = knee_30ms();
        let mut own = plain.clone();
        super::super::fit::set_delay(&mut own, 0.04);
        let mut both = own.clone();
        both.effects.sensor_offset = Some(SensorOffset {
            enabled: true,
            offset_rad: 0.02,
        });
        // a joint with its own dead time that does not cut (1.0 → 1.0) and an offset that does
        let mut r = found_steps(
            &plain,
            vec![(Effect::Delay, own.clone()), (Effect::SensorOffset, both)],
        );
        r.steps[0].heldout_sse_before = 1.0;
        r.steps[0].heldout_sse_after = 1.0;
        r.steps[1].heldout_sse_before = 1.0;
        r.steps[1].heldout_sse_after = 0.5;
        let rmse = |x: f64| Rmse {
            rmse: x,
            heldout_rmse: x,
        };
        r.on_robot_final = Some(RobotFinal {
            kp_scale: 1.0,
            kd_scale: 1.0,
            robot: rmse(0.1),
            chain: rmse(0.2),
            used: true,
            replays: 10,
            servos: vec![],
            heldout_trace: vec![],
        });
        // a joint whose one step, judged on the robot, makes it worse
        let mut worse = found_steps(&plain, vec![(Effect::SensorOffset, own.clone())]);
        worse.joint = Joint::RKneePitch;
        worse.steps[0].heldout_sse_before = 1.0;
        worse.steps[0].heldout_sse_after = 1.2;
        worse.steps[0].on_robot = Some((0.5, 0.5, 0.1, 0.12));
        // the robot-wide dead time, which does not cut on this joint alone
        let mut common = found_steps(&plain, vec![(Effect::Delay, own)]);
        common.joint = Joint::LAnklePitch;
        common.steps[0].common = true;
        common.steps[0].heldout_sse_before = 1.0;
        common.steps[0].heldout_sse_after = 1.1;
        let mut fixed = BTreeMap::from([(Joint::RKneePitch, (0.5, 0.5))]);
        let mut results = vec![r, worse, common];
        assert_eq!(drop_uncut(&mut results, &mut fixed), Some(vec![1]));
        let r = &results[0];
        assert_eq!(r.steps.len(), 1);
        assert_eq!(r.steps[0].effect, Effect::SensorOffset);
        assert_eq!(r.dropped.len(), 1);
        assert_eq!(r.dropped[0].effect, Effect::Delay);
        // the offset's model and the final one are back at the robot's 30 ms, the offset kept
        for m in [&r.steps[0].model, &r.models[2]] {
            assert_eq!(m.delay_s(), 0.03);
            assert_eq!(m.motor.delay_s, 0.03);
            assert_eq!(m.effects.sensor_offset.as_ref().unwrap().offset_rad, 0.02);
        }
        assert!(
            r.on_robot_final.is_none(),
            "the dead time's replay goes with it"
        );
        assert!(results[1].steps.is_empty());
        assert!(
            fixed.is_empty(),
            "the servo fitted with the dropped step goes: {fixed:?}"
        );
        assert_eq!(results[2].steps.len(), 1, "the robot-wide dead time stays");
        // once dropped, nothing is left to drop
        assert_eq!(drop_uncut(&mut results, &mut fixed), None);
    }

    /// The knee's default motor with the robot's 30 ms dead time.
    fn knee_30ms() -> JointModel {
        use crate::motor::model::default_motor_params;
        let mut m = JointModel::plain(default_motor_params()[&Joint::LKneePitch]);
        super::super::fit::set_delay(&mut m, 0.03);
        m
    }

    /// The final refit on the term of the robot with the effects found: each step's effect is
    /// fitted again from where the search left it, a later step keeps the earlier one's refit
    /// value, and a parameter fitted through replays on the robot is left alone.
    #[test]
    fn the_final_refit_moves_each_found_parameter_to_the_readings_and_keeps_one_fitted_on_the_robot(
    ) {
        use crate::effects::{CoulombFriction, SensorOffset};
        let disc = Discretisation::default();
        let plain = knee_30ms();
        let with = |friction: f64, offset: Option<f64>| {
            let mut m = plain.clone();
            m.effects.coulomb_friction = Some(CoulombFriction {
                enabled: true,
                torque_nm: 0.0,
                threshold_rad: Some(friction),
            });
            m.effects.sensor_offset = offset.map(|o| SensorOffset {
                enabled: true,
                offset_rad: o,
            });
            m
        };
        let d = refit_data(&with(0.012, Some(0.02)), &disc);
        // as the search left them: the friction at half its size, the offset at 60 %
        let r = found_steps(
            &plain,
            vec![
                (Effect::CoulombFriction, with(0.006, None)),
                (Effect::SensorOffset, with(0.006, Some(0.012))),
            ],
        );
        let out = refit_on(&r, &d, &disc, disc.control_dt, 1);
        let p = |i: usize| out.steps[i].params[0].1;
        // noise-free readings of the chain itself: each parameter comes back within 5 % (the
        // friction fitted once more beside the offset)
        assert!((p(0) - 0.012).abs() < 0.05 * 0.012, "friction {}", p(0));
        assert!((p(1) - 0.02).abs() < 0.05 * 0.02, "offset {}", p(1));
        let fin = &out.models[2].effects;
        let kept = fin
            .coulomb_friction
            .as_ref()
            .unwrap()
            .threshold_rad
            .unwrap();
        assert!((kept - 0.012).abs() < 0.05 * 0.012, "final friction {kept}");
        assert!(out.steps[1].heldout_sse_after < out.steps[0].heldout_sse_before);
        // the search's values are kept for the report
        assert_eq!(
            out.steps[0].found_params,
            Some(vec![("threshold_rad", 0.006)])
        );
        // a step whose parameter was fitted on the robot keeps it
        let mut r2 = r.clone();
        r2.steps[0].on_robot = Some((1.0, 1.0, 0.1, 0.05));
        let out2 = refit_on(&r2, &d, &disc, disc.control_dt, 1);
        assert_eq!(out2.steps[0].params[0].1, 0.006);
    }

    /// A velocity limit the search placed in the servo, where the readings' limit ramps the
    /// servo's target: the final refit fits it afresh in both placements and keeps the better.
    #[test]
    fn the_final_refit_moves_a_velocity_limit_to_the_placement_the_readings_have() {
        use crate::effects::VelocityLimit;
        let disc = Discretisation::default();
        let plain = knee_30ms();
        let with = |v_neg: f64, in_servo: bool| {
            let mut m = plain.clone();
            m.effects.velocity_limit = Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: plain.motor.v_max_rad_s,
                v_neg_rad_s: v_neg,
                in_servo,
            });
            m
        };
        let d = refit_data(&with(1.5, false), &disc);
        let r = found_steps(&plain, vec![(Effect::VelocityLimit, with(1.2, true))]);
        let out = refit_on(&r, &d, &disc, disc.control_dt, 1);
        let v = out.models[2].effects.velocity_limit.clone().unwrap();
        assert!(!v.in_servo, "still in the servo: {v:?}");
        // noise-free readings: the slow side within 5 %
        assert!((v.v_neg_rad_s - 1.5).abs() < 0.05 * 1.5, "{v:?}");
        let p = &out.steps[0].params;
        assert!(p
            .iter()
            .any(|&(k, x)| k == "v_neg_rad_s" && x == v.v_neg_rad_s));
    }

    /// A finding that the final term does not bear out (its held-out error no lower with it;
    /// such a step is dropped, `drop_uncut`, so one reaches the report only when the rounds of
    /// dropping run out): the report must not claim a cut; the evidence says so and gives the
    /// cut the search saw.
    #[test]
    fn a_finding_that_the_final_term_does_not_bear_out_says_so_with_what_it_cut_when_found() {
        use crate::effects::SensorOffset;
        let disc = Discretisation::default();
        let plain = knee_30ms();
        let mut with = plain.clone();
        with.effects.sensor_offset = Some(SensorOffset {
            enabled: true,
            offset_rad: 0.01,
        });
        let d = refit_data(&plain, &disc);
        let mut r = found_steps(&plain, vec![(Effect::SensorOffset, with)]);
        let st = &mut r.steps[0];
        (st.heldout_sse_before, st.heldout_sse_after) = (1e-4, 2e-4);
        st.found_heldout_rmse = Some((0.16, 0.08));
        let a = assemble(
            &ModelFile::default_model(),
            std::slice::from_ref(&d),
            vec![d.clone()],
            vec![r],
            Some(0.03),
            &disc,
        );
        let f = &a.report.findings[0];
        assert!(f.heldout_rmse_after >= f.heldout_rmse_before, "{f:?}");
        assert!(
            f.evidence.contains("does not cut its held-out RMSE")
                && f.evidence.contains("where it cut 0.16° → 0.08°"),
            "{}",
            f.evidence
        );
        // one that the final term bears out claims its cut, and no other
        let mut r2 = found_steps(&plain, vec![(Effect::SensorOffset, plain.clone())]);
        (
            r2.steps[0].heldout_sse_before,
            r2.steps[0].heldout_sse_after,
        ) = (2e-4, 1e-4);
        r2.steps[0].found_heldout_rmse = Some((0.16, 0.08));
        let a2 = assemble(
            &ModelFile::default_model(),
            std::slice::from_ref(&d),
            vec![d.clone()],
            vec![r2],
            Some(0.03),
            &disc,
        );
        let e = &a2.report.findings[0].evidence;
        assert!(
            e.contains(" cuts its held-out RMSE") && !e.contains("where it cut"),
            "{e}"
        );
    }

    #[test]
    fn a_dead_times_second_look_is_judged_by_its_held_out_gain_where_the_joint_moves() {
        use crate::motor::model::default_motor_params;
        let disc = Discretisation::default();
        let plain = JointModel::plain(default_motor_params()[&Joint::LKneePitch]);
        let (mut truth, mut before) = (plain.clone(), plain);
        super::super::fit::set_delay(&mut truth, 0.045);
        super::super::fit::set_delay(&mut before, 0.035);
        // a recording that holds the joint still most of the time: 1 s, a 0.2 s ramp, 2 s
        let segs: Vec<Segment> = (0..2)
            .map(|t| {
                let top = 0.2 + 0.1 * t as f64;
                let command: Vec<f64> = (0..320)
                    .map(|k| top * ((k as f64 - 100.0) / 20.0).clamp(0.0, 1.0))
                    .collect();
                let measured = truth.predict(&disc, &command, 0.0);
                Segment {
                    trial: t,
                    command,
                    measured,
                    multibody: vec![],
                }
            })
            .collect();
        let (b, n) = sse(&before, &disc, &segs);
        let overall = rmse_deg(b, n);
        let moving = heldout_gain(Effect::Delay, &before, &segs, &truth, &segs, overall, &disc);
        // the readings are the truth's own (no noise, no encoder): after the fit nothing is left,
        // so each gain is the before-model's RMSE over its samples; by hand over the moving ones
        let (mut sm, mut nm) = (0.0, 0);
        for (seg, p) in segs
            .iter()
            .zip(super::super::fit::predict_all(&before, &disc, &segs))
        {
            for i in 1..p.len() {
                if (seg.measured[i] - seg.measured[i - 1]).abs() / disc.control_dt > 0.2 {
                    sm += (p[i] - seg.measured[i]).powi(2);
                    nm += 1;
                }
            }
        }
        assert!(nm > 10 && nm < n / 4, "{nm} moving samples of {n}");
        assert!(
            (moving - rmse_deg(sm, nm)).abs() < 1e-12,
            "{moving} vs {}",
            rmse_deg(sm, nm)
        );
        // the still 80 % dilutes the overall gain more than twice
        assert!(
            moving > 2.0 * overall,
            "moving {moving}° overall {overall}°"
        );
        // an effect that acts at rest too (a gain, an offset) is judged overall
        for eff in [Effect::Gain, Effect::SensorOffset] {
            let g = heldout_gain(eff, &before, &segs, &truth, &segs, overall, &disc);
            assert_eq!(g, overall);
        }
        // readings that never move leave no moving sample: the overall gain stands
        let still: Vec<Segment> = segs
            .iter()
            .map(|s| Segment {
                measured: vec![0.0; s.measured.len()],
                ..s.clone()
            })
            .collect();
        let h = heldout_gain(Effect::Delay, &before, &still, &truth, &still, 0.123, &disc);
        assert_eq!(h, 0.123);
    }

    #[test]
    fn a_one_sided_limits_second_look_is_judged_where_the_joint_moves_towards_its_slow_side() {
        use crate::effects::VelocityLimit;
        use crate::motor::model::default_motor_params;
        let disc = Discretisation::default();
        let before = JointModel::plain(default_motor_params()[&Joint::RAnkleRoll]);
        let limited = |v_pos: f64, v_neg: f64| {
            let mut m = before.clone();
            m.effects.velocity_limit = Some(VelocityLimit {
                enabled: true,
                v_pos_rad_s: v_pos,
                v_neg_rad_s: v_neg,
                in_servo: true,
            });
            m
        };
        // steps up and down of 0.15 rad, held 0.5 s: fast enough both ways to meet a 1.3 rad/s
        // limit, and still most of the time
        let command: Vec<f64> = (0..300)
            .map(|k| match (k / 50) % 4 {
                1 => 0.15,
                3 => -0.15,
                _ => 0.0,
            })
            .collect();
        let gain_of = |truth: &JointModel| {
            let segs = vec![Segment {
                trial: 0,
                measured: truth.predict(&disc, &command, 0.0),
                command: command.clone(),
                multibody: vec![],
            }];
            let (b, n) = sse(&before, &disc, &segs);
            let overall = rmse_deg(b, n);
            let g = heldout_gain(
                Effect::VelocityLimit,
                &before,
                &segs,
                truth,
                &segs,
                overall,
                &disc,
            );
            // the readings are the truth's own, so the gain is the before-model's RMSE over the
            // samples judged; by hand over those moving up (+) and down (−)
            let by_hand = |dir: f64| {
                let p = &super::super::fit::predict_all(&before, &disc, &segs)[0];
                let m = &segs[0].measured;
                let (mut s, mut n) = (0.0, 0);
                for i in 1..m.len() {
                    if dir * (m[i] - m[i - 1]) / disc.control_dt > 0.2 {
                        s += (p[i] - m[i]).powi(2);
                        n += 1;
                    }
                }
                rmse_deg(s, n)
            };
            (g, overall, by_hand(1.0), by_hand(-1.0))
        };
        // slow upwards: judged on the upward samples, where all its error is
        let (g, overall, up, down) = gain_of(&limited(1.3, 9.0));
        assert!((g - up).abs() < 1e-12, "{g} vs {up}");
        // (9 rad/s binds downwards barely: a 0.15 rad step peaks near it)
        assert!(down < 1e-3, "the limit hardly binds downwards: {down}°");
        // the still time and the downward steps dilute the overall gain more than twice
        assert!(g > 2.0 * overall, "up {g}° overall {overall}°");
        // slow downwards: on the downward samples
        let (g, _, up, down) = gain_of(&limited(9.0, 1.3));
        assert!((g - down).abs() < 1e-12 && up < 1e-3, "{g} {up} {down}");
    }

    #[test]
    fn an_analysis_tells_its_progress_each_stage_in_order() {
        // effect-free data from the independent generator (no physics engine), the lag model
        // only: calibration, then the search, and no replay stage without the multibody term
        let case = independent_case(3, 0, Effect::Delay);
        let rec = record_independent(&case);
        let opts = GapOptions {
            multibody: false,
            ..Default::default()
        };
        let stages = Mutex::new(Vec::<String>::new());
        let a = analyse_with_progress(&rec, &ModelFile::default_model(), &opts, &|s| {
            stages.lock().unwrap().push(s.to_string())
        })
        .unwrap();
        let stages = stages.into_inner().unwrap();
        assert_eq!(stages.len(), 2, "{stages:?}");
        assert!(
            stages[0].starts_with("calibrating") && stages[0].contains(&a.joints.len().to_string()),
            "{stages:?}"
        );
        assert!(
            stages[1].starts_with("searching the catalogue"),
            "{stages:?}"
        );
    }
}
