//! The hidden-effect benchmark: record data sets with seeded hidden effects, run the workflow on
//! the CSV alone, score its answer against what was hidden.

use super::fit::Effect;
use super::independent::{independent_case, record_independent, IndependentCase, Plant};
use super::joints::{analyse_with_progress, Analysis, Progress};
use super::model::ModelFile;
use super::synth::{hidden_case, record, Case, Excitation, HiddenEffect};
use super::GapOptions;
use crate::config::WorldConfig;
use crate::error::Result;
use crate::joints::Joint;
use crate::motor::data::Recording;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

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
    /// The shrink the truth itself reaches on the model's robot, for a simulator data set whose
    /// shrink is under 3× ([`truth_shrink`]); None where it was not measured.
    pub truth_shrink: Option<f64>,
    /// Misses that these data cannot settle, by joint ([`LookAlike`]). They stay misses: the
    /// benchmark reports them so that a reader can see what the hit rate would be if they counted.
    pub look_alikes: Vec<(LookAlike, String)>,
    /// Steps the search accepted that the final term did not bear out, dropped
    /// ([`Analysis::dropped_lines`]).
    pub dropped: Vec<String>,
}

/// A miss where what was named reads the same, in these data, as what is there. The scorer
/// checks it against the truth; the workflow is told nothing of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LookAlike {
    /// Play named as dry friction, or the other way, with the stick band's width (the play, or
    /// twice the threshold) within 20 % of the hidden one's.
    StickBand,
    /// A `sensor_offset` on a joint where none was hidden, within 20 % of the reading offset
    /// that the independent generator's own load term gives at that joint's commands.
    LoadSag,
    /// A `gain` on a joint where none was hidden whose reading offset at that joint's commands,
    /// (k − 1) times their mean, is within 20 % of the load's (the gain scales about the joint's
    /// zero, so on a knee held near 0.8 rad a k of 1.003 reads as a 0.14° offset).
    LoadSagGain,
}

impl LookAlike {
    /// Whether `m` is a miss of this kind.
    fn covers(self, m: &Miss) -> bool {
        match (self, m) {
            (LookAlike::StickBand, Miss::NamedAs { hidden, named, .. }) => matches!(
                (*hidden, named.as_str()),
                ("backlash", "coulomb_friction") | ("coulomb_friction", "backlash")
            ),
            (LookAlike::LoadSag, Miss::Spurious { effect, .. } | Miss::Extra { effect, .. }) => {
                effect == "sensor_offset"
            }
            (
                LookAlike::LoadSagGain,
                Miss::Spurious { effect, .. } | Miss::Extra { effect, .. },
            ) => effect == "gain",
            _ => false,
        }
    }
}

/// The look-alike of `sc` that accounts for miss `m`, if one does.
pub fn look_alike_for(sc: &CaseScore, m: &Miss) -> Option<LookAlike> {
    sc.look_alikes
        .iter()
        .find(|(k, j)| j == m.joint() && k.covers(m))
        .map(|(k, _)| *k)
}

/// Whether every miss of `sc` is one of its look-alikes: the data set would be exactly right if
/// they counted (true as well for a hit).
pub fn right_but_for_look_alikes(sc: &CaseScore) -> bool {
    misses(sc).iter().all(|m| look_alike_for(sc, m).is_some())
}

/// Parameter `k` of a fitted or hidden effect's parameter list.
fn param(p: &[(&'static str, f64)], k: &str) -> Option<f64> {
    p.iter().find(|x| x.0 == k).map(|x| x.1)
}

/// The stick band a fitted play or friction leaves: the play's width, or twice the threshold.
fn stick_band(eff: Effect, params: &[(&'static str, f64)]) -> Option<f64> {
    match eff {
        Effect::Backlash => param(params, "width_rad"),
        Effect::CoulombFriction => param(params, "threshold_rad").map(|t| 2.0 * t),
        _ => None,
    }
}

/// The joints where a hidden play or friction was named as the other with the right band.
fn stick_band_swaps(hidden: &[HiddenEffect], a: &Analysis) -> Vec<(LookAlike, String)> {
    let mut out = vec![];
    for h in hidden {
        let other = match h.effect {
            Effect::Backlash => Effect::CoulombFriction,
            Effect::CoulombFriction => Effect::Backlash,
            _ => continue,
        };
        let Some(jr) = a.joints.iter().find(|r| r.joint == h.joint) else {
            continue;
        };
        if jr.steps.iter().any(|s| s.effect == h.effect) {
            continue;
        }
        let (Some(truth), Some(found)) = (
            stick_band(h.effect, &h.params),
            jr.steps
                .iter()
                .find(|s| s.effect == other)
                .and_then(|s| stick_band(other, &s.params)),
        ) else {
            continue;
        };
        if (found - truth).abs() <= 0.2 * truth {
            out.push((LookAlike::StickBand, h.joint.name().to_string()));
        }
    }
    out
}

/// The reading offset that the independent generator's load term gives joint `j` where it holds
/// its commands: −sag·sin(u + φ), averaged over every recorded command u (at rest the position
/// loop's error balances the load). None when `plants` has no such joint.
pub fn load_sag_offset(plants: &[Plant], rec: &Recording, j: Joint) -> Option<f64> {
    let p = plants.iter().find(|p| p.joint == j)?;
    let (mut s, mut n) = (0.0, 0usize);
    for tr in &rec.trials {
        if let Some(series) = tr.joints.get(&j) {
            for u in &series.command {
                s += -p.sag_rad * (u + p.sag_phase).sin();
                n += 1;
            }
        }
    }
    (n > 0).then(|| s / n as f64)
}

/// The mean of joint `j`'s recorded commands, rad (None when it is not recorded).
fn mean_command(rec: &Recording, j: Joint) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for series in rec.trials.iter().filter_map(|tr| tr.joints.get(&j)) {
        s += series.command.iter().sum::<f64>();
        n += series.command.len();
    }
    (n > 0).then(|| s / n as f64)
}

/// The reading offset a fitted `sensor_offset` or `gain` gives where the joint holds commands
/// whose mean is `mean_u`: the offset itself, or (k − 1)·ū.
fn offset_at_commands(eff: Effect, params: &[(&'static str, f64)], mean_u: f64) -> Option<f64> {
    match eff {
        Effect::SensorOffset => param(params, "offset_rad"),
        Effect::Gain => param(params, "k").map(|k| (k - 1.0) * mean_u),
        _ => None,
    }
}

/// The joints where a `sensor_offset` or a `gain` was named though none of its kind was hidden
/// there, and the offset it gives at the joint's commands is the generator's own load sag within
/// 20 %.
fn load_sag_offsets(
    hidden: &[HiddenEffect],
    a: &Analysis,
    plants: &[Plant],
    rec: &Recording,
) -> Vec<(LookAlike, String)> {
    let mut out = vec![];
    for jr in &a.joints {
        let (Some(sag), Some(mean_u)) = (
            load_sag_offset(plants, rec, jr.joint),
            mean_command(rec, jr.joint),
        ) else {
            continue;
        };
        for (eff, kind) in [
            (Effect::SensorOffset, LookAlike::LoadSag),
            (Effect::Gain, LookAlike::LoadSagGain),
        ] {
            if hidden
                .iter()
                .any(|h| h.joint == jr.joint && h.effect == eff)
            {
                continue;
            }
            let found = jr
                .steps
                .iter()
                .find(|s| s.effect == eff)
                .and_then(|s| offset_at_commands(eff, &s.params, mean_u));
            if let Some(found) = found {
                if sag != 0.0 && (found - sag).abs() <= 0.2 * sag.abs() {
                    out.push((kind, jr.joint.name().to_string()));
                }
            }
        }
    }
    out
}

/// Relative error of a recovered parameter: dead time, the limited direction's speed, play,
/// friction threshold and offset relative to their true value; a gain by its deviation k − 1.
pub fn param_error(h: &HiddenEffect, found: &[(&'static str, f64)]) -> Option<f64> {
    match h.effect {
        Effect::VelocityLimit => {
            let (tp, tn) = (
                param(&h.params, "v_pos_rad_s")?,
                param(&h.params, "v_neg_rad_s")?,
            );
            let (fp, fnn) = (param(found, "v_pos_rad_s")?, param(found, "v_neg_rad_s")?);
            Some(if tp < tn {
                (fp - tp).abs() / tp
            } else {
                (fnn - tn).abs() / tn
            })
        }
        Effect::Gain => {
            let (t, f) = (param(&h.params, "k")?, param(found, "k")?);
            Some(((f - 1.0) - (t - 1.0)).abs() / (t - 1.0).abs())
        }
        _ => {
            let (t, f) = (h.params[0].1, found.first()?.1);
            Some((f - t).abs() / t.abs())
        }
    }
}

/// Whether `found` names the hidden effect `h` on `h`'s joint.
pub fn named_on_its_joint(h: &HiddenEffect, found: &[(String, Vec<String>)]) -> bool {
    found
        .iter()
        .any(|(e, js)| e == h.effect.name() && js.iter().any(|j| j == h.joint.name()))
}

/// Every hidden effect named on its joint, and nothing else named: the benchmark's "exactly
/// right".
pub fn is_hit(hidden: &[HiddenEffect], found: &[(String, Vec<String>)]) -> bool {
    let all_hidden_named = hidden.iter().all(|h| named_on_its_joint(h, found));
    let nothing_else = found.iter().all(|(fe, fj)| {
        fj.iter().all(|j| {
            hidden
                .iter()
                .any(|h| h.effect.name() == fe && h.joint.name() == j)
        })
    });
    all_hidden_named && nothing_else
}

/// Scores an analysis against the hidden effects.
pub fn score(index: usize, hidden: &[HiddenEffect], a: &Analysis, analyse_s: f64) -> CaseScore {
    let found: Vec<(String, Vec<String>)> = a
        .report
        .findings
        .iter()
        .map(|f| (f.effect.clone(), f.joints.clone()))
        .collect();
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
        hit: is_hit(hidden, &found),
        found,
        param_error,
        shrink: if hidden.is_empty() || after <= 0.0 {
            1.0
        } else {
            (before / after).sqrt()
        },
        analyse_s,
        truth_shrink: None,
        look_alikes: stick_band_swaps(hidden, a),
        dropped: a.dropped_lines(),
    }
}

/// One way a data set's answer departs from what was hidden, on one joint.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Miss {
    /// A hidden effect that nothing was named for on its joint.
    NotFound {
        /// The hidden effect.
        effect: &'static str,
        /// Its joint.
        joint: String,
    },
    /// A hidden effect named as another effect (or others) on its joint.
    NamedAs {
        /// The hidden effect.
        hidden: &'static str,
        /// What was named there instead (" + " between several).
        named: String,
        /// The joint.
        joint: String,
    },
    /// An effect named beside the hidden one, which was named on its joint too.
    Extra {
        /// The effect named in addition.
        effect: String,
        /// The joint.
        joint: String,
    },
    /// An effect named on a joint where nothing was hidden.
    Spurious {
        /// The effect named.
        effect: String,
        /// The joint.
        joint: String,
    },
}

impl Miss {
    /// The kind of miss without its joint, to count misses of one kind over a benchmark.
    pub fn kind(&self) -> String {
        match self {
            Miss::NotFound { effect, .. } => format!("{effect} not found"),
            Miss::NamedAs { hidden, named, .. } => format!("{hidden} named as {named}"),
            Miss::Extra { effect, .. } => format!("{effect} named beside the hidden effect"),
            Miss::Spurious { effect, .. } => format!("{effect} where nothing was hidden"),
        }
    }

    /// The joint it is on.
    pub fn joint(&self) -> &str {
        match self {
            Miss::NotFound { joint, .. }
            | Miss::NamedAs { joint, .. }
            | Miss::Extra { joint, .. }
            | Miss::Spurious { joint, .. } => joint,
        }
    }
}

impl std::fmt::Display for Miss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Miss::NotFound { effect, joint } => write!(f, "{effect} on {joint} not found"),
            Miss::NamedAs {
                hidden,
                named,
                joint,
            } => write!(f, "{hidden} on {joint} named as {named}"),
            Miss::Extra { effect, joint } => {
                write!(f, "{effect} on {joint} beside the hidden effect")
            }
            Miss::Spurious { effect, joint } => {
                write!(f, "{effect} on {joint}, where nothing was hidden")
            }
        }
    }
}

/// Every way `sc`'s answer departs from what was hidden, joint by joint: each hidden effect not
/// named on its joint (not found, or named as something else), then each named effect that was
/// not hidden (beside a hidden effect that was named too, or where nothing was hidden). An effect
/// named in place of a hidden one is counted once, as `NamedAs`. Empty exactly when `sc.hit`.
pub fn misses(sc: &CaseScore) -> Vec<Miss> {
    let named_on = |j: &str| -> Vec<&str> {
        sc.found
            .iter()
            .filter(|(_, js)| js.iter().any(|x| x == j))
            .map(|(e, _)| e.as_str())
            .collect()
    };
    let hidden_on = |j: &str| -> Vec<&'static str> {
        sc.hidden
            .iter()
            .filter(|h| h.joint.name() == j)
            .map(|h| h.effect.name())
            .collect()
    };
    let mut out = vec![];
    for h in &sc.hidden {
        let (e, j) = (h.effect.name(), h.joint.name());
        let named = named_on(j);
        if named.contains(&e) {
            continue;
        }
        let hidden = hidden_on(j);
        let instead: Vec<&str> = named.into_iter().filter(|x| !hidden.contains(x)).collect();
        out.push(if instead.is_empty() {
            Miss::NotFound {
                effect: e,
                joint: j.to_string(),
            }
        } else {
            Miss::NamedAs {
                hidden: e,
                named: instead.join(" + "),
                joint: j.to_string(),
            }
        });
    }
    for (e, js) in &sc.found {
        for j in js {
            let hidden = hidden_on(j);
            if hidden.contains(&e.as_str()) {
                continue;
            }
            let named = named_on(j);
            if hidden.is_empty() {
                out.push(Miss::Spurious {
                    effect: e.clone(),
                    joint: j.clone(),
                });
            } else if hidden.iter().all(|h| named.contains(h)) {
                out.push(Miss::Extra {
                    effect: e.clone(),
                    joint: j.clone(),
                });
            }
            // otherwise it stands in for a hidden effect: counted above as `NamedAs`
        }
    }
    out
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

/// The effects hidden in data set `index` of `source`'s benchmark, drawn as the data set is, but
/// without recording it.
pub fn hidden_effects(
    base: &WorldConfig,
    source: Source,
    index: usize,
    effect_free: bool,
    seed: u64,
) -> Vec<HiddenEffect> {
    match source {
        Source::Simulator => case(base, index, effect_free, seed).hidden,
        Source::Independent => independent_case_at(index, effect_free, seed).hidden,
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
    let steps = Excitation::Steps;
    inspect_case_with_progress(base, source, steps, index, effect_free, seed, opts, &|_| {})
}

/// [`inspect_case`] on commands of `excitation`, telling `progress` each stage of the analysis
/// (`nao-kick gap --benchmark-case`).
#[allow(clippy::too_many_arguments)]
pub fn inspect_case_with_progress(
    base: &WorldConfig,
    source: Source,
    excitation: Excitation,
    index: usize,
    effect_free: bool,
    seed: u64,
    opts: &GapOptions,
    progress: Progress,
) -> Result<(Recording, Analysis, CaseScore)> {
    // for the scorer (not the workflow): the simulator's robot that recorded the data, or the
    // independent generator's plants (its load term)
    let (rec, hidden, world, plants) = match source {
        Source::Simulator => {
            let c = Case {
                excitation,
                ..case(base, index, effect_free, seed)
            };
            (record(&c)?, c.hidden, Some(c.world), None)
        }
        Source::Independent => {
            let c = IndependentCase {
                excitation,
                ..independent_case_at(index, effect_free, seed)
            };
            (record_independent(&c), c.hidden, None, Some(c.plants))
        }
    };
    // the workflow gets only what the CSV says
    let rec = rec.as_written()?;
    let t = std::time::Instant::now();
    let a = analyse_with_progress(&rec, &ModelFile::default_model(), opts, progress)?;
    let mut sc = score(index, &hidden, &a, t.elapsed().as_secs_f64());
    if let Some(plants) = plants {
        sc.look_alikes
            .extend(load_sag_offsets(&hidden, &a, &plants, &rec));
    }
    // (`!(x >= 3)`: a shrink that is not a number is short too)
    if let Some(world) = world.filter(|_| !hidden.is_empty() && !(sc.shrink >= 3.0)) {
        sc.truth_shrink = truth_shrink(&world, &rec, &hidden, &a)?;
    }
    Ok((rec, a, sc))
}

/// How far the held-out gap of the hidden effects' joints would shrink if the analysis found
/// the whole truth that the recording can show ([`truth_on_model_robot`]), over the calibrated
/// model's held-out error: what knowing every hidden parameter and every recorded servo exactly
/// would reach on the model's robot, a reference for the benchmark's shrink that the data set
/// itself sets (not a strict bound: a joint model fitted to the readings may absorb some of
/// what the unseen servos do). The scorer uses the truth; the workflow never sees it. None when
/// no hidden joint is in the analysis.
pub fn truth_shrink(
    world: &WorldConfig,
    rec: &Recording,
    hidden: &[HiddenEffect],
    a: &Analysis,
) -> Result<Option<f64>> {
    let (mut before, mut after) = (0.0, 0.0);
    let joints: BTreeSet<Joint> = hidden.iter().map(|h| h.joint).collect();
    for j in joints {
        let Some(i) = a.joints.iter().position(|r| r.joint == j) else {
            continue;
        };
        let ids: BTreeSet<u64> = a.data[i].test.iter().map(|s| s.trial).collect();
        if let Some(e) = truth_on_model_robot(world, rec, j, &ids)? {
            before += a.joints[i].calibrated.heldout_rmse.powi(2);
            after += e.powi(2);
        }
    }
    Ok((after > 0.0).then(|| (before / after).sqrt()))
}

/// RMSE (deg) of `joint`'s readings in the trials `ids` of `rec` against the data's own robot
/// `world` replayed with every servo the recording does not show put back at the model's
/// gains: the truth as far as the recording shows it directly (the recorded joints' readings
/// tell of the other servos only through what those do to them). None when the trials do not
/// have the joint.
pub fn truth_on_model_robot(
    world: &WorldConfig,
    rec: &Recording,
    joint: Joint,
    ids: &BTreeSet<u64>,
) -> Result<Option<f64>> {
    let recorded: BTreeSet<Joint> = rec
        .trials
        .iter()
        .flat_map(|t| t.joints.keys().copied())
        .collect();
    let model_robot = ModelFile::default_model().apply_to_world(&WorldConfig::embedded());
    let mut robot = world.clone();
    for j in crate::motor::identify::leg_motors() {
        if !recorded.contains(&j) {
            robot
                .servo
                .joints
                .insert(j.name().to_string(), model_robot.gains_for(j).clone());
        }
    }
    let mut w = crate::world::World::new(&robot)?;
    let (mut s, mut n) = (0.0, 0usize);
    for t in rec.trials.iter().filter(|t| ids.contains(&t.id)) {
        let Some(sj) = t.joints.get(&joint) else {
            continue;
        };
        if let Some((_, q)) = super::multibody::replay_trial(&mut w, t, |_| true)? {
            for (x, m) in q[&joint].iter().zip(&sj.measured) {
                s += (x - m) * (x - m);
                n += 1;
            }
        }
    }
    Ok((n > 0).then(|| (s / n as f64).sqrt().to_degrees()))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn hidden(effect: Effect, joint: Joint) -> HiddenEffect {
        HiddenEffect {
            effect,
            joint,
            params: vec![],
        }
    }

    fn answer(hidden: Vec<HiddenEffect>, found: &[(&str, &[&str])]) -> CaseScore {
        let found: Vec<(String, Vec<String>)> = found
            .iter()
            .map(|(e, js)| (e.to_string(), js.iter().map(|j| j.to_string()).collect()))
            .collect();
        CaseScore {
            index: 0,
            param_error: vec![None; hidden.len()],
            hidden,
            found,
            hit: false,
            shrink: 1.0,
            analyse_s: 0.0,
            truth_shrink: None,
            look_alikes: vec![],
            dropped: vec![],
        }
    }

    #[test]
    fn a_right_answer_has_no_misses_and_a_missing_effect_is_not_found() {
        let two = vec![
            hidden(Effect::Delay, Joint::LKneePitch),
            hidden(Effect::Gain, Joint::LHipRoll),
        ];
        let right = answer(
            two.clone(),
            &[("gain", &["LHipRoll"]), ("delay", &["LKneePitch"])],
        );
        assert!(misses(&right).is_empty());
        let half = answer(two, &[("delay", &["LKneePitch"])]);
        assert_eq!(
            misses(&half),
            vec![Miss::NotFound {
                effect: "gain",
                joint: "LHipRoll".into()
            }]
        );
        assert_eq!(misses(&half)[0].kind(), "gain not found");
        assert!(misses(&answer(vec![], &[])).is_empty());
    }

    #[test]
    fn an_effect_named_in_place_of_the_hidden_one_is_counted_once() {
        let sc = answer(
            vec![hidden(Effect::CoulombFriction, Joint::RKneePitch)],
            &[("backlash", &["RKneePitch"])],
        );
        let m = misses(&sc);
        assert_eq!(
            m,
            vec![Miss::NamedAs {
                hidden: "coulomb_friction",
                named: "backlash".into(),
                joint: "RKneePitch".into()
            }]
        );
        assert_eq!(m[0].kind(), "coulomb_friction named as backlash");
        assert_eq!(
            m[0].to_string(),
            "coulomb_friction on RKneePitch named as backlash"
        );
    }

    #[test]
    fn a_finding_beside_a_named_effect_is_extra_and_one_on_a_clean_joint_is_spurious() {
        // one finding over two joints: the hidden joint and one with nothing hidden
        let sc = answer(
            vec![hidden(Effect::Backlash, Joint::LAnklePitch)],
            &[
                ("backlash", &["LAnklePitch"]),
                ("sensor_offset", &["LAnklePitch", "LHipPitch"]),
            ],
        );
        assert_eq!(
            misses(&sc),
            vec![
                Miss::Extra {
                    effect: "sensor_offset".into(),
                    joint: "LAnklePitch".into()
                },
                Miss::Spurious {
                    effect: "sensor_offset".into(),
                    joint: "LHipPitch".into()
                },
            ]
        );
        let free = answer(vec![], &[("sensor_offset", &["RHipRoll"])]);
        assert_eq!(
            misses(&free).iter().map(Miss::kind).collect::<Vec<_>>(),
            vec!["sensor_offset where nothing was hidden"]
        );
    }

    /// `misses` and the benchmark's "exactly right" agree on every answer these joints and
    /// effects can make: a data set's misses are never lost or invented.
    #[test]
    fn the_misses_are_empty_exactly_when_the_score_is_a_hit() {
        let joints = ["LHipRoll", "LKneePitch"];
        let effects = ["delay", "gain", "backlash"];
        let hiddens = [
            vec![],
            vec![hidden(Effect::Delay, Joint::LHipRoll)],
            vec![
                hidden(Effect::Delay, Joint::LHipRoll),
                hidden(Effect::Gain, Joint::LHipRoll),
            ],
            vec![
                hidden(Effect::Gain, Joint::LHipRoll),
                hidden(Effect::Backlash, Joint::LKneePitch),
            ],
        ];
        // every subset of the six (effect, joint) findings
        let pairs: Vec<(&str, &str)> = effects
            .iter()
            .flat_map(|e| joints.iter().map(move |j| (*e, *j)))
            .collect();
        for h in &hiddens {
            for mask in 0..(1u32 << pairs.len()) {
                let found: Vec<(&str, &[&str])> = pairs
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| mask & (1 << i) != 0)
                    .map(|(_, (e, j))| (*e, std::slice::from_ref(j)))
                    .collect();
                let found: Vec<(String, Vec<String>)> = found
                    .iter()
                    .map(|(e, js)| (e.to_string(), js.iter().map(|j| j.to_string()).collect()))
                    .collect();
                let hit = is_hit(h, &found);
                let sc = CaseScore {
                    index: 0,
                    hidden: h.clone(),
                    found,
                    hit,
                    param_error: vec![],
                    shrink: 1.0,
                    analyse_s: 0.0,
                    truth_shrink: None,
                    look_alikes: vec![],
                    dropped: vec![],
                };
                assert_eq!(misses(&sc).is_empty(), sc.hit, "{h:?} {:?}", sc.found);
            }
        }
    }

    #[test]
    fn a_look_alike_covers_only_its_own_kind_of_miss_on_its_own_joint() {
        let mut swap = answer(
            vec![hidden(Effect::CoulombFriction, Joint::LKneePitch)],
            &[("backlash", &["LKneePitch"])],
        );
        assert!(
            !right_but_for_look_alikes(&swap),
            "unmarked, a swap is a miss"
        );
        swap.look_alikes = vec![(LookAlike::StickBand, "LKneePitch".into())];
        assert!(right_but_for_look_alikes(&swap));
        swap.look_alikes = vec![(LookAlike::StickBand, "RKneePitch".into())];
        assert!(!right_but_for_look_alikes(&swap), "marked on another joint");
        // play is not a look-alike of a dead time, nor an offset of a gain
        let mut other = answer(
            vec![hidden(Effect::Delay, Joint::LKneePitch)],
            &[("backlash", &["LKneePitch"])],
        );
        other.look_alikes = vec![(LookAlike::StickBand, "LKneePitch".into())];
        assert!(!right_but_for_look_alikes(&other));
        let mut gain = answer(vec![], &[("gain", &["LHipRoll"])]);
        gain.look_alikes = vec![(LookAlike::LoadSag, "LHipRoll".into())];
        assert!(!right_but_for_look_alikes(&gain));
        // a gain that reads as the sag is marked as such, and that mark covers no offset
        gain.look_alikes = vec![(LookAlike::LoadSagGain, "LHipRoll".into())];
        assert!(right_but_for_look_alikes(&gain));
        let mut offset = answer(vec![], &[("sensor_offset", &["LHipRoll"])]);
        offset.look_alikes = vec![(LookAlike::LoadSagGain, "LHipRoll".into())];
        assert!(!right_but_for_look_alikes(&offset));
        // an offset beside a hidden effect that was named, or where nothing was hidden
        let mut beside = answer(
            vec![hidden(Effect::Gain, Joint::LHipRoll)],
            &[("gain", &["LHipRoll"]), ("sensor_offset", &["LHipRoll"])],
        );
        beside.look_alikes = vec![(LookAlike::LoadSag, "LHipRoll".into())];
        assert!(right_but_for_look_alikes(&beside));
        let mut free = answer(vec![], &[("sensor_offset", &["RHipRoll"])]);
        free.look_alikes = vec![(LookAlike::LoadSag, "RHipRoll".into())];
        assert!(right_but_for_look_alikes(&free));
        // but not when the hidden effect itself was missed
        let mut missed = answer(
            vec![hidden(Effect::Gain, Joint::LHipRoll)],
            &[("sensor_offset", &["LHipRoll"])],
        );
        missed.look_alikes = vec![(LookAlike::LoadSag, "LHipRoll".into())];
        assert!(!right_but_for_look_alikes(&missed));
    }

    #[test]
    fn a_fitted_gain_reads_as_the_offset_it_gives_at_the_joints_mean_command() {
        // independent seed 1's set 11: k = 1.0034 on a knee held about 0.8 rad reads as
        // 2.7 mrad (0.16°), the size of the generator's load sag there
        let g = offset_at_commands(Effect::Gain, &[("k", 1.0034)], 0.8).unwrap();
        assert!((g - 0.0034 * 0.8).abs() < 1e-12, "{g}");
        // a hip roll's gain about a zero centre reads as no offset at all
        assert_eq!(
            offset_at_commands(Effect::Gain, &[("k", 0.92)], 0.0),
            Some(0.0)
        );
        assert_eq!(
            offset_at_commands(Effect::SensorOffset, &[("offset_rad", -0.002)], 0.8),
            Some(-0.002)
        );
        assert_eq!(
            offset_at_commands(Effect::Backlash, &[("width_rad", 0.02)], 0.8),
            None
        );
        let case = independent_case_at(0, true, 1);
        let rec = record_independent(&case);
        let j = case.plants[0].joint;
        let (mut s, mut n) = (0.0, 0.0);
        for tr in &rec.trials {
            for u in &tr.joints[&j].command {
                s += u;
                n += 1.0;
            }
        }
        assert!((mean_command(&rec, j).unwrap() - s / n).abs() < 1e-12);
        assert_eq!(mean_command(&rec, Joint::HeadYaw), None);
    }

    #[test]
    fn the_load_sag_the_scorer_expects_is_the_offset_the_generators_joints_hold_at_rest() {
        // effect-free data from the independent generator: where a command has been held for
        // 0.15 s (the servos settle in under 0.1 s after the 35 ms dead time), the mean reading
        // error is the load's sag. Tolerance: 10 % of the joint's sag amplitude, which covers
        // the encoder's 0.088° steps averaged over the many held levels and the 0.02° noise.
        let case = independent_case_at(0, true, 1);
        assert!(case.hidden.is_empty());
        let rec = record_independent(&case);
        for p in &case.plants {
            let (mut s, mut n) = (0.0, 0usize);
            for tr in &rec.trials {
                let series = &tr.joints[&p.joint];
                let mut held = 0;
                for k in 1..series.command.len() {
                    held = if series.command[k] == series.command[k - 1] {
                        held + 1
                    } else {
                        0
                    };
                    if held >= 15 {
                        s += series.measured[k] - series.command[k];
                        n += 1;
                    }
                }
            }
            assert!(n > 1000, "{}: {n} samples at rest", p.joint.name());
            let at_rest = s / n as f64;
            let expected = load_sag_offset(&case.plants, &rec, p.joint).unwrap();
            assert!(
                (at_rest - expected).abs() <= 0.1 * p.sag_rad,
                "{}: {at_rest:.6} rad at rest, {expected:.6} expected (sag {:.6})",
                p.joint.name(),
                p.sag_rad
            );
        }
        assert_eq!(load_sag_offset(&case.plants, &rec, Joint::HeadYaw), None);
    }

    #[test]
    fn the_truth_replayed_on_the_model_robot_meets_the_encoder_floor_and_puts_unseen_servos_back() {
        use crate::effects::{Delay, EffectSet};
        // the data's robot: the knee 20 % softer with a 40 ms dead time, the hip pitch above it
        // (not recorded) 40 % stiffer; knee and ankle recorded
        let base = ModelFile::default_model().apply_to_world(&WorldConfig::embedded());
        let (knee, hip) = (Joint::LKneePitch, Joint::LHipPitch);
        let scaled = |w: &mut WorldConfig, j: Joint, k: f64| {
            let mut g = base.gains_for(j).clone();
            g.kp_nm_per_rad *= k;
            g.kd_nms_per_rad *= k;
            w.servo.joints.insert(j.name().to_string(), g);
        };
        let mut world = base.clone();
        scaled(&mut world, knee, 0.8);
        world.actuator.joints.insert(
            knee.name().to_string(),
            EffectSet {
                delay: Some(Delay {
                    enabled: true,
                    delay_s: 0.04,
                    sensor_s: 0.0,
                }),
                ..Default::default()
            },
        );
        let mut unseen = world.clone();
        scaled(&mut unseen, hip, 1.4);
        let case = |w: &WorldConfig| Case {
            world: w.clone(),
            joints: vec![knee, Joint::LAnklePitch],
            hidden: vec![],
            trials: 2,
            seconds: 3.0,
            seed: 9,
            excitation: Default::default(),
        };
        let ids: BTreeSet<u64> = [0, 1].into();
        let on = |w: &WorldConfig, data: &WorldConfig| {
            let rec = record(&case(data)).unwrap().as_written().unwrap();
            truth_on_model_robot(w, &rec, knee, &ids).unwrap().unwrap()
        };
        // recorded where every servo the data do not show is at the model's gains: the readings
        // are the true angle to the encoder's 0.1° step, 0.029° RMS; 0.045° leaves room for
        // the CSV's rounding and the few samples of two trials
        let floor = on(&world, &world);
        assert!(floor > 0.015 && floor < 0.045, "{floor}°");
        // the stiffer hip is not in the data, so it is put back at the model's gains: the same
        // robot, the same replay to the bit
        let data = record(&case(&world)).unwrap().as_written().unwrap();
        assert_eq!(
            truth_on_model_robot(&unseen, &data, knee, &ids).unwrap(),
            Some(floor)
        );
        // a recorded servo is not put back: told a knee at 0.4 × the model's gains (half the
        // data's), the replay is off its readings
        let mut wrong = world.clone();
        scaled(&mut wrong, knee, 0.4);
        let off = on(&wrong, &world);
        assert!(off > 2.0 * floor, "{off}° against {floor}°");
        // a joint the data do not have gives no answer
        assert_eq!(
            truth_on_model_robot(&world, &data, hip, &ids).unwrap(),
            None
        );
    }
}
