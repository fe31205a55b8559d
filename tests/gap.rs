//! The gap workflow on data in which an effect is hidden: the workflow sees only the recording,
//! the test scores its answer against what was hidden (sim/src/gap/bench.rs). A fast subset of
//! the benchmark that `nao-kick gap --benchmark 30` prints in full.

use nao_kick_sim::gap::ball::{self, BallRecording};
use nao_kick_sim::gap::bench::{inspect_case, run_case, Source};
use nao_kick_sim::gap::joints::analyse;
use nao_kick_sim::gap::model::ModelFile;
use nao_kick_sim::gap::GapOptions;
use nao_kick_sim::WorldConfig;

#[test]
fn the_papers_story_names_one_dead_time_near_30_ms_on_every_joint_and_the_gap_shrinks_5x() {
    let cfg = WorldConfig::embedded();
    let rec = nao_kick_sim::gap::synth::demo_recording(&cfg, 1).unwrap();
    let model = ModelFile::default_model().without_dead_time();
    let a = analyse(&rec, &model, &GapOptions::default()).unwrap();
    let f = &a.report.findings[0];
    assert_eq!(f.effect, "delay");
    // tolerance 20 %: the simulated servo is a PD loop on an inertia, not the model's PT2, so
    // a joint's fitted dead time absorbs a few ms of the servo's own lag (the common one is
    // their median)
    let d = f.params["delay_s"];
    assert!((d - 0.03).abs() <= 0.006, "delay {d}");
    let recorded: Vec<String> = a
        .joints
        .iter()
        .map(|j| j.joint.name().to_string())
        .collect();
    assert_eq!(
        f.joints.len(),
        recorded.len(),
        "{:?} of {recorded:?}",
        f.joints
    );
    // no joint got a dead time of its own beside the common one
    assert_eq!(
        a.report
            .findings
            .iter()
            .filter(|f| f.effect == "delay")
            .count(),
        1,
        "{:?}",
        a.report.findings
    );
    let shrink = a.report.baseline.heldout_rmse / a.report.final_.heldout_rmse;
    assert!(shrink >= 5.0, "held-out gap shrinks only {shrink:.2}×");
}

#[test]
fn hidden_dead_time_velocity_limit_and_offset_are_named_on_their_joints_with_their_parameters() {
    // benchmark data sets 0 (a dead time), 1 (a one-sided velocity limit plus dry friction) and
    // 4 (a sensor offset); the parameter tolerance is the 20 %
    let cfg = WorldConfig::embedded();
    let opts = GapOptions::default();
    for idx in [0usize, 1, 4] {
        let (_, sc) = run_case(&cfg, idx, false, 1, &opts).unwrap();
        assert!(
            sc.hit,
            "case {idx}: hidden {:?}, found {:?}",
            sc.hidden, sc.found
        );
        for e in &sc.param_error {
            assert!(
                e.is_some_and(|e| e <= 0.2),
                "case {idx}: parameter errors {:?}",
                sc.param_error
            );
        }
        // the 3×: with the multibody term the calibrated error of an affected joint is
        // the effect itself, the final one near the encoder's 0.03° (3.7–11× on these sets)
        assert!(sc.shrink >= 3.0, "case {idx}: shrink {}", sc.shrink);
    }
}

#[test]
fn a_hidden_gain_is_recovered_within_20_percent_beside_the_legs_sag() {
    // benchmark data set 23: a gain on LHipRoll and a sensor offset on LAnkleRoll. The leg's sag,
    // which the multibody term carries, grows with the hip's spread as a gain error does; the
    // term's weight is fitted with each candidate, so the gain takes its own share back (a
    // weight fixed before the search took a quarter of it). Tolerance: the 20 %, on
    // k − 1 (on k itself it would say nothing).
    let cfg = WorldConfig::embedded();
    let (_, sc) = run_case(&cfg, 23, false, 1, &GapOptions::default()).unwrap();
    assert!(sc.hit, "hidden {:?}, found {:?}", sc.hidden, sc.found);
    for e in &sc.param_error {
        assert!(
            e.is_some_and(|e| e <= 0.2),
            "parameter errors {:?}",
            sc.param_error
        );
    }
    assert!(sc.shrink >= 3.0, "shrink {}", sc.shrink);
}

#[test]
fn the_multibody_term_takes_the_hung_legs_floor_down_to_half_and_is_no_finding() {
    // effect-free data: whatever the calibrated joint models miss is the multibody leg (and the
    // 0.1° encoder). Without the term hip and knee joints keep 0.1–0.5°; with it the error falls
    // towards the encoder's 0.03°. Asked: at most half, over all joints, held out.
    let cfg = WorldConfig::embedded();
    let c = nao_kick_sim::gap::bench::case(&cfg, 0, true, 1);
    let rec = nao_kick_sim::gap::synth::record(&c)
        .unwrap()
        .as_written()
        .unwrap();
    let model = ModelFile::default_model();
    let on = analyse(&rec, &model, &GapOptions::default()).unwrap();
    let off = analyse(
        &rec,
        &model,
        &GapOptions {
            multibody: false,
            ..Default::default()
        },
    )
    .unwrap();
    let (a, b) = (on.stages[1].1.heldout_rmse, off.stages[1].1.heldout_rmse);
    assert!(
        a <= 0.5 * b,
        "calibrated held-out {a:.3}° with the term, {b:.3}° without"
    );
    // the input model is judged as given, the same either way
    assert_eq!(on.report.baseline, off.report.baseline);
    let mb = on.report.calibration.multibody.as_ref().expect("reported");
    assert_eq!(mb.len(), on.joints.len());
    assert!(mb.values().all(|m| (0.0..=1.5).contains(&m.alpha)));
    assert!(off.report.calibration.multibody.is_none());
    assert!(on.report.findings.is_empty(), "{:?}", on.report.findings);
}

#[test]
fn effect_free_data_give_no_finding_and_the_written_model_keeps_the_servos_speed_limits() {
    let cfg = WorldConfig::embedded();
    let opts = GapOptions::default();
    let input = ModelFile::default_model();
    for idx in 0..2 {
        let (rec, a, sc) = inspect_case(&cfg, Source::Simulator, idx, true, 1, &opts).unwrap();
        assert!(
            sc.found.is_empty(),
            "effect-free set {idx}: found {:?}",
            sc.found
        );
        // The calibrated V_max shapes the lag fitted to the readings and sits well below the
        // limit the data were recorded with (about half of it on these legs); in the simulator
        // it would cap the servo's target and slow the kick (0.33 m against 1.33 m on set 0).
        // So the written model keeps the input's limits, and the motor model gets the fit.
        for j in rec.joints() {
            let (out, inp) = (a.model_out.effects_for(j), input.effects_for(j));
            assert_eq!(out.velocity_limit, inp.velocity_limit, "set {idx}: {j:?}");
            let cal = a.report.calibration.joints[j.name()].v_max_rad_s;
            assert_eq!(
                a.model_out.motors[j.name()].v_max_rad_s,
                cal,
                "set {idx}: {j:?}"
            );
        }
    }
}

#[test]
fn a_joint_mis_zeroed_by_0_3_rad_is_named_as_an_offset_not_hidden_by_a_frozen_lag() {
    // Twice a roll joint's command range: before the lag fits were guarded, calibration and
    // the search's refits froze the lag (V_max at its floor) and reported no finding.
    use nao_kick_sim::gap::bench::{case, score};
    use nao_kick_sim::gap::fit::Effect;
    use nao_kick_sim::gap::synth::{self, HiddenEffect};
    let cfg = WorldConfig::embedded();
    let mut c = case(&cfg, 0, true, 1);
    let joint = *c
        .joints
        .iter()
        .find(|j| j.name().contains("Roll"))
        .expect("effect-free set 0 records a roll joint");
    let h = HiddenEffect {
        effect: Effect::SensorOffset,
        joint,
        params: vec![("offset_rad", 0.3)],
    };
    synth::apply(&mut c.world, &h);
    let rec = synth::record(&c).unwrap().as_written().unwrap();
    let a = analyse(&rec, &ModelFile::default_model(), &GapOptions::default()).unwrap();
    let sc = score(0, std::slice::from_ref(&h), &a, 0.0);
    assert!(sc.hit, "hidden {:?}, found {:?}", sc.hidden, sc.found);
    // the 20 % and 3× (measured: 0.300 rad, 17° → 0.07°)
    assert!(
        sc.param_error[0].is_some_and(|e| e <= 0.2),
        "{:?}",
        sc.param_error
    );
    assert!(sc.shrink >= 3.0, "shrink {}", sc.shrink);
    // the term is set against true angles, so the found offset is not read into it: the
    // calibrated stage may not end above the input model on its own training trials (with the
    // offset in the term it did, 10.1° against 7.7°), and the joint keeps the hung leg's term in
    // its final model as the other joints do (α 0.9–1 on these data; with the offset in the
    // term it fell to 0)
    let (input, calibrated) = (&a.stages[0].1, &a.stages[1].1);
    assert!(
        calibrated.rmse <= input.rmse,
        "calibrated {} vs input {}",
        calibrated.rmse,
        input.rmse
    );
    let terms = a
        .report
        .calibration
        .multibody
        .as_ref()
        .expect("the term is on");
    let alpha = terms[joint.name()].alpha_final;
    assert!(alpha >= 0.5, "final α of {}: {alpha}", joint.name());
}

#[test]
fn ball_channel_names_a_changed_rolling_resistance_within_15_percent() {
    let cfg = WorldConfig::embedded();
    let model = ModelFile::default_model();
    let mut turf = cfg.clone();
    turf.turf.rolling_resistance = 0.102 * 0.7;
    let rec = ball::record(&turf, 10, 3).unwrap();
    // the workflow reads the CSV, as a user's tool would write it
    let rec = BallRecording::parse(&rec.to_csv(), "balls.csv").unwrap();
    let (r, out) = ball::analyse(&rec, &model, &GapOptions::default()).unwrap();
    assert_eq!(r.findings.len(), 1, "{:?}", r.findings);
    assert_eq!(r.findings[0].effect, "rolling_resistance");
    let c = r.findings[0].params["coefficient"];
    assert!((c - 0.0714).abs() / 0.0714 <= 0.15, "coefficient {c}");
    assert_eq!(out.turf.rolling_resistance, c);
    assert!(r.final_.heldout_rmse * 3.0 < r.baseline.heldout_rmse);
}

#[test]
fn unchanged_turf_gives_no_ball_finding() {
    let cfg = WorldConfig::embedded();
    let rec = ball::record(&cfg, 10, 4).unwrap();
    let (r, _) = ball::analyse(&rec, &ModelFile::default_model(), &GapOptions::default()).unwrap();
    assert!(r.findings.is_empty(), "{:?}", r.findings);
}

#[test]
fn gear_play_is_named_as_a_stick_band_and_the_evidence_names_the_look_alike() {
    // benchmark data set 2: gear play on one joint. Play and dry friction leave the same stick band
    // on a servo that does not overshoot, so the workflow may name either; it must name one of the
    // two on the right joint, with the band's width (play = 2 × friction threshold) within 20 %,
    // and say in the evidence that the other fits nearly as well when it does
    let cfg = WorldConfig::embedded();
    let c = nao_kick_sim::gap::bench::case(&cfg, 2, false, 1);
    let rec = nao_kick_sim::gap::synth::record(&c).unwrap();
    let a = analyse(&rec, &ModelFile::default_model(), &GapOptions::default()).unwrap();
    let h = &c.hidden[0];
    assert_eq!(h.effect.name(), "backlash");
    let f = a
        .report
        .findings
        .iter()
        .find(|f| f.joints.iter().any(|j| j == h.joint.name()))
        .expect("a finding on the joint with play");
    let width = match f.effect.as_str() {
        "backlash" => f.params["width_rad"],
        "coulomb_friction" => 2.0 * f.params["threshold_rad"],
        other => panic!("named {other}: {}", f.evidence),
    };
    let truth = h.params[0].1;
    assert!(
        (width - truth).abs() <= 0.2 * truth,
        "band {width} vs play {truth}"
    );
    if f.effect == "coulomb_friction" {
        assert!(
            f.evidence.contains("backlash fits nearly as well"),
            "{}",
            f.evidence
        );
    } else {
        // the fit tries play before the servo and after the motor; this robot's sits before
        let play = a.model_out.effects_for(h.joint).backlash.unwrap();
        assert!(!play.after_motor, "{}", f.evidence);
        assert!(
            f.evidence.contains("play before the servo"),
            "{}",
            f.evidence
        );
    }
}

#[test]
fn dry_friction_and_play_that_fit_a_joint_alike_are_told_apart_by_replaying_each() {
    // benchmark data sets 5 (dry friction on a knee, beside a hip-roll gain) and 26 (play on a
    // knee): on the joint model alone the two fit within 15 % of each other (held-out ratios
    // 0.19 / 0.20 in set 5), and the choice used to tip either way. Replayed on the model's robot
    // with each, the right one leaves about half the held-out error of the other; both sets must
    // name the hidden effect, and the evidence must give the replayed comparison
    let cfg = WorldConfig::embedded();
    for (idx, effect) in [(5, "coulomb_friction"), (26, "backlash")] {
        let c = nao_kick_sim::gap::bench::case(&cfg, idx, false, 1);
        let h = c
            .hidden
            .iter()
            .find(|h| h.effect.name() == effect)
            .expect("the set hides that effect");
        let rec = nao_kick_sim::gap::synth::record(&c).unwrap();
        let a = analyse(&rec, &ModelFile::default_model(), &GapOptions::default()).unwrap();
        let f = a
            .report
            .findings
            .iter()
            .find(|f| f.joints.iter().any(|j| j == h.joint.name()))
            .unwrap_or_else(|| panic!("set {idx}: nothing named on {}", h.joint.name()));
        assert_eq!(f.effect, effect, "set {idx}: {}", f.evidence);
        assert!(
            f.evidence.contains("replayed on the model's robot"),
            "set {idx}: {}",
            f.evidence
        );
    }
}

#[test]
fn a_near_miss_friction_on_a_hip_that_carries_the_leg_is_named_when_judged_on_the_robot() {
    // benchmark data set 15: dry friction (threshold 0.010 rad) on a hip pitch that carries the
    // whole hung-up leg, beside play on its knee. On the joint model with the lag-matched term
    // it takes the held-out error only to 0.73× (a finding needs 0.7×), and the hip stayed at
    // 0.39°. Judged again on the robot, its servo fitted through replays with and without the
    // candidate, it must be named with its threshold within 20 %, and the set's gap must shrink
    // at least 3× as the issue asks of every finding
    let cfg = WorldConfig::embedded();
    let opts = GapOptions::default();
    let (rec, a, sc) = inspect_case(&cfg, Source::Simulator, 15, false, 1, &opts).unwrap();
    assert!(sc.hit, "set 15: {:?}", sc.found);
    for e in &sc.param_error {
        let e = e.expect("every hidden effect found");
        assert!(e <= 0.2, "parameter error {e}");
    }
    assert!(sc.shrink >= 3.0, "shrink {}", sc.shrink);
    // The written model is the one the final errors were judged with: its simulated servos
    // too (the hip's fitted through the replays, the others matched to their lags). Analysed
    // again on the same data it finds nothing more, and its calibration comes back to within a
    // quarter of the first analysis' final held-out error. A second analysis recalibrates T, D,
    // V_max and the servo matching from the written values, so it lands near that error, not
    // on it; a model file without the calibrated servos was 84 % above it (0.138° against
    // 0.075°).
    let hip = a
        .model_out
        .servo
        .get("LHipPitch")
        .expect("the hip's servo is written");
    assert!(
        (hip.kd_nms_per_rad / cfg.servo.leg.kd_nms_per_rad - 1.0).abs() > 0.05,
        "the hip's fitted damping, not the world's: {hip:?}"
    );
    for j in rec.joints() {
        assert!(a.model_out.servo.contains_key(j.name()), "{j:?}");
    }
    let again = analyse(&rec, &a.model_out, &opts).unwrap();
    assert!(
        again.report.findings.is_empty(),
        "{:?}",
        again.report.findings
    );
    let (first, second) = (
        a.report.final_.heldout_rmse,
        again.report.final_.heldout_rmse,
    );
    assert!(
        second <= 1.25 * first,
        "held-out {second:.3}° on the written model against the first analysis' {first:.3}°"
    );
}

#[test]
fn on_data_from_another_generator_dead_time_gain_limit_and_offset_are_named_with_their_parameters()
{
    // the cascade-servo generator of sim/src/gap/independent.rs shares no code with the simulator
    // and has its own plant structure and base parameters (transport delay 25 ms, T 8–18 ms,
    // D 0.6–1.2, load sag). Its data sets 5 (a gain plus gear play), 7 (a one-sided velocity
    // limit plus a sensor offset) and 12 (a dead time 10 ms longer than the robot's): every
    // hidden effect must be named on its joint with its parameter within the 20 %. Its
    // gear play sits after the motor, which the workflow's play after the motor must find as
    // `backlash`; its dry friction still looks like such play (README), so for friction either
    // name counts. The load sag's offsets on other joints are not asserted (README)
    use nao_kick_sim::gap::bench::{inspect_case, Source};
    use nao_kick_sim::gap::fit::Effect;
    let opts = GapOptions::default();
    let base = WorldConfig::embedded();
    let mut kinds = vec![];
    for idx in [5usize, 7, 12] {
        let (_, a, sc) = inspect_case(&base, Source::Independent, idx, false, 1, &opts).unwrap();
        for (h, err) in sc.hidden.iter().zip(&sc.param_error) {
            kinds.push(h.effect);
            let named = |e: &str| {
                sc.found
                    .iter()
                    .any(|(fe, fj)| fe == e && fj.iter().any(|j| j == h.joint.name()))
            };
            match h.effect {
                Effect::CoulombFriction => assert!(
                    named("backlash") || named("coulomb_friction"),
                    "case {idx}: no stick band on {}: {:?}",
                    h.joint.name(),
                    sc.found
                ),
                _ => {
                    assert!(
                        named(h.effect.name()),
                        "case {idx}: {} on {} not named: {:?}",
                        h.effect.name(),
                        h.joint.name(),
                        sc.found
                    );
                    assert!(
                        err.is_some_and(|e| e <= 0.2),
                        "case {idx}: {} parameter error {err:?}",
                        h.effect.name()
                    );
                    if h.effect == Effect::Backlash {
                        // and the model it writes places the play where this generator has it
                        let play = a.model_out.effects_for(h.joint).backlash;
                        assert!(
                            play.as_ref().is_some_and(|b| b.after_motor),
                            "case {idx}: play on {} placed {play:?}",
                            h.joint.name()
                        );
                    }
                }
            }
        }
    }
    // the subset covers five of the six catalogue effects
    for e in [
        Effect::Delay,
        Effect::Gain,
        Effect::Backlash,
        Effect::VelocityLimit,
        Effect::SensorOffset,
    ] {
        assert!(kinds.contains(&e), "{e:?} not in the subset");
    }
}

#[test]
fn an_extra_dead_time_that_gains_enough_only_where_its_joint_moves_is_named_on_its_second_look() {
    // the independent generator's set 0 of seed 2 (fresh data): a hip roll's dead time 20 ms
    // beyond the robot's. The joint stands still most of each trial, so over all held-out
    // samples the dead time cuts the error by less than the 0.08° a finding must gain (0.064° on
    // its second look); a dead time changes nothing at rest, so its second look, on a robot that
    // has it, takes the gain over the samples where the joint moves. It must be named on its
    // joint within the 20 %, by that second look, after a first look that failed the
    // gain alone, with an overall held-out gain under 0.08°: the moving samples decide it.
    use nao_kick_sim::gap::fit::Effect;
    let (_, a, sc) = inspect_case(
        &WorldConfig::embedded(),
        Source::Independent,
        0,
        false,
        2,
        &GapOptions::default(),
    )
    .unwrap();
    assert_eq!(sc.hidden.len(), 1);
    let h = &sc.hidden[0];
    assert_eq!(h.effect, Effect::Delay);
    assert!(
        sc.found
            .iter()
            .any(|(e, j)| e == "delay" && j.iter().any(|j| j == h.joint.name())),
        "delay on {} not named: {:?}",
        h.joint.name(),
        sc.found
    );
    assert!(
        sc.param_error[0].is_some_and(|e| e <= 0.2),
        "dead time error {:?}",
        sc.param_error
    );
    let jr = a.joints.iter().find(|r| r.joint == h.joint).unwrap();
    let step = jr.steps.iter().find(|s| s.effect == Effect::Delay).unwrap();
    assert!(step.second_look, "accepted on the first look");
    let rmse = |s: f64| (s / step.heldout_n as f64).sqrt().to_degrees();
    let overall = rmse(step.heldout_sse_before) - rmse(step.heldout_sse_after);
    assert!(overall < 0.08, "overall held-out gain {overall}°");
    let first = jr
        .candidates
        .iter()
        .find(|c| c.effect == Effect::Delay && !c.second_look && !c.robot_wide)
        .unwrap();
    assert_eq!(first.why_not, vec!["gain below 0.08°".to_string()]);
    // and the report says on what it was judged
    let f = a
        .report
        .findings
        .iter()
        .find(|f| f.effect == "delay")
        .unwrap();
    assert!(
        f.evidence.contains("where the joint moves"),
        "{}",
        f.evidence
    );
}

/// The independent generator's data set `index` (effect-free or not) of `seed` under doublets,
/// analysed with the default options.
fn independent_doublets(
    index: usize,
    effect_free: bool,
    seed: u64,
) -> (
    nao_kick_sim::gap::joints::Analysis,
    nao_kick_sim::gap::bench::CaseScore,
) {
    let (_, a, sc) = nao_kick_sim::gap::bench::inspect_case_with_progress(
        &WorldConfig::embedded(),
        Source::Independent,
        nao_kick_sim::gap::synth::Excitation::Doublets,
        index,
        effect_free,
        seed,
        &GapOptions::default(),
        &|_| {},
    )
    .unwrap();
    (a, sc)
}

#[test]
fn a_gain_the_final_term_does_not_bear_out_is_dropped_and_the_effect_free_data_give_no_finding() {
    // the independent generator's effect-free set 3 of seed 2 under doublets: the search
    // accepts a gain of about 1.012 on LAnklePitch on its second look (judged on a robot whose
    // ankle servo was fitted to the readings), but refitted with the final term the gain leaves
    // the joint's held-out error higher than without it. Nothing is hidden, so nothing may be
    // named; the gain must be kept as dropped, with figures that show no cut, and the final
    // held-out error must be no worse than the calibrated one on that joint.
    use nao_kick_sim::gap::fit::Effect;
    use nao_kick_sim::joints::Joint;
    let (a, sc) = independent_doublets(3, true, 2);
    assert!(sc.hidden.is_empty());
    assert!(a.report.findings.is_empty(), "{:?}", a.report.findings);
    assert!(sc.hit, "{:?}", sc.found);
    let ankle = a
        .joints
        .iter()
        .find(|r| r.joint == Joint::LAnklePitch)
        .unwrap();
    assert!(ankle.steps.is_empty());
    let gone: Vec<_> = ankle.dropped.iter().map(|s| s.effect).collect();
    assert_eq!(gone, vec![Effect::Gain]);
    let st = &ankle.dropped[0];
    assert!(st.heldout_sse_after >= st.heldout_sse_before);
    // the written model has no gain on the ankle, and the joint ends where calibration left it
    let out = a.model_out.joint_model(Joint::LAnklePitch).unwrap();
    assert!(
        out.effects.gain.as_ref().is_none_or(|g| !g.enabled),
        "{:?}",
        out.effects.gain
    );
    assert_eq!(ankle.final_.heldout_rmse, ankle.calibrated.heldout_rmse);
    assert_eq!(sc.dropped.len(), 1);
    assert!(
        sc.dropped[0].starts_with("gain on LAnklePitch"),
        "{}",
        sc.dropped[0]
    );
}

#[test]
fn a_dead_time_found_with_the_search_term_is_refitted_on_the_final_term_and_judged_on_the_final_robot_to_a_3x_shrink(
) {
    // the simulator's set 12 of seed 3 (fits seeded 3, as `gap --benchmark-case 12 --seed 3`):
    // a hip roll's dead time 10 ms beyond the robot's. The search finds it with the term of the
    // robot as calibrated; with the final term, replayed on the robot that has it, the value the
    // search fitted left the joint worse off than without it (until session 36: 0.093° → 0.109°
    // held out). The final refit fits the dead time again on that term, so the finding must cut
    // the joint's held-out error there with a dead time of its own (within the 20 % of
    // the hidden one), and the evidence must give the search's value. A joint with a dead time
    // of its own is then replayed on the final robot with every servo of its leg fitted to the
    // readings, the recorded ones and those the recording does not show: the replay follows
    // them closer than the chain model (a lag plus the term), so its errors must be the joint's
    // final ones, in the finding, the stages and the evidence, and it must follow the held-out
    // readings closer too (0.030° against 0.072° in session 40). The 3× must then hold
    // on the set (3.09× in session 40; 2.76× with only this servo fitted, session 38).
    use nao_kick_sim::gap::fit::Effect;
    let opts = GapOptions {
        seed: 3,
        ..GapOptions::default()
    };
    let (_, a, sc) = inspect_case(
        &WorldConfig::embedded(),
        Source::Simulator,
        12,
        false,
        3,
        &opts,
    )
    .unwrap();
    assert_eq!(sc.hidden.len(), 1);
    let h = &sc.hidden[0];
    assert_eq!(h.effect, Effect::Delay);
    let truth = h.params[0].1;
    let jr = a.joints.iter().find(|r| r.joint == h.joint).unwrap();
    let step = jr.steps.iter().find(|s| s.effect == Effect::Delay).unwrap();
    assert!(
        step.heldout_sse_after < step.heldout_sse_before,
        "the final term does not bear it out: {} → {}",
        step.heldout_sse_before,
        step.heldout_sse_after
    );
    let searched = step
        .found_params
        .as_ref()
        .expect("refitted on the final term")[0]
        .1;
    let refitted = step.params[0].1;
    assert!(
        (refitted - searched).abs() > 1e-4,
        "not refitted: {refitted}"
    );
    // the 20 %
    assert!(
        (refitted - truth).abs() < 0.2 * truth,
        "{refitted} against {truth}"
    );
    let f = a
        .report
        .findings
        .iter()
        .find(|f| f.effect == "delay")
        .unwrap();
    assert!(f.heldout_rmse_after < f.heldout_rmse_before);
    assert!(
        f.evidence.contains(&format!(
            "refitted with the final multibody term, from delay_s = {searched:.4}"
        )),
        "{}",
        f.evidence
    );
    let rf = jr
        .on_robot_final
        .as_ref()
        .expect("replayed on the final robot");
    assert!(rf.used && rf.robot.rmse < rf.chain.rmse, "{rf:?}");
    assert!(rf.robot.heldout_rmse < rf.chain.heldout_rmse, "{rf:?}");
    assert_eq!(jr.final_, rf.robot);
    assert!((f.heldout_rmse_after - rf.robot.heldout_rmse).abs() < 1e-9);
    assert!(
        f.evidence.contains("replayed on the final robot"),
        "{}",
        f.evidence
    );
    // only a joint with a dead time of its own is replayed, and the report's final error and
    // its last stage count the replay alike
    assert!(a
        .joints
        .iter()
        .filter(|r| r.joint != h.joint)
        .all(|r| r.on_robot_final.is_none()));
    assert_eq!(a.report.final_, a.stages.last().unwrap().1);
    assert!(sc.shrink >= 3.0, "gap shrink {:.2}×", sc.shrink);
}

#[test]
fn a_knees_dead_time_shrinks_3x_once_its_legs_unrecorded_servos_are_fitted_where_the_recorded_truth_cannot(
) {
    // the simulator's set 24 of seed 3 (as `gap --benchmark-case 24 --seed 3`): a knee's dead
    // time 10 ms beyond the robot's. The data's robot has every leg servo's gains perturbed,
    // the ones the CSV does not show too, and its HipYawPitch motor (kp × 1.21, kd × 0.84 of
    // the model's) swings the knee's leg. With the unrecorded servos at the model's gains, even
    // the truth (the hidden dead time and every recorded servo at its true gains) shrinks the
    // knee's gap only 2.54× on the model's robot. The knee, replayed on the final robot with
    // every servo of its leg fitted to the readings, recorded or not, must be named right and
    // shrink by the 3× (4.80× in session 40; 2.49× with the recorded servos alone).
    use nao_kick_sim::gap::bench::{case, truth_shrink};
    use nao_kick_sim::gap::synth::record;
    let base = WorldConfig::embedded();
    let opts = GapOptions {
        seed: 3,
        ..GapOptions::default()
    };
    let (rec, a, sc) = inspect_case(&base, Source::Simulator, 24, false, 3, &opts).unwrap();
    assert!(sc.hit, "{:?}", sc.found);
    let knee = sc.hidden[0].joint;
    let jr = a.joints.iter().find(|r| r.joint == knee).unwrap();
    let rf = jr
        .on_robot_final
        .as_ref()
        .expect("replayed on the final robot");
    assert!(rf.used, "{rf:?}");
    // the HipYawPitch motor and the hip above the knee are among the servos fitted, unrecorded
    for name in ["LHipYawPitch", "LHipPitch"] {
        assert!(
            rf.servos.iter().any(|s| s.0 == name && !s.3),
            "{name} not fitted: {:?}",
            rf.servos
        );
    }
    // the data the workflow saw are those the generator recorded
    let c = case(&base, 24, false, 3);
    assert_eq!(record(&c).unwrap().as_written().unwrap(), rec);
    let reference = truth_shrink(&c.world, &rec, &c.hidden, &a)
        .unwrap()
        .unwrap();
    assert!(
        reference < 3.0,
        "the recorded truth reaches {reference:.2}×"
    );
    assert!(sc.shrink >= 3.0, "gap shrink {:.2}×", sc.shrink);
}

#[test]
fn a_one_sided_limit_on_the_servos_target_is_recovered_within_20_percent_with_the_lags_v_max_free_beside_it(
) {
    // the simulator's set 13 of seed 4 (as `gap --benchmark-case 13 --seed 4`): a hip roll
    // limited to 1.87 rad/s one way (16 rad/s the other) on its servo's target, beside dry
    // friction on the hip pitch. Calibration fits the roll one symmetric V_max (about 2.2 rad/s),
    // a compromise between its slow side and its fast one. Kept beside a limit on the target,
    // that V_max throttles the fast side, the placement in the servo wins and its slow side comes
    // out 21.4 % off (session 40). With V_max free beside a limit on the target (one more
    // parameter in the candidate's BIC), the limit must be named on the target, as the simulator
    // places it, with its slow side within the 20 % (5.6 % in session 41).
    use nao_kick_sim::gap::fit::Effect;
    let opts = GapOptions {
        seed: 4,
        ..GapOptions::default()
    };
    let (_, a, sc) = inspect_case(
        &WorldConfig::embedded(),
        Source::Simulator,
        13,
        false,
        4,
        &opts,
    )
    .unwrap();
    assert!(sc.hit, "{:?}", sc.found);
    let (i, h) = sc
        .hidden
        .iter()
        .enumerate()
        .find(|(_, h)| h.effect == Effect::VelocityLimit)
        .unwrap();
    assert!(
        sc.param_error[i].is_some_and(|e| e <= 0.2),
        "slow side's error {:?}",
        sc.param_error
    );
    let jr = a.joints.iter().find(|r| r.joint == h.joint).unwrap();
    let limit = jr.models[2]
        .effects
        .velocity_limit
        .as_ref()
        .expect("a velocity limit in the final model");
    assert!(!limit.in_servo, "placed in the servo: {limit:?}");
    assert!(sc.shrink >= 3.0, "gap shrink {:.2}×", sc.shrink);
}

#[test]
fn a_dead_time_shorter_than_the_robots_is_no_finding_where_a_freed_v_max_trades_against_it() {
    // the simulator's set 25 of seed 3 (as `gap --benchmark-case 25 --seed 3`): a hip pitch
    // limited to 2.10 rad/s one way (13 rad/s the other) on its servo's target, and the ankle
    // pitch below it 10 ms beyond the robot's dead time. Once the hip's limit is in, with its
    // V_max free, a dead time of the hip's own fits 21.5 ms, shorter than the robot's 33.9 ms:
    // the lag's start traded against its speed. On its second look, before the rule, it was named at 28.1 ms. No
    // command acts before it arrives, so a dead time shorter than the robot's must be turned
    // down as such, and the set named exactly right.
    use nao_kick_sim::gap::fit::Effect;
    let opts = GapOptions {
        seed: 3,
        ..GapOptions::default()
    };
    let (_, a, sc) = inspect_case(
        &WorldConfig::embedded(),
        Source::Simulator,
        25,
        false,
        3,
        &opts,
    )
    .unwrap();
    assert!(sc.hit, "{:?}", sc.found);
    let limited = sc
        .hidden
        .iter()
        .find(|h| h.effect == Effect::VelocityLimit)
        .unwrap()
        .joint;
    let jr = a.joints.iter().find(|r| r.joint == limited).unwrap();
    assert!(
        jr.candidates.iter().any(|c| c.effect == Effect::Delay
            && c.why_not
                .iter()
                .any(|w| w.starts_with("shorter than the robot"))),
        "{:?}",
        jr.candidates
            .iter()
            .filter(|c| c.effect == Effect::Delay)
            .map(|c| (&c.params, &c.why_not))
            .collect::<Vec<_>>()
    );
    assert!(sc.shrink >= 3.0, "gap shrink {:.2}×", sc.shrink);
}

#[test]
fn a_one_sided_velocity_limit_that_gains_enough_only_towards_its_slow_side_is_named_on_its_second_look(
) {
    // the independent generator's set 13 of seed 2: an ankle roll whose velocity loop is
    // clamped at 1.31 rad/s upwards (9.2 rad/s downwards). The joint moves upwards fast enough
    // to meet the limit in a small share of each trial, so over all held-out samples the limit
    // cuts the error to 0.6× but by less than the 0.08° a finding must gain; a one-sided limit
    // acts only where the joint moves towards its slow side, so its second look takes the gain
    // there. It must be named on its joint with its slow side within the 20 %, by that
    // second look, with an overall held-out gain under 0.08°, and the evidence must say where it
    // was judged.
    use nao_kick_sim::gap::fit::Effect;
    let (_, a, sc) = inspect_case(
        &WorldConfig::embedded(),
        Source::Independent,
        13,
        false,
        2,
        &GapOptions::default(),
    )
    .unwrap();
    let (i, h) = sc
        .hidden
        .iter()
        .enumerate()
        .find(|(_, h)| h.effect == Effect::VelocityLimit)
        .unwrap();
    assert!(
        sc.found
            .iter()
            .any(|(e, j)| e == "velocity_limit" && j.iter().any(|j| j == h.joint.name())),
        "velocity_limit on {} not named: {:?}",
        h.joint.name(),
        sc.found
    );
    assert!(
        sc.param_error[i].is_some_and(|e| e <= 0.2),
        "slow side's error {:?}",
        sc.param_error
    );
    let jr = a.joints.iter().find(|r| r.joint == h.joint).unwrap();
    let step = jr
        .steps
        .iter()
        .find(|s| s.effect == Effect::VelocityLimit)
        .unwrap();
    assert!(step.second_look, "accepted on the first look");
    let rmse = |s: f64| (s / step.heldout_n as f64).sqrt().to_degrees();
    let overall = rmse(step.heldout_sse_before) - rmse(step.heldout_sse_after);
    assert!(overall < 0.08, "overall held-out gain {overall}°");
    let f = a
        .report
        .findings
        .iter()
        .find(|f| f.effect == "velocity_limit")
        .unwrap();
    assert!(
        f.evidence
            .contains("where the joint moves in the positive direction"),
        "{}",
        f.evidence
    );
}

#[test]
fn joints_with_hidden_effects_on_half_the_robot_do_not_drag_its_dead_time_off() {
    // the independent generator's set 25 of seed 2, without the multibody term (the lag model
    // alone; the calibration's dead time comes before the term): four joints, a one-sided
    // velocity limit on one and gear play on another. Fitted without effects, those two put
    // their dead times at about 19 and 4 ms, and the median of the four, 27 ms, is 8 ms short of
    // the 35 ms the log shows (the generator's 25 ms transport delay and one tick, see
    // sim/src/gap/independent.rs). The two healthy joints then depart from it by more than the
    // 4 ms that makes a joint's own dead time a finding, and were named `delay`. With the found
    // effects in place the joints' median must come back within 2 ms (the fit's resolution on
    // these data is a fraction of the 10 ms tick), the report must say it was recalibrated from
    // the first value, and no `delay` may be named.
    let opts = GapOptions {
        multibody: false,
        ..GapOptions::default()
    };
    let (_, a, sc) = inspect_case(
        &WorldConfig::embedded(),
        Source::Independent,
        25,
        false,
        2,
        &opts,
    )
    .unwrap();
    let d = a.report.calibration.delay_s.unwrap();
    assert!((d - 0.035).abs() < 0.002, "robot's dead time {d} s");
    let d0 = a.delay_recalibrated_from.unwrap();
    assert!((d - d0).abs() >= 0.004, "recalibrated from {d0} s to {d} s");
    assert!(
        !sc.found.iter().any(|(e, _)| e == "delay"),
        "a dead time named: {:?}",
        sc.found
    );
}

#[test]
fn a_symmetric_speed_limit_the_readings_hit_is_calibrated_as_v_max_not_named_as_a_velocity_limit() {
    // the independent generator's effect-free set 6 of seed 1, with doublets: its knee's
    // velocity reference is clamped at 6.6 rad/s both ways, which the steps reach. Calibration
    // started V_max from the model's 38.8 rad/s alone, where the cost is flat, and left it at
    // 53 rad/s; the search then named a one-sided velocity limit on the knee, which its final
    // refit turned into a symmetric one. Calibration must now find the knee's V_max within a
    // factor 2 of the clamp (the lag's V_max caps the motor's speed, the generator clamps a
    // velocity loop's reference: different structures, so no closer), and nothing may be named.
    let (a, sc) = independent_doublets(6, true, 1);
    let v = a.report.calibration.joints["LKneePitch"].v_max_rad_s;
    assert!(
        (3.3..13.2).contains(&v),
        "knee's calibrated V_max {v} rad/s"
    );
    assert!(sc.found.is_empty(), "found {:?}", sc.found);
}

#[test]
fn a_stuck_joint_and_a_sign_flipped_one_are_left_out_and_the_others_are_analysed_as_usual() {
    // independent data set 8 of seed 1: gear play of 0.0256 rad on RAnklePitch, beside
    // LAnklePitch, LHipRoll and RAnkleRoll. Here LHipRoll's sensor reads its first value all
    // along and LAnklePitch is logged with its sign flipped. Both must be left out with the
    // reason in the report, the play still named on its joint within the 20 %, the
    // robot's dead time still the log's 35 ms within the 4 ms a joint must depart to be a
    // finding, and the report unexplained.
    use nao_kick_sim::gap::bench::independent_case_at;
    use nao_kick_sim::gap::independent::record_independent;
    use nao_kick_sim::Joint;
    let case = independent_case_at(8, false, 1);
    let play = case.hidden[0].params[0].1;
    assert_eq!(case.hidden[0].joint, Joint::RAnklePitch);
    let mut rec = record_independent(&case);
    for tr in &mut rec.trials {
        let hip = tr.joints.get_mut(&Joint::LHipRoll).unwrap();
        let stuck = hip.measured[0];
        hip.measured.iter_mut().for_each(|m| *m = stuck);
        let ankle = tr.joints.get_mut(&Joint::LAnklePitch).unwrap();
        ankle.measured.iter_mut().for_each(|m| *m = -*m);
    }
    let a = analyse(&rec, &ModelFile::default_model(), &GapOptions::default()).unwrap();
    let r = &a.report;
    let left: Vec<&str> = r.calibration.left_out.keys().map(|s| s.as_str()).collect();
    assert_eq!(
        left,
        ["LAnklePitch", "LHipRoll"],
        "{:?}",
        r.calibration.left_out
    );
    assert!(r.calibration.left_out["LHipRoll"].contains("do not follow"));
    assert!(r.calibration.left_out["LAnklePitch"].contains("sign convention"));
    let analysed: Vec<&str> = r.calibration.joints.keys().map(|s| s.as_str()).collect();
    assert_eq!(analysed, ["RAnklePitch", "RAnkleRoll"]);
    let f = r
        .findings
        .iter()
        .find(|f| f.effect == "backlash")
        .expect("the play named");
    assert_eq!(f.joints, ["RAnklePitch"]);
    let width = f.params["width_rad"];
    assert!((width / play - 1.0).abs() <= 0.2, "{width} against {play}");
    let d = r.calibration.delay_s.unwrap();
    assert!((d - 0.035).abs() < 0.004, "dead time {d}");
    assert!(r.unexplained);
    // and report.json carries the reasons
    let json = serde_json::to_value(r).unwrap();
    assert!(json["calibration"]["left_out"]["LHipRoll"].is_string());
}
