//! The hidden-effect benchmark: record data sets with seeded hidden effects, run the workflow on
//! the CSV alone, score its answer against what was hidden.

use super::fit::Effect;
use super::independent::{independent_case, record_independent, IndependentCase};
use super::joints::{analyse_with_progress, Analysis, Progress};
use super::model::ModelFile;
use super::synth::{hidden_case, record, Case, HiddenEffect};
use super::GapOptions;
use crate::config::WorldConfig;
use crate::error::Result;
use crate::motor::data::Recording;
use serde::Serialize;

/// The score of one data set.
#[derive(Clone, Debug, Serialize)]
pub struct CaseScore {
    /// Data-set index.
    pub index: usize,
    /// What was hidden.
    pub hidden: Vec<HiddenEffect>,
    /// What was found: (effect, joints).
    pub found: Vec<(String, Vec<String>)>,
    /// Every hidden effect named on its joint, and nothing else named.
    pub hit: bool,
    /// Per hidden effect: relative error of the recovered parameter (None when not found).
    pub param_error: Vec<Option<f64>>,
    /// Held-out RMSE of the affected joints, calibrated / final (1 for effect-free data).
    pub shrink: f64,
    /// Seconds spent analysing.
    pub analyse_s: f64,
}

/// Relative error of a recovered parameter: dead time, the limited direction's speed, play,
/// friction threshold and offset relative to their true value; a gain by its deviation k − 1.
pub fn param_error(h: &HiddenEffect, found: &[(&'static str, f64)]) -> Option<f64> {
    let get = |p: &[(&'static str, f64)], k: &str| p.iter().find(|x| x.0 == k).map(|x| x.1);
    match h.effect {
        Effect::VelocityLimit => {
            let (tp, tn) = (
                get(&h.params, "v_pos_rad_s")?,
                get(&h.params, "v_neg_rad_s")?,
            );
            let (fp, fnn) = (get(found, "v_pos_rad_s")?, get(found, "v_neg_rad_s")?);
            Some(if tp < tn {
                (fp - tp).abs() / tp
            } else {
                (fnn - tn).abs() / tn
            })
        }
        Effect::Gain => {
            let (t, f) = (get(&h.params, "k")?, get(found, "k")?);
            Some(((f - 1.0) - (t - 1.0)).abs() / (t - 1.0).abs())
        }
        _ => {
            let (t, f) = (h.params[0].1, found.first()?.1);
            Some((f - t).abs() / t.abs())
        }
    }
}

/// Scores an analysis against the hidden effects.
pub fn score(index: usize, hidden: &[HiddenEffect], a: &Analysis, analyse_s: f64) -> CaseScore {
    let found: Vec<(String, Vec<String>)> = a
        .report
        .findings
        .iter()
        .map(|f| (f.effect.clone(), f.joints.clone()))
        .collect();
    let named = |e: &str, j: &str| {
        found
            .iter()
            .any(|(fe, fj)| fe == e && fj.iter().any(|x| x == j))
    };
    let all_hidden_named = hidden
        .iter()
        .all(|h| named(h.effect.name(), h.joint.name()));
    let nothing_else = found.iter().all(|(fe, fj)| {
        fj.iter().all(|j| {
            hidden
                .iter()
                .any(|h| h.effect.name() == fe && h.joint.name() == j)
        })
    });
    let param_error = hidden
        .iter()
        .map(|h| {
            let jr = a.joints.iter().find(|r| r.joint == h.joint)?;
            let st = jr.steps.iter().find(|s| s.effect == h.effect)?;
            param_error(h, &st.params)
        })
        .collect();
    let (mut before, mut after) = (0.0, 0.0);
    for h in hidden {
        if let Some(jr) = a.joints.iter().find(|r| r.joint == h.joint) {
            before += jr.calibrated.heldout_rmse.powi(2);
            after += jr.final_.heldout_rmse.powi(2);
        }
    }
    CaseScore {
        index,
        hidden: hidden.to_vec(),
        found,
        hit: all_hidden_named && nothing_else,
        param_error,
        shrink: if hidden.is_empty() || after <= 0.0 {
            1.0
        } else {
            (before / after).sqrt()
        },
        analyse_s,
    }
}

/// Data set `index` of the benchmark: with effects, the first hidden effect's kind cycles through
/// the catalogue and every second set has a second effect; `effect_free` sets have none.
pub fn case(base: &WorldConfig, index: usize, effect_free: bool, seed: u64) -> Case {
    let s = seed.wrapping_mul(1000).wrapping_add(index as u64);
    if effect_free {
        hidden_case(base, s ^ 0xF00D, 0, Effect::Delay)
    } else {
        hidden_case(
            base,
            s,
            1 + index % 2,
            Effect::ALL[index % Effect::ALL.len()],
        )
    }
}

/// Where a benchmark's data come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The simulated robot, hung up, with perturbed servos (`synth`).
    #[default]
    Simulator,
    /// The cascade-servo generator that shares no code with the simulator (`independent`).
    Independent,
}

/// Data set `index` of the independent generator's benchmark, laid out as [`case`] lays out
/// the simulator's: the first effect cycles through the catalogue, every second set has two.
pub fn independent_case_at(index: usize, effect_free: bool, seed: u64) -> IndependentCase {
    let s = seed.wrapping_mul(1000).wrapping_add(index as u64);
    if effect_free {
        independent_case(s ^ 0xF00D, 0, Effect::Delay)
    } else {
        independent_case(s, 1 + index % 2, Effect::ALL[index % Effect::ALL.len()])
    }
}

/// Records one benchmark case from `source` and analyses it with the shipped default model;
/// returns the data, the full analysis and its score.
pub fn inspect_case(
    base: &WorldConfig,
    source: Source,
    index: usize,
    effect_free: bool,
    seed: u64,
    opts: &GapOptions,
) -> Result<(Recording, Analysis, CaseScore)> {
    inspect_case_with_progress(base, source, index, effect_free, seed, opts, &|_| {})
}

/// [`inspect_case`], telling `progress` each stage of the analysis (`nao-kick gap
/// --benchmark-case`).
pub fn inspect_case_with_progress(
    base: &WorldConfig,
    source: Source,
    index: usize,
    effect_free: bool,
    seed: u64,
    opts: &GapOptions,
    progress: Progress,
) -> Result<(Recording, Analysis, CaseScore)> {
    let (rec, hidden) = match source {
        Source::Simulator => {
            let c = case(base, index, effect_free, seed);
            (record(&c)?, c.hidden)
        }
        Source::Independent => {
            let c = independent_case_at(index, effect_free, seed);
            (record_independent(&c), c.hidden)
        }
    };
    // the workflow gets only what the CSV says
    let rec = rec.as_written()?;
    let t = std::time::Instant::now();
    let a = analyse_with_progress(&rec, &ModelFile::default_model(), opts, progress)?;
    let sc = score(index, &hidden, &a, t.elapsed().as_secs_f64());
    Ok((rec, a, sc))
}

/// Records and analyses one benchmark case with the shipped default model.
pub fn run_case(
    base: &WorldConfig,
    index: usize,
    effect_free: bool,
    seed: u64,
    opts: &GapOptions,
) -> Result<(Recording, CaseScore)> {
    let (rec, _, sc) = inspect_case(base, Source::Simulator, index, effect_free, seed, opts)?;
    Ok((rec, sc))
}

/// Records and analyses one data set of the independent generator with the shipped default
/// model.
pub fn run_independent_case(
    index: usize,
    effect_free: bool,
    seed: u64,
    opts: &GapOptions,
) -> Result<(Recording, CaseScore)> {
    let base = WorldConfig::embedded();
    let (rec, _, sc) = inspect_case(&base, Source::Independent, index, effect_free, seed, opts)?;
    Ok((rec, sc))
}
