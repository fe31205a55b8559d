//! `nao-kick gap`: the gap workflow on recorded data (report.json, model.toml, report.md, SVGs),
//! the paper's demo, and the hidden-effect benchmark.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use nao_kick_sim::gap::ball::{self, BallRecording};
use nao_kick_sim::gap::bench::{self, CaseScore};
use nao_kick_sim::gap::fit::Effect;
use nao_kick_sim::gap::joints::{analyse_with_progress, Analysis};
use nao_kick_sim::gap::model::ModelFile;
use nao_kick_sim::gap::synth::Excitation;
use nao_kick_sim::gap::{GapOptions, Report};
use nao_kick_sim::io::write_atomic;
use nao_kick_sim::motor::model::Discretisation;
use nao_kick_sim::motor::Recording;
use nao_kick_sim::{Joint, WorldConfig};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Which data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Channel {
    /// `trial,time_s,joint,command_rad,measured_rad`.
    Joints,
    /// `trial,time_s,x_m,y_m`.
    Ball,
}

/// Source of benchmark data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DataSource {
    /// The simulated robot, hung up, servos perturbed ±25 %.
    Simulator,
    /// sim/src/gap/independent.rs: another plant structure, its own base parameters.
    Independent,
}

/// What the --benchmark / --benchmark-case commands excite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CommandProfile {
    /// Holds and steps (the independent generator adds ramps).
    Steps,
    /// As `steps`, and half the steps of up to 0.05 rad overshoot by their own size for one
    /// tick, so that a command turns back while the joint still moves (tells play from
    /// dry friction).
    Doublets,
}

impl CommandProfile {
    fn excitation(self) -> Excitation {
        match self {
            CommandProfile::Steps => Excitation::Steps,
            CommandProfile::Doublets => Excitation::Doublets,
        }
    }
}

impl DataSource {
    fn bench(self) -> bench::Source {
        match self {
            DataSource::Simulator => bench::Source::Simulator,
            DataSource::Independent => bench::Source::Independent,
        }
    }
}

/// Arguments of `nao-kick gap`.
#[derive(Args, Debug)]
pub struct GapArgs {
    /// Recorded data (CSV).
    #[arg(long, required_unless_present_any = ["demo", "benchmark", "benchmark_case"])]
    measured: Option<PathBuf>,
    /// Which channel the data are.
    #[arg(long, value_enum, default_value_t = Channel::Joints)]
    channel: Channel,
    /// Output folder.
    #[arg(long, default_value = "runs/gap")]
    out: PathBuf,
    /// The paper's story on simulated data: joints — the robot has its 30 ms dead time, the model
    /// none; ball — the turf rolls 30 % heavier than the model says.
    #[arg(long)]
    demo: bool,
    /// The hidden-effect benchmark: this many data sets with effects (plus a third as many
    /// effect-free ones); prints the table and writes benchmark.json.
    #[arg(long)]
    benchmark: Option<usize>,
    /// One data set of the benchmark, to look into: writes its `measured.csv`, the effects hidden
    /// in it (`hidden.json`, which the workflow does not see), the workflow's full output on it,
    /// and its score (`score.json`).
    #[arg(long, conflicts_with_all = ["benchmark", "demo", "measured"])]
    benchmark_case: Option<usize>,
    /// With --benchmark: reuse the data sets already scored in `DIR/cases/` by a run with the
    /// same data, seed, options and version (written after each data set), and run only the
    /// rest. Without it every data set is run and its file rewritten.
    #[arg(long, requires = "benchmark")]
    resume: bool,
    /// With --benchmark-case: the effect-free data set of that index instead.
    #[arg(long, requires = "benchmark_case")]
    effect_free: bool,
    /// Where the --benchmark / --benchmark-case data come from: the simulated robot, or a
    /// cascade-servo generator that shares no code with the simulator.
    #[arg(long, value_enum, default_value_t = DataSource::Simulator, conflicts_with_all = ["measured", "demo"])]
    source: DataSource,
    /// What the --benchmark / --benchmark-case commands excite.
    #[arg(long, value_enum, default_value_t = CommandProfile::Steps, conflicts_with_all = ["measured", "demo"])]
    excitation: CommandProfile,
    /// Leave out the model's multibody term (the simulated robot's leg dynamics beyond each
    /// joint's own lag; see the README): joint models alone.
    #[arg(long)]
    no_multibody: bool,
    /// Judge a joint's own dead time on its chain model alone: do not replay such a joint on
    /// the final robot with its servo fitted to the readings (faster, about 15-30 s a joint).
    #[arg(long)]
    no_delay_on_robot: bool,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed of the fits (and of the demo / benchmark data).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Runs the command. `model` is the global `--model` file.
pub fn run(a: GapArgs, cfg: &WorldConfig, model: Option<&Path>) -> Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let opts = GapOptions {
        seed: a.seed,
        threads: a.threads,
        multibody: !a.no_multibody,
        delay_on_robot: !a.no_delay_on_robot,
        ..Default::default()
    };
    if let Some(n) = a.benchmark {
        let data = (a.source.bench(), a.excitation.excitation());
        return benchmark(cfg, data, n, &opts, &a.out, a.resume);
    }
    if let Some(i) = a.benchmark_case {
        let data = (a.source.bench(), a.excitation.excitation());
        return benchmark_case(cfg, data, i, a.effect_free, &opts, &a.out);
    }
    let model_in = match model {
        Some(p) => ModelFile::load(p)?.read_from(&p.display().to_string()),
        None if a.demo && a.channel == Channel::Joints => {
            ModelFile::default_model().without_dead_time()
        }
        None => ModelFile::default_model(),
    };
    match a.channel {
        Channel::Joints => {
            let rec = if a.demo {
                eprintln!("demo: recording the paper's step experiment on the hung-up robot (30 ms dead time), 6 left-leg motors × 11 steps");
                let rec = nao_kick_sim::gap::synth::demo_recording(cfg, a.seed)?.as_written()?;
                write_atomic(&a.out.join("measured.csv"), rec.to_csv().as_bytes())?;
                rec
            } else {
                let (text, name) = read_measured(&a)?;
                Recording::parse(&text, &name)?
            };
            let t = std::time::Instant::now();
            let an = with_stages(t, |progress| {
                analyse_with_progress(&rec, &model_in, &opts, progress)
            })?;
            let secs = t.elapsed().as_secs_f64();
            write_outputs_joints(&a.out, &an, &model_in, secs)?;
            print_summary(&an.report, &a.out);
            print_dropped(&an);
        }
        Channel::Ball => {
            let rec = if a.demo {
                let mut c = model_in.apply_to_world(cfg);
                c.turf.rolling_resistance *= 1.3;
                eprintln!(
                    "demo: rolling 10 balls on turf with rolling resistance {:.4} (the model says {:.4})",
                    c.turf.rolling_resistance, model_in.turf.rolling_resistance
                );
                let rec = ball::record(&c, 10, a.seed)?.as_written()?;
                write_atomic(&a.out.join("measured.csv"), rec.to_csv().as_bytes())?;
                rec
            } else {
                let (text, name) = read_measured(&a)?;
                BallRecording::parse(&text, &name)?
            };
            let (report, out_model) = ball::analyse(&rec, &model_in, &opts)?;
            write_report(&a.out, &report, &out_model)?;
            ball_plot(
                &a.out.join("ball.svg"),
                &rec,
                &model_in,
                &out_model,
                opts.heldout_every,
            )?;
            let mut md = String::from("# Gap report: ball\n\n");
            stage_table_ball(&mut md, &report);
            findings_md(&mut md, &report);
            md += "\n![held-out balls](ball.svg)\n";
            write_atomic(&a.out.join("report.md"), md.as_bytes())?;
            print_summary(&report, &a.out);
        }
    }
    Ok(())
}

/// Runs `work`, showing the stage it reports: a spinner with the elapsed time on a terminal,
/// otherwise one line per stage on stderr.
fn with_stages<T>(
    start: std::time::Instant,
    work: impl FnOnce(nao_kick_sim::gap::joints::Progress) -> nao_kick_sim::Result<T>,
) -> Result<T> {
    use std::io::IsTerminal;
    if std::io::stderr().is_terminal() {
        let bar = indicatif::ProgressBar::new_spinner();
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} [{elapsed}] {msg}")
                .expect("a valid template"),
        );
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        let out = work(&|stage: &str| bar.set_message(stage.to_string()));
        bar.finish_and_clear();
        Ok(out?)
    } else {
        Ok(work(&|stage: &str| {
            eprintln!("[{:6.1} s] {stage}", start.elapsed().as_secs_f64())
        })?)
    }
}

/// The `--measured` file's text and name.
fn read_measured(a: &GapArgs) -> Result<(String, String)> {
    let p = a.measured.as_ref().context("--measured FILE is needed")?;
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    Ok((text, p.display().to_string()))
}

fn print_summary(r: &Report, out: &Path) {
    if r.findings.is_empty() {
        println!("no missing effect found");
    }
    for f in &r.findings {
        println!(
            "finding: {} on [{}] {:?}: held-out {:.3} → {:.3}",
            f.effect,
            f.joints.join(", "),
            f.params,
            f.heldout_rmse_before,
            f.heldout_rmse_after
        );
    }
    for (j, why) in &r.calibration.left_out {
        println!("left out: {j}: {why}");
    }
    if r.unexplained {
        println!("unexplained residual remains (see report.md)");
    }
    println!(
        "held-out RMSE: input {:.3}, final {:.3}; wrote {}/report.json, model.toml, report.md",
        r.baseline.heldout_rmse,
        r.final_.heldout_rmse,
        out.display()
    );
}

fn write_report(out: &Path, r: &Report, m: &ModelFile) -> Result<()> {
    let text = serde_json::to_string_pretty(r)? + "\n";
    write_atomic(&out.join("report.json"), text.as_bytes())?;
    write_atomic(&out.join("model.toml"), m.to_toml().as_bytes())?;
    Ok(())
}

fn findings_md(md: &mut String, r: &Report) {
    md.push_str("\n## Findings\n\n");
    if r.findings.is_empty() {
        md.push_str("No missing effect found.\n");
    }
    for f in &r.findings {
        let _ = writeln!(
            md,
            "- **{}** on {}: {} — held-out RMSE {:.3} → {:.3}.  \n  Evidence: {}",
            f.effect,
            if f.joints.is_empty() {
                "the turf".to_string()
            } else {
                f.joints.join(", ")
            },
            f.params
                .iter()
                .map(|(k, v)| format!("{k} = {v:.4}"))
                .collect::<Vec<_>>()
                .join(", "),
            f.heldout_rmse_before,
            f.heldout_rmse_after,
            f.evidence
        );
    }
    if r.unexplained {
        md.push_str(if r.calibration.left_out.is_empty() {
            "\n**Unexplained residual**: an error remains that no catalogue effect explains (see the joint table).\n"
        } else {
            "\n**Unexplained residual**: an error remains that no catalogue effect explains (see the joint table, and \"Joints left out\" for joints whose readings the workflow could not take up).\n"
        });
    }
}

fn print_dropped(an: &Analysis) {
    for l in an.dropped_lines() {
        println!("dropped: {l}");
    }
}

fn dropped_md(md: &mut String, an: &Analysis) {
    let lines = an.dropped_lines();
    if lines.is_empty() {
        return;
    }
    md.push_str(
        "\n## Dropped after the replays\n\nThe search accepted these, but refitted with the \
         multibody term of the robot with the effects found they do not cut their joint's \
         held-out error. They are not findings and are not in model.toml; the robot was replayed \
         without them.\n\n",
    );
    for l in lines {
        let _ = writeln!(md, "- {l}");
    }
}

fn stage_table_ball(md: &mut String, r: &Report) {
    md.push_str("| step | RMSE training [m] | RMSE held out [m] |\n|---|---|---|\n");
    let _ = writeln!(
        md,
        "| input model | {:.4} | {:.4} |",
        r.baseline.rmse, r.baseline.heldout_rmse
    );
    let _ = writeln!(
        md,
        "| final | {:.4} | {:.4} |",
        r.final_.rmse, r.final_.heldout_rmse
    );
}

/// report.md's line on the servo gains `model.toml` carries (`written`) for the joints of the
/// multibody term `mb`, and those it leaves as the input model (`input`) has them.
fn servos_line(
    mb: &std::collections::BTreeMap<String, nao_kick_sim::gap::multibody::MultibodyJoint>,
    written: &std::collections::BTreeMap<String, nao_kick_sim::config::ServoGains>,
    input: &std::collections::BTreeMap<String, nao_kick_sim::config::ServoGains>,
) -> String {
    let fresh: Vec<String> = written
        .iter()
        .filter(|(n, g)| input.get(*n) != Some(*g))
        .map(|(n, g)| format!("{n} {:.1} / {:.3}", g.kp_nm_per_rad, g.kd_nms_per_rad))
        .collect();
    let kept: Vec<&str> = mb
        .keys()
        .filter(|n| written.get(*n) == input.get(*n))
        .map(String::as_str)
        .collect();
    let mut line =
        String::from("\nWritten to `model.toml` as `[servo.NAME]` (kp N·m/rad / kd N·m·s/rad): ");
    line.push_str(&if fresh.is_empty() {
        "none".to_string()
    } else {
        fresh.join(", ")
    });
    if !kept.is_empty() {
        let _ = write!(
            line,
            ". Left as the input model has them (a gain at the end of the fits' factor-of-5 \
             range, which the readings did not pin down): {}",
            kept.join(", ")
        );
    }
    line.push_str(".\n");
    line
}

fn write_outputs_joints(out: &Path, an: &Analysis, model_in: &ModelFile, secs: f64) -> Result<()> {
    write_report(out, &an.report, &an.model_out)?;
    let mut md = String::from("# Gap report: joints\n\n");
    let _ = writeln!(
        md,
        "Model under test: {}. {} joints{}, {} training and {} held-out trials per joint; analysed in {:.1} s.\n",
        model_in.source,
        an.data.len(),
        if an.report.calibration.left_out.is_empty() {
            String::new()
        } else {
            format!(" ({} more left out)", an.report.calibration.left_out.len())
        },
        an.data.first().map_or(0, |d| d.train.len()),
        an.data.first().map_or(0, |d| d.test.len()),
        secs
    );
    md.push_str("## The error at each step (all joints, degrees)\n\n| step | RMSE training | RMSE held out |\n|---|---|---|\n");
    for (name, r) in &an.stages {
        let _ = writeln!(md, "| {name} | {:.3} | {:.3} |", r.rmse, r.heldout_rmse);
    }
    let _ =
        writeln!(
            md,
            "\nCalibration (not a finding): robot-wide dead time {}{}.\n",
            an.report.calibration.delay_s.map_or(
                "— (the model has none)".to_string(),
                |d| format!("{:.1} ms", d * 1e3)
            ),
            an.delay_recalibrated_from
                .map_or(String::new(), |d0| format!(
            " (recalibrated: the joints' median was {:.1} ms before the effects found were in \
             place, and the analysis was run again at the new value)",
            d0 * 1e3
        ))
        );
    md.push_str("## Per joint\n\n| joint | T [ms] | D | V [rad/s] | input | calibrated | final (held out, °) | effects added |\n|---|---|---|---|---|---|---|---|\n");
    for j in &an.joints {
        let c = &an.report.calibration.joints[j.joint.name()];
        let _ = writeln!(
            md,
            "| {} | {:.1} | {:.2} | {:.1} | {:.3} | {:.3} | {:.3} | {} |",
            j.joint.name(),
            c.t_s * 1e3,
            c.d,
            c.v_max_rad_s,
            j.baseline.heldout_rmse,
            j.calibrated.heldout_rmse,
            j.final_.heldout_rmse,
            j.steps
                .iter()
                .map(|s| s.effect.name())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if !an.report.calibration.left_out.is_empty() {
        md.push_str(
            "\n## Joints left out\n\nThese joints are in the data but were not analysed. A lag, a \
             dead time and the catalogue's effects explain readings that follow moving commands; \
             a joint whose readings do not, analysed with the others, gets a lag and play at the \
             bounds of their ranges and pulls the robot-wide dead time. A joint the model has no \
             motor for cannot be simulated. Their models in model.toml are the input's, and \
             every replay of the robot still commands them as recorded.\n\n",
        );
        for (joint, why) in &an.report.calibration.left_out {
            let _ = writeln!(md, "- **{joint}**: {why}");
        }
    }
    for j in &an.joints {
        if let Some(rf) = &j.on_robot_final {
            let _ = writeln!(
                md,
                "\n{} has a dead time of its own, so it was also replayed on the final robot \
                 (the model's robot with the effects found, every servo of its limb fitted to the \
                 training readings of the limb's recorded joints through {} replays; this joint's \
                 kp × {:.2}, kd × {:.2}; {}): \
                 {:.3}° training, {:.3}° held out, against its chain model's {:.3}° and {:.3}°. {}",
                j.joint.name(),
                rf.replays,
                rf.kp_scale,
                rf.kd_scale,
                if rf.servos.is_empty() {
                    "no other servo".to_string()
                } else {
                    rf.servos
                        .iter()
                        .map(|(n, kp, kd, rec)| {
                            format!(
                                "{n}{} kp × {kp:.2}, kd × {kd:.2}",
                                if *rec { "" } else { " (not recorded)" }
                            )
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                },
                rf.robot.rmse,
                rf.robot.heldout_rmse,
                rf.chain.rmse,
                rf.chain.heldout_rmse,
                if rf.used {
                    "The replay follows the training readings closer, so its errors are the \
                     joint's final ones and its plot shows the replay."
                } else {
                    "The chain model follows the training readings closer and stays the final \
                     model."
                }
            );
        }
    }
    if let Some(mb) = &an.report.calibration.multibody {
        md.push_str(
            "\nMultibody term (calibration, not a finding): the commands replayed on the model's \
             hung-up robot with each recorded servo matched to the data's lag; per joint, what the \
             simulated joint does beyond its own lag, weighted by α (fitted with each joint \
             model: calibrated, final).\n\n\
             | joint | kp × | kd × | α | α final | term RMS (training, °) |\n|---|---|---|---|---|---|\n",
        );
        for (name, m) in mb {
            let _ = writeln!(
                md,
                "| {name} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} |",
                m.kp_scale, m.kd_scale, m.alpha, m.alpha_final, m.rms_deg
            );
        }
        md.push_str(&servos_line(mb, &an.model_out.servo, &model_in.servo));
    }
    md.push_str("\n## Where the calibrated model's error sits (training trials, RMS °)\n\n| joint | all | after steps | reversals | steady | high velocity | moving + | moving − | steady mean | slope °/rad |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for j in &an.joints {
        let f = &j.features_before;
        let _ = writeln!(
            md,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:+.3} | {:+.2} |",
            j.joint.name(),
            f.all_deg,
            f.transient_deg,
            f.reversal_deg,
            f.steady_deg,
            f.high_velocity_deg,
            f.moving_pos_deg,
            f.moving_neg_deg,
            f.steady_mean_deg,
            f.proportional_deg_per_rad
        );
    }
    findings_md(&mut md, &an.report);
    dropped_md(&mut md, an);
    md.push_str(
        "\n## Candidates tried\n\nEach fit of a catalogue effect, by joint and round (r0 = first; \
         \"robot-wide\" = the one dead time tried on every joint of a model that has none; \
         \"second look\" = judged again with the multibody term of a robot that has it). A finding \
         must depart from what calibration already expresses, lower the training BIC, shrink the \
         held-out RMSE to the ratio given and gain at least the degrees given (a dead time's second \
         look, as it shifts every motion: over the held-out samples where the joint moves; a \
         one-sided velocity limit's, over those where it moves towards its slower side); the \
         verdict lists the tests a candidate failed.\n\n\
         | joint | look | effect | fitted parameters | held-out ratio | training ΔBIC | held-out gain (°) | verdict |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for j in &an.joints {
        if j.candidates.is_empty() {
            let _ = writeln!(
                md,
                "| {} | — | — | — | — | — | — | at the noise floor, not searched |",
                j.joint.name()
            );
        }
        for c in &j.candidates {
            let _ = writeln!(
                md,
                "| {} | {} | {}{} | {} | {:.2} | {:.0} | {} | {} |",
                j.joint.name(),
                if c.robot_wide {
                    "robot-wide".to_string()
                } else if c.second_look {
                    format!("second look, r{}", c.round)
                } else {
                    format!("r{}", c.round)
                },
                c.effect.name(),
                match (c.effect.name(), c.after_motor) {
                    ("backlash", true) => " (after the motor)",
                    ("backlash", false) => " (before the servo)",
                    ("velocity_limit", true) => " (in the servo)",
                    ("velocity_limit", false) => " (on the target)",
                    _ => "",
                },
                c.params
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                c.heldout_ratio,
                c.delta_bic,
                if c.gain_deg.is_finite() {
                    format!("{:+.3}", c.gain_deg)
                } else {
                    "—".to_string()
                },
                {
                    // play's two placements are two candidates, as are a velocity limit's
                    let same_place = |s: &nao_kick_sim::gap::joints::Step| {
                        nao_kick_sim::gap::fit::second_placement(c.effect, &s.model)
                            == c.after_motor
                    };
                    let added = j
                        .steps
                        .iter()
                        .find(|s| s.effect == c.effect && s.common == c.robot_wide);
                    if c.passed && added.is_some_and(same_place) {
                        "✓ added".to_string()
                    } else if c.passed && added.is_some() {
                        format!(
                            "✓ passed; {} placed the other way fits better and was added",
                            if c.effect == Effect::Backlash {
                                "the play"
                            } else {
                                "the limit"
                            }
                        )
                    } else if c.passed {
                        "✓ passed; another effect that fits better was added".to_string()
                    } else {
                        c.why_not.join("; ")
                    }
                }
            );
        }
    }
    // plots: the joints with findings (all joints when there are none)
    let disc = Discretisation::default();
    let mut plotted = vec![];
    for (ji, j) in an.joints.iter().enumerate() {
        if !j.steps.is_empty() || an.report.findings.is_empty() {
            let d = &an.data[ji];
            let seg = &d.test[0];
            let before = seg.predict(&j.models[1], &disc);
            // a joint whose final errors are its replay on the final robot shows that replay
            let after = match &j.on_robot_final {
                Some(rf) if rf.used && rf.heldout_trace.len() == seg.measured.len() => {
                    rf.heldout_trace.clone()
                }
                _ => seg.predict(&j.models[2], &disc),
            };
            let name = format!("joint_{}.svg", j.joint.name());
            joint_plot(
                &out.join(&name),
                j.joint,
                seg.trial,
                &seg.command,
                &seg.measured,
                &before,
                &after,
            )?;
            plotted.push(name);
        }
    }
    md.push_str("\n## Held-out trials, measured vs simulated before and after\n\n");
    for p in plotted {
        let _ = writeln!(md, "![{p}]({p})");
    }
    write_atomic(&out.join("report.md"), md.as_bytes())?;
    Ok(())
}

fn joint_plot(
    path: &Path,
    j: Joint,
    trial: u64,
    cmd: &[f64],
    meas: &[f64],
    before: &[f64],
    after: &[f64],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 420)).into_drawing_area();
        root.fill(&WHITE)?;
        let deg = |v: &[f64]| v.iter().map(|x| x.to_degrees()).collect::<Vec<_>>();
        let all: Vec<f64> = deg(cmd)
            .into_iter()
            .chain(deg(meas))
            .chain(deg(before))
            .chain(deg(after))
            .collect();
        let (lo, hi) = all
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(*x), b.max(*x))
            });
        let pad = 0.05 * (hi - lo).max(1.0);
        let t_end = cmd.len() as f64 * 0.01;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{} — held-out trial {}", j.name(), trial),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc("angle [°]")
            .draw()?;
        let series = |v: &[f64]| {
            v.iter()
                .enumerate()
                .map(|(i, y)| (i as f64 * 0.01, y.to_degrees()))
                .collect::<Vec<_>>()
        };
        chart
            .draw_series(LineSeries::new(
                series(cmd),
                RGBColor(160, 160, 160).stroke_width(1),
            ))?
            .label("command")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(160, 160, 160)));
        chart
            .draw_series(LineSeries::new(series(meas), BLACK.stroke_width(2)))?
            .label("measured")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
        chart
            .draw_series(LineSeries::new(series(before), RED.stroke_width(1)))?
            .label("model before")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
        chart
            .draw_series(LineSeries::new(series(after), BLUE.stroke_width(1)))?
            .label("model after")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}

fn ball_plot(
    path: &Path,
    rec: &BallRecording,
    before: &ModelFile,
    after: &ModelFile,
    every: usize,
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let test: Vec<_> = rec
            .trials
            .iter()
            .enumerate()
            .filter(|(i, _)| i % every.max(2) == every.max(2) - 1)
            .map(|(_, t)| t)
            .collect();
        let xmax = rec
            .trials
            .iter()
            .flat_map(|t| t.x.iter())
            .fold(1.0f64, |a, b| a.max(*b))
            * 1.1;
        let ymax = rec
            .trials
            .iter()
            .flat_map(|t| t.y.iter())
            .fold(0.2f64, |a, b| a.max(b.abs()))
            * 1.2;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "held-out balls: measured (black), model before (red), after (blue)",
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..xmax, -ymax..ymax)?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()?;
        for tr in test {
            chart.draw_series(LineSeries::new(
                tr.x.iter().zip(&tr.y).map(|(a, b)| (*a, *b)),
                BLACK.stroke_width(2),
            ))?;
            for (m, c) in [(before, RED), (after, BLUE)] {
                let p = ball::predict(tr, m.turf.rolling_resistance, m.turf.viscous_drag_per_s);
                chart.draw_series(LineSeries::new(
                    p.iter().map(|q| (q[0], q[1])),
                    c.stroke_width(1),
                ))?;
                if let Some(end) = p.last() {
                    chart.draw_series(std::iter::once(Circle::new(
                        (end[0], end[1]),
                        4,
                        c.filled(),
                    )))?;
                }
            }
        }
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}

/// `--benchmark-case`: one data set, its truth, the workflow's output and the score.
fn benchmark_case(
    cfg: &WorldConfig,
    (source, excitation): (bench::Source, Excitation),
    index: usize,
    effect_free: bool,
    opts: &GapOptions,
    out: &Path,
) -> Result<()> {
    eprintln!(
        "recording benchmark data set {index}{} from the {} (seed {}, {})",
        if effect_free { ", effect-free" } else { "" },
        source_name(source),
        opts.seed,
        excitation_name(excitation)
    );
    let t = std::time::Instant::now();
    let (rec, an, sc) = with_stages(t, |progress| {
        bench::inspect_case_with_progress(
            cfg,
            source,
            excitation,
            index,
            effect_free,
            opts.seed,
            opts,
            progress,
        )
    })?;
    write_atomic(&out.join("measured.csv"), rec.to_csv().as_bytes())?;
    write_atomic(
        &out.join("hidden.json"),
        serde_json::to_string_pretty(&sc.hidden)?.as_bytes(),
    )?;
    if source == bench::Source::Independent {
        // the generator's true base parameters, to set against the calibration
        let case = bench::independent_case_at(index, effect_free, opts.seed);
        write_atomic(
            &out.join("plants.json"),
            serde_json::to_string_pretty(&case.plants)?.as_bytes(),
        )?;
    }
    write_outputs_joints(out, &an, &ModelFile::default_model(), sc.analyse_s)?;
    write_atomic(
        &out.join("score.json"),
        serde_json::to_string_pretty(&sc)?.as_bytes(),
    )?;
    print_summary(&an.report, out);
    print_dropped(&an);
    let hidden: Vec<String> = sc
        .hidden
        .iter()
        .map(|h| format!("{} on {}", h.effect.name(), h.joint.name()))
        .collect();
    println!(
        "hidden: {}; {}; gap shrink on the affected joints {:.2}×",
        if hidden.is_empty() {
            "nothing".to_string()
        } else {
            hidden.join(", ")
        },
        if sc.hit { "named right" } else { "MISSED" },
        sc.shrink
    );
    if let Some(c) = sc.truth_shrink {
        println!(
            "the truth itself on the model's robot (the servos the data do not show at the \
             model's gains) would shrink the gap {c:.2}×"
        );
    }
    Ok(())
}

/// The data sets with effects whose gap shrank less than 3×, each with the shrink the truth
/// itself reaches on the model's robot ([`bench::truth_shrink`]).
fn short_shrinks_section(md: &mut String, scores: &[(bool, CaseScore)]) {
    let short: Vec<&CaseScore> = scores
        .iter()
        .filter(|(free, s)| !free && !s.hidden.is_empty() && !(s.shrink >= 3.0))
        .map(|(_, s)| s)
        .collect();
    if short.is_empty() {
        return;
    }
    md.push_str(
        "\n## Data sets whose gap shrank less than 3×\n\nEach with the shrink of the truth \
         itself replayed on the model's robot: the data's robot with its hidden effects and every \
         recorded servo's true gains, the servos the recording does not show at the model's \
         gains. The scorer uses the truth; the workflow never sees it. Where that is under 3×, \
         knowing every hidden parameter and every recorded servo exactly would not reach 3× on \
         the model's robot either; only what the recorded readings tell of the other servos \
         can (the workflow fits them for a joint's own dead time).\n\n\
         | data set | hidden | gap shrink | the truth on the model's robot |\n|---|---|---|---|\n",
    );
    for s in short {
        let hidden: Vec<String> = s
            .hidden
            .iter()
            .map(|h| format!("{} on {}", h.effect.name(), h.joint.name()))
            .collect();
        let _ = writeln!(
            md,
            "| {} | {} | {:.2}× | {} |",
            s.index,
            hidden.join(", "),
            s.shrink,
            s.truth_shrink
                .map_or("— (not measured)".to_string(), |c| format!("{c:.2}×"))
        );
    }
}

fn excitation_name(e: Excitation) -> &'static str {
    match e {
        Excitation::Steps => "commands of holds and steps",
        Excitation::Doublets => {
            "commands with doublets (half the steps of up to 0.05 rad overshoot for a tick)"
        }
    }
}

fn source_name(s: bench::Source) -> &'static str {
    match s {
        bench::Source::Simulator => "simulated robot",
        bench::Source::Independent => "independent cascade-servo generator",
    }
}

/// The benchmark's data sets that did not come out as expected, each with what was hidden and
/// what was named; for the independent generator also each hidden joint's true time constant and
/// damping (`plants.json`), which decide whether look-alike effects can be told apart.
fn misses_section(md: &mut String, source: bench::Source, scores: &[(bool, CaseScore)], seed: u64) {
    let misses: Vec<_> = scores.iter().filter(|(_, s)| !s.hit).collect();
    if misses.is_empty() {
        return;
    }
    md.push_str("\n| data set | hidden | named | what went wrong |\n|---|---|---|---|\n");
    for (free, sc) in &misses {
        let plants = (source == bench::Source::Independent)
            .then(|| bench::independent_case_at(sc.index, *free, seed).plants);
        let hidden: Vec<String> = sc
            .hidden
            .iter()
            .map(|h| {
                let params: Vec<String> = h
                    .params
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.4}"))
                    .collect();
                let plant = plants
                    .as_ref()
                    .and_then(|ps| ps.iter().find(|p| p.joint == h.joint))
                    .map(|p| format!("; true T {:.1} ms, D {:.2}", 1e3 * p.t_s, p.d))
                    .unwrap_or_default();
                format!(
                    "{} on {} ({}{plant})",
                    h.effect.name(),
                    h.joint.name(),
                    params.join(", ")
                )
            })
            .collect();
        let named: Vec<String> = sc
            .found
            .iter()
            .map(|(e, js)| format!("{e} on {}", js.join(", ")))
            .collect();
        let wrong: Vec<String> = bench::misses(sc).iter().map(|m| m.to_string()).collect();
        let _ = writeln!(
            md,
            "| {}{} | {} | {} | {} |",
            sc.index,
            if *free { " (effect-free)" } else { "" },
            if hidden.is_empty() {
                "nothing".to_string()
            } else {
                hidden.join("; ")
            },
            if named.is_empty() {
                "nothing".to_string()
            } else {
                named.join("; ")
            },
            wrong.join("; ")
        );
    }
    // the same misses counted by kind, so that a reader sees which confusions dominate
    let mut kinds: Vec<(String, Vec<String>)> = vec![];
    for (free, sc) in &misses {
        for m in bench::misses(sc) {
            let set = format!("{}{}", sc.index, if *free { " (effect-free)" } else { "" });
            match kinds.iter_mut().find(|(k, _)| *k == m.kind()) {
                Some((_, sets)) => sets.push(set),
                None => kinds.push((m.kind(), vec![set])),
            }
        }
    }
    kinds.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then(a.0.cmp(&b.0)));
    md.push_str("\n| kind of miss | joints | data sets |\n|---|---|---|\n");
    for (k, sets) in &kinds {
        let mut uniq = sets.clone();
        uniq.dedup();
        let _ = writeln!(md, "| {k} | {} | {} |", sets.len(), uniq.join(", "));
    }
}

/// The benchmark's counts (the figures).
struct Totals {
    /// Data sets with effects, and those exactly right.
    with_effects: usize,
    exactly_right: usize,
    /// Effect-free data sets, and those with a finding.
    effect_free: usize,
    free_with_finding: usize,
    /// Hidden effects, and those named on their own joint.
    hidden: usize,
    named: usize,
    /// Named effects with a recovered parameter, and those within 20 % of the truth.
    with_param: usize,
    within_20: usize,
    /// Data sets with effects whose affected joints' gap shrank at least 3×.
    shrink_3x: usize,
    median_shrink: f64,
    /// Median and longest analysis time over every data set, s.
    median_s: f64,
    slowest_s: f64,
    /// Data sets with effects that would be exactly right if look-alikes counted, and
    /// effect-free ones with a finding that is not a look-alike.
    right_but_look_alikes: usize,
    free_with_other_finding: usize,
    /// Joints missed by each kind of look-alike.
    stick_bands: usize,
    load_sags: usize,
}

fn totals(scores: &[(bool, CaseScore)]) -> Totals {
    let mut t = Totals {
        with_effects: 0,
        exactly_right: 0,
        effect_free: 0,
        free_with_finding: 0,
        hidden: 0,
        named: 0,
        with_param: 0,
        within_20: 0,
        shrink_3x: 0,
        median_shrink: f64::NAN,
        median_s: crate::median(scores.iter().map(|(_, s)| s.analyse_s).collect()),
        slowest_s: scores.iter().map(|(_, s)| s.analyse_s).fold(0.0, f64::max),
        right_but_look_alikes: 0,
        free_with_other_finding: 0,
        stick_bands: 0,
        load_sags: 0,
    };
    let mut shrinks = vec![];
    for (free, sc) in scores {
        // each miss that a look-alike accounts for, by kind
        for m in bench::misses(sc) {
            match bench::look_alike_for(sc, &m) {
                Some(bench::LookAlike::StickBand) => t.stick_bands += 1,
                Some(bench::LookAlike::LoadSag | bench::LookAlike::LoadSagGain) => t.load_sags += 1,
                None => {}
            }
        }
        let alike = bench::right_but_for_look_alikes(sc);
        if *free {
            t.effect_free += 1;
            if !sc.found.is_empty() {
                t.free_with_finding += 1;
                if !alike {
                    t.free_with_other_finding += 1;
                }
            }
            continue;
        }
        t.with_effects += 1;
        if sc.hit {
            t.exactly_right += 1;
        }
        if alike {
            t.right_but_look_alikes += 1;
        }
        for (h, err) in sc.hidden.iter().zip(&sc.param_error) {
            t.hidden += 1;
            if bench::named_on_its_joint(h, &sc.found) {
                t.named += 1;
                if let Some(e) = err {
                    t.with_param += 1;
                    if *e <= 0.2 {
                        t.within_20 += 1;
                    }
                }
            }
        }
        if sc.shrink >= 3.0 {
            t.shrink_3x += 1;
        }
        shrinks.push(sc.shrink);
    }
    t.median_shrink = crate::median(shrinks);
    t
}

/// One scored data set of a `--benchmark` run, as `DIR/cases/` keeps it for `--resume`.
#[derive(Debug, serde::Serialize, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct CaseFile {
    /// `simulator` or `independent`.
    source: String,
    seed: u64,
    /// What else decides the result: the analysis options (not the thread count, which does
    /// not change it), the world the simulator's data are recorded in, and the version.
    fingerprint: String,
    index: usize,
    effect_free: bool,
    found: Vec<(String, Vec<String>)>,
    hit: bool,
    param_error: Vec<Option<f64>>,
    /// None where the run's shrink was not finite (JSON has no NaN).
    shrink: Option<f64>,
    analyse_s: f64,
    /// The shrink the truth reaches on the model's robot (absent in files of earlier runs).
    #[serde(default)]
    truth_shrink: Option<f64>,
    look_alikes: Vec<(bench::LookAlike, String)>,
    /// Steps dropped after the replays (absent in files of earlier runs).
    #[serde(default)]
    dropped: Vec<String>,
}

/// FNV-1a of what decides a benchmark data set's result besides its source, seed and index.
fn case_fingerprint(
    cfg: &WorldConfig,
    (source, excitation): (bench::Source, Excitation),
    opts: &GapOptions,
) -> String {
    let mut o = opts.clone();
    o.threads = 0;
    let world = match source {
        bench::Source::Simulator => format!("{cfg:?}"),
        bench::Source::Independent => String::new(),
    };
    let text = format!("{}|{o:?}|{world}|{excitation:?}", env!("CARGO_PKG_VERSION"));
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn case_path(dir: &Path, index: usize, effect_free: bool) -> PathBuf {
    dir.join(format!(
        "{}{index:02}.json",
        if effect_free { "effect-free-" } else { "" }
    ))
}

/// Where a benchmark data set's `report.json` goes, beside its score.
fn report_path(dir: &Path, index: usize, effect_free: bool) -> PathBuf {
    case_path(dir, index, effect_free).with_extension("report.json")
}

fn source_key(source: bench::Source) -> &'static str {
    match source {
        bench::Source::Simulator => "simulator",
        bench::Source::Independent => "independent",
    }
}

/// Writes one data set's score to `DIR/cases/`.
fn save_case(
    path: &Path,
    source: bench::Source,
    seed: u64,
    fingerprint: &str,
    effect_free: bool,
    sc: &CaseScore,
) -> Result<()> {
    let f = CaseFile {
        source: source_key(source).to_string(),
        seed,
        fingerprint: fingerprint.to_string(),
        index: sc.index,
        effect_free,
        found: sc.found.clone(),
        hit: sc.hit,
        param_error: sc.param_error.clone(),
        shrink: sc.shrink.is_finite().then_some(sc.shrink),
        analyse_s: sc.analyse_s,
        truth_shrink: sc.truth_shrink,
        look_alikes: sc.look_alikes.clone(),
        dropped: sc.dropped.clone(),
    };
    write_atomic(path, serde_json::to_string_pretty(&f)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// A data set's score kept by an earlier run, checked against this run and against the data
/// set's hidden effects (drawn again, not recorded). `Ok(None)`: no file.
fn load_case(
    path: &Path,
    source: bench::Source,
    seed: u64,
    fingerprint: &str,
    index: usize,
    effect_free: bool,
    hidden: Vec<nao_kick_sim::gap::synth::HiddenEffect>,
) -> Result<Option<CaseScore>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let f: CaseFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a benchmark data set's score", path.display()))?;
    let differs = |field: &str, kept: String, now: String| {
        anyhow::anyhow!(
            "{}: field `{field}` is {kept}, this run's is {now}: it was written by another \
             benchmark run; use another --out, or run without --resume",
            path.display()
        )
    };
    if f.source != source_key(source) {
        return Err(differs("source", f.source, source_key(source).into()));
    }
    if f.seed != seed {
        return Err(differs("seed", f.seed.to_string(), seed.to_string()));
    }
    if f.fingerprint != fingerprint {
        return Err(differs(
            "fingerprint (analysis options, world, version)",
            f.fingerprint,
            fingerprint.into(),
        ));
    }
    if f.index != index || f.effect_free != effect_free {
        return Err(differs(
            "index",
            format!(
                "{}{}",
                if f.effect_free { "effect-free " } else { "" },
                f.index
            ),
            format!("{}{index}", if effect_free { "effect-free " } else { "" }),
        ));
    }
    if f.param_error.len() != hidden.len() || f.hit != bench::is_hit(&hidden, &f.found) {
        bail!(
            "{}: its findings do not fit the effects hidden in this data set; delete it to run \
             the data set again",
            path.display()
        );
    }
    Ok(Some(CaseScore {
        index,
        hidden,
        found: f.found,
        hit: f.hit,
        param_error: f.param_error,
        shrink: f.shrink.unwrap_or(f64::NAN),
        analyse_s: f.analyse_s,
        truth_shrink: f.truth_shrink,
        look_alikes: f.look_alikes,
        dropped: f.dropped,
    }))
}

fn benchmark(
    cfg: &WorldConfig,
    (source, excitation): (bench::Source, Excitation),
    n: usize,
    opts: &GapOptions,
    out: &Path,
    resume: bool,
) -> Result<()> {
    if n == 0 {
        bail!("--benchmark needs at least one data set");
    }
    let cases_dir = out.join("cases");
    std::fs::create_dir_all(&cases_dir)
        .with_context(|| format!("creating {}", cases_dir.display()))?;
    let fingerprint = case_fingerprint(cfg, (source, excitation), opts);
    let mut reused = 0;
    let n_free = n.div_ceil(3).max(1);
    let total = n + n_free;
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} data sets  {msg}  ETA {eta}")
            .expect("template"),
    );
    // where stderr is not a terminal the bar is hidden: a line per data set instead
    let mut lines = bar.is_hidden().then(crate::optim_cmd::LineClock::new);
    let mut scores: Vec<(bool, CaseScore)> = vec![];
    let mut hits = 0;
    for k in 0..total {
        let free = k >= n;
        let idx = if free { k - n } else { k };
        let path = case_path(&cases_dir, idx, free);
        let kept = if resume {
            let hidden = bench::hidden_effects(cfg, source, idx, free, opts.seed);
            load_case(&path, source, opts.seed, &fingerprint, idx, free, hidden)?
        } else {
            None
        };
        let was_kept = kept.is_some();
        let sc = match kept {
            Some(sc) => {
                reused += 1;
                sc
            }
            None => {
                let (_, analysis, sc) = bench::inspect_case_with_progress(
                    cfg,
                    source,
                    excitation,
                    idx,
                    free,
                    opts.seed,
                    opts,
                    &|_| {},
                )?;
                // the data set's whole report (its findings with their evidence) beside its
                // score, written first, so that a score this build writes has its report (one
                // kept by --resume from an older build may have none)
                let report = report_path(&cases_dir, idx, free);
                let text = serde_json::to_string_pretty(&analysis.report)? + "\n";
                write_atomic(&report, text.as_bytes())
                    .with_context(|| format!("writing {}", report.display()))?;
                save_case(&path, source, opts.seed, &fingerprint, free, &sc)?;
                sc
            }
        };
        // (for an effect-free set, "hit" means nothing was named)
        if sc.hit {
            hits += 1;
        }
        if let Some(clock) = lines.as_mut() {
            clock.line(
                &format!(
                    "data set {}/{total} ({}{idx}): {} in {:.1} s{}; {hits}/{} as expected",
                    k + 1,
                    if free { "effect-free " } else { "" },
                    if sc.hit {
                        "as expected"
                    } else {
                        "not as expected"
                    },
                    sc.analyse_s,
                    if was_kept {
                        " (kept from an earlier run)"
                    } else {
                        ""
                    },
                    k + 1
                ),
                true,
            );
        }
        bar.set_message(format!("{hits}/{} as expected", k + 1));
        bar.inc(1);
        scores.push((free, sc));
    }
    bar.finish_and_clear();
    if resume {
        eprintln!(
            "{reused} of {total} data sets kept from {}, {} run",
            cases_dir.display(),
            total - reused
        );
    }
    // table: effect × hit rate × parameter error × gap shrink
    let mut md = String::new();
    let _ = writeln!(
        md,
        "Data: {}, seed {}, {}.\n",
        source_name(source),
        opts.seed,
        excitation_name(excitation)
    );
    let _ = writeln!(md, "| effect | data sets | named right (effect and joint) | median parameter error | worst parameter error | median gap shrink | worst gap shrink |");
    md.push_str("|---|---|---|---|---|---|---|\n");
    for e in Effect::ALL {
        let mut n_e = 0;
        let mut named = 0;
        let mut errs = vec![];
        let mut shrinks = vec![];
        for (free, sc) in &scores {
            if *free {
                continue;
            }
            for (hi, h) in sc.hidden.iter().enumerate() {
                if h.effect != e {
                    continue;
                }
                n_e += 1;
                if bench::named_on_its_joint(h, &sc.found) {
                    named += 1;
                }
                if let Some(p) = sc.param_error[hi] {
                    errs.push(p);
                }
                shrinks.push(sc.shrink);
            }
        }
        let worst_e = errs.iter().copied().fold(f64::NAN, f64::max);
        let worst_s = shrinks.iter().copied().fold(f64::NAN, f64::min);
        // "—" where no data set has the effect (or none of its parameters was recovered)
        let fmt = |v: f64, scale: f64, unit: &str| {
            if v.is_nan() {
                "—".to_string()
            } else {
                format!("{:.1}{unit}", scale * v)
            }
        };
        let _ = writeln!(
            md,
            "| {} | {} | {}/{} | {} | {} | {} | {} |",
            e.name(),
            n_e,
            named,
            n_e,
            fmt(crate::median(errs), 100.0, " %"),
            fmt(worst_e, 100.0, " %"),
            fmt(crate::median(shrinks), 1.0, "×"),
            fmt(worst_s, 1.0, "×")
        );
    }
    let t = totals(&scores);
    let _ = writeln!(
        md,
        "\nData sets with effects: {}/{} exactly right (every hidden effect named on its joint, nothing else named). Effect-free data sets with a finding: {}/{}. Hidden effects named on their joint: {}/{}, and {} of their {} parameters within 20 %. Gap shrink on the affected joints ≥ 3× in {}/{} data sets with effects (median {:.1}×). Analysis median {:.1} s, slowest {:.1} s on {} thread{}.",
        t.exactly_right,
        t.with_effects,
        t.free_with_finding,
        t.effect_free,
        t.named,
        t.hidden,
        t.within_20,
        t.with_param,
        t.shrink_3x,
        t.with_effects,
        t.median_shrink,
        t.median_s,
        t.slowest_s,
        opts.threads,
        if opts.threads == 1 { "" } else { "s" }
    );
    if t.stick_bands + t.load_sags > 0 {
        let _ = writeln!(
            md,
            "\nLook-alikes (checked against the truth by the scorer, not by the workflow): {} joint{} with play named as dry friction or the other way, the stick band's width within 20 %; {} joint{} with a `sensor_offset` where none was hidden (or a `gain`, read as the offset it gives at the joint's mean command) that is the generator's own load sag within 20 %. They stay misses above. Counted as right, {}/{} data sets with effects would be exactly right, and {}/{} effect-free data sets would have a finding.",
            t.stick_bands,
            if t.stick_bands == 1 { "" } else { "s" },
            t.load_sags,
            if t.load_sags == 1 { "" } else { "s" },
            t.right_but_look_alikes,
            t.with_effects,
            t.free_with_other_finding,
            t.effect_free,
        );
    }
    dropped_section(&mut md, &scores);
    short_shrinks_section(&mut md, &scores);
    misses_section(&mut md, source, &scores, opts.seed);
    println!("{md}");
    let js = serde_json::json!({
        "cases": scores.iter().map(|(free, s)| serde_json::json!({"effect_free": free, "score": s})).collect::<Vec<_>>(),
        "exactly_right": t.exactly_right, "with_effects": t.with_effects,
        "effect_free_with_finding": t.free_with_finding, "effect_free": t.effect_free, "source": source, "excitation": excitation,
        "look_alikes": {"stick_band_joints": t.stick_bands, "load_sag_joints": t.load_sags,
            "exactly_right_if_counted": t.right_but_look_alikes,
            "effect_free_with_finding_if_counted": t.free_with_other_finding},
    });
    write_atomic(
        &out.join("benchmark.json"),
        (serde_json::to_string_pretty(&js)? + "\n").as_bytes(),
    )?;
    write_atomic(&out.join("benchmark.md"), md.as_bytes())?;
    Ok(())
}

/// The steps that the final term did not bear out, by data set, where there are any.
fn dropped_section(md: &mut String, scores: &[(bool, CaseScore)]) {
    let with: Vec<&(bool, CaseScore)> = scores
        .iter()
        .filter(|(_, s)| !s.dropped.is_empty())
        .collect();
    if with.is_empty() {
        return;
    }
    let steps: usize = with.iter().map(|(_, s)| s.dropped.len()).sum();
    let _ = writeln!(
        md,
        "\n## Dropped after the replays\n\n{steps} step{} in {} data set{}: accepted by the search, but refitted with the multibody term of the robot with the effects found they did not cut their joint's held-out error, so they are not findings.\n",
        if steps == 1 { "" } else { "s" },
        with.len(),
        if with.len() == 1 { "" } else { "s" },
    );
    for (free, s) in with {
        for l in &s.dropped {
            let _ = writeln!(
                md,
                "- {}{}: {l}",
                if *free { "effect-free " } else { "" },
                s.index
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// report.md says which servos `model.toml` carries, with their gains, and which it leaves
    /// as the input model has them.
    #[test]
    fn report_md_lists_the_written_servo_gains_and_the_ones_left_as_they_were() {
        use nao_kick_sim::gap::multibody::MultibodyJoint;
        let term = |kp: f64| MultibodyJoint {
            kp_scale: kp,
            kd_scale: 1.0,
            alpha: 1.0,
            alpha_final: 1.0,
            rms_deg: 0.1,
        };
        let mb = std::collections::BTreeMap::from([
            ("LKneePitch".to_string(), term(0.9)),
            ("RHipRoll".to_string(), term(5.0)),
        ]);
        let mut g = WorldConfig::embedded().servo.leg;
        g.kp_nm_per_rad = 72.0;
        let written = std::collections::BTreeMap::from([("LKneePitch".to_string(), g.clone())]);
        let line = servos_line(&mb, &written, &Default::default());
        assert!(line.contains("LKneePitch 72.0 / 1.000"), "{line}");
        assert!(line.contains("Left as the input model has them"), "{line}");
        assert!(line.trim_end().ends_with("RHipRoll."), "{line}");
        let none = servos_line(&mb, &Default::default(), &Default::default());
        assert!(none.contains("): none. Left"), "{none}");
        // a joint whose gains stay the input model's is left as it was, not dropped from the line
        let input = std::collections::BTreeMap::from([("RHipRoll".to_string(), g.clone())]);
        let mut carried = written.clone();
        carried.insert("RHipRoll".into(), g);
        let again = servos_line(&mb, &carried, &input);
        assert!(again.trim_end().ends_with("RHipRoll."), "{again}");
    }

    /// `--resume` takes a data set's kept score back only from a run of the same benchmark: the
    /// same source, seed and options, the same data set, findings that fit its hidden effects;
    /// anything else is an error naming the file and the field.
    #[test]
    fn a_kept_benchmark_score_is_reused_only_by_a_run_of_the_same_benchmark() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = WorldConfig::embedded();
        let src = bench::Source::Independent;
        let opts = GapOptions::default();
        let steps = (src, Excitation::Steps);
        let fp = case_fingerprint(&cfg, steps, &opts);
        let hidden = bench::hidden_effects(&cfg, src, 3, false, 7);
        let found: Vec<(String, Vec<String>)> = hidden
            .iter()
            .map(|h| {
                (
                    h.effect.name().to_string(),
                    vec![h.joint.name().to_string()],
                )
            })
            .collect();
        let sc = CaseScore {
            index: 3,
            hidden: hidden.clone(),
            found,
            hit: true,
            param_error: vec![Some(0.05); hidden.len()],
            shrink: 6.5,
            analyse_s: 12.0,
            truth_shrink: None,
            look_alikes: vec![(bench::LookAlike::StickBand, "LKneePitch".into())],
            dropped: vec!["gain on LKneePitch (k = 1.0100): held-out RMSE 0.100° → 0.110°".into()],
        };
        let path = case_path(dir.path(), 3, false);
        let load = |seed: u64, fp: &str, index: usize, free: bool| {
            let h = bench::hidden_effects(&cfg, src, index, free, seed);
            load_case(&path, src, seed, fp, index, free, h)
        };
        let err = |r: Result<Option<CaseScore>>| format!("{:#}", r.expect_err("must refuse"));
        let err_fp = |r: Result<Option<CaseScore>>| err(r).contains("fingerprint");
        assert!(load(7, &fp, 3, false).unwrap().is_none(), "no file yet");
        save_case(&path, src, 7, &fp, false, &sc).unwrap();
        let back = load(7, &fp, 3, false).unwrap().expect("kept");
        assert_eq!(
            (
                &back.found,
                back.hit,
                &back.param_error,
                back.shrink,
                back.analyse_s
            ),
            (&sc.found, sc.hit, &sc.param_error, sc.shrink, sc.analyse_s)
        );
        assert_eq!(back.hidden, hidden);
        assert_eq!(back.look_alikes, sc.look_alikes);
        assert_eq!(back.dropped, sc.dropped);
        // the thread count does not change a result, so it does not change the fingerprint
        let two = GapOptions {
            threads: 2,
            ..opts.clone()
        };
        assert_eq!(case_fingerprint(&cfg, steps, &two), fp);
        let other = GapOptions {
            multibody: !opts.multibody,
            ..opts.clone()
        };
        let other_fp = case_fingerprint(&cfg, steps, &other);
        assert_ne!(other_fp, fp);
        // other commands are other data
        let doublets = case_fingerprint(&cfg, (src, Excitation::Doublets), &opts);
        assert_ne!(doublets, fp);
        assert!(err_fp(load(7, &doublets, 3, false)));
        let e = err(load(8, &fp, 3, false));
        assert!(e.contains(&path.display().to_string()), "{e}");
        assert!(e.contains("`seed` is 7, this run's is 8"), "{e}");
        assert!(err(load(7, &other_fp, 3, false)).contains("fingerprint"));
        let e = err(load_case(
            &path,
            bench::Source::Simulator,
            7,
            &fp,
            3,
            false,
            hidden.clone(),
        ));
        assert!(e.contains("`source` is independent"), "{e}");
        assert!(err(load(7, &fp, 3, true)).contains("`index` is 3"));
        // a score whose findings do not fit the data set's hidden effects
        let wrong = CaseScore {
            hit: false,
            ..sc.clone()
        };
        save_case(&path, src, 7, &fp, false, &wrong).unwrap();
        assert!(err(load(7, &fp, 3, false)).contains("do not fit the effects hidden"));
        // a file that is not a score, and one with an unknown field
        std::fs::write(&path, "{\"source\": 1}").unwrap();
        assert!(err(load(7, &fp, 3, false)).contains("not a benchmark data set's score"));
        let mut v: serde_json::Value = serde_json::from_str(
            &serde_json::to_string(&CaseFile {
                source: "independent".into(),
                seed: 7,
                fingerprint: fp.clone(),
                index: 3,
                effect_free: false,
                found: sc.found.clone(),
                hit: true,
                param_error: sc.param_error.clone(),
                shrink: None,
                analyse_s: 1.0,
                truth_shrink: None,
                look_alikes: vec![],
                dropped: vec![],
            })
            .unwrap(),
        )
        .unwrap();
        v["extra"] = serde_json::json!(1);
        std::fs::write(&path, v.to_string()).unwrap();
        assert!(err(load(7, &fp, 3, false)).contains("unknown field"));
        // a shrink JSON could not hold comes back as the run had it, not as a number
        v.as_object_mut().unwrap().remove("extra");
        std::fs::write(&path, v.to_string()).unwrap();
        assert!(load(7, &fp, 3, false).unwrap().unwrap().shrink.is_nan());
    }

    /// The table rows of `md` that start with a data-set number.
    fn numbered_rows(md: &str) -> Vec<&str> {
        md.lines()
            .filter(|l| {
                l.strip_prefix("| ")
                    .is_some_and(|r| r.starts_with(|c: char| c.is_ascii_digit()))
            })
            .collect()
    }

    /// Each data set with effects whose gap shrank less than 3× is listed with the shrink the
    /// truth reaches on the model's robot; sets at 3× or more, effect-free sets and a run with
    /// no short set add nothing.
    #[test]
    fn the_benchmark_lists_each_set_short_of_3x_with_the_truths_own_shrink() {
        let case = bench::case(&WorldConfig::embedded(), 24, false, 3);
        let sc = |index, shrink, truth_shrink| CaseScore {
            index,
            hidden: case.hidden.clone(),
            found: vec![],
            hit: true,
            param_error: vec![None; case.hidden.len()],
            shrink,
            analyse_s: 0.0,
            truth_shrink,
            look_alikes: vec![],
            dropped: vec![],
        };
        let mut md = String::new();
        short_shrinks_section(
            &mut md,
            &[
                (false, sc(24, 2.05, Some(2.53))),
                (false, sc(12, 2.76, None)),
                (false, sc(3, 3.0, None)),
                (true, sc(0, 1.0, None)),
                (false, sc(7, f64::NAN, None)),
            ],
        );
        let rows = numbered_rows(&md);
        let h = &case.hidden[0];
        assert_eq!(
            rows[0],
            format!(
                "| 24 | {} on {} | 2.05× | 2.53× |",
                h.effect.name(),
                h.joint.name()
            )
        );
        assert!(rows[1].starts_with("| 12 |") && rows[1].ends_with("| — (not measured) |"));
        // a shrink that is not a number is short of 3× too
        assert!(rows[2].starts_with("| 7 |"), "{md}");
        assert_eq!(rows.len(), 3, "{md}");
        let mut none = String::new();
        short_shrinks_section(&mut none, &[(false, sc(3, 3.5, None))]);
        assert!(none.is_empty());
    }

    /// A miss of the independent benchmark is listed with what was hidden, what was named and
    /// the hidden joint's true damping, which decides whether friction can be told from play.
    #[test]
    fn the_benchmark_lists_each_miss_with_the_hidden_joints_true_damping() {
        let case = bench::independent_case_at(15, false, 1);
        let friction = case
            .hidden
            .iter()
            .find(|h| h.effect == Effect::CoulombFriction)
            .expect("set 15 hides dry friction");
        let d = case
            .plants
            .iter()
            .find(|p| p.joint == friction.joint)
            .expect("plant of the hidden joint")
            .d;
        let miss = CaseScore {
            index: 15,
            hidden: case.hidden.clone(),
            found: vec![("backlash".into(), vec![friction.joint.name().into()])],
            hit: false,
            param_error: vec![None; case.hidden.len()],
            shrink: 1.0,
            analyse_s: 0.0,
            truth_shrink: None,
            look_alikes: vec![],
            dropped: vec![],
        };
        let right = CaseScore {
            index: 0,
            hit: true,
            ..miss.clone()
        };
        let mut md = String::new();
        misses_section(
            &mut md,
            bench::Source::Independent,
            &[(false, right), (false, miss)],
            1,
        );
        let rows = numbered_rows(&md);
        assert_eq!(rows.len(), 1, "only the miss is listed: {md}");
        let row = rows[0];
        assert!(row.starts_with("| 15 |"), "{row}");
        assert!(
            row.contains(&format!("coulomb_friction on {}", friction.joint.name())),
            "{row}"
        );
        assert!(row.contains(&format!("D {d:.2}")), "{row}");
        let j = friction.joint.name();
        // the set's second hidden effect (a gain) was named nowhere
        let gain = case
            .hidden
            .iter()
            .find(|h| h.effect == Effect::Gain)
            .expect("set 15 hides a gain too");
        assert!(
            row.ends_with(&format!(
                "| backlash on {j} | coulomb_friction on {j} named as backlash; gain on {} not found |",
                gain.joint.name()
            )),
            "{row}"
        );
        // and counted by kind under the table
        assert!(
            md.contains("| coulomb_friction named as backlash | 1 | 15 |")
                && md.contains("| gain not found | 1 | 15 |"),
            "{md}"
        );
        // a data set that came out as expected adds nothing
        let mut none = String::new();
        misses_section(&mut none, bench::Source::Simulator, &[], 1);
        assert!(none.is_empty());
    }

    /// The summary's counts: effects named on their joint, parameters within 20 % of those,
    /// shrinks of 3× or more, over data sets with effects only.
    #[test]
    fn the_benchmark_totals_count_named_effects_close_parameters_and_shrinks() {
        use nao_kick_sim::gap::synth::HiddenEffect;
        let h = |effect, joint| HiddenEffect {
            effect,
            joint,
            params: vec![],
        };
        let sc = |hidden: Vec<HiddenEffect>, found: Vec<(&str, &str)>, err, shrink, s| CaseScore {
            index: 0,
            param_error: err,
            found: found
                .into_iter()
                .map(|(e, j)| (e.to_string(), vec![j.to_string()]))
                .collect(),
            hit: false,
            hidden,
            shrink,
            analyse_s: s,
            truth_shrink: None,
            look_alikes: vec![],
            dropped: vec![],
        };
        let scores = vec![
            // two hidden, both named; one parameter 25 % off
            (
                false,
                sc(
                    vec![
                        h(Effect::Delay, Joint::LKneePitch),
                        h(Effect::Gain, Joint::LHipRoll),
                    ],
                    vec![("delay", "LKneePitch"), ("gain", "LHipRoll")],
                    vec![Some(0.05), Some(0.25)],
                    4.0,
                    10.0,
                ),
            ),
            // named on the wrong joint: not found, its parameter not counted
            (
                false,
                sc(
                    vec![h(Effect::Backlash, Joint::RAnklePitch)],
                    vec![("backlash", "RAnkleRoll")],
                    vec![Some(0.01)],
                    1.5,
                    30.0,
                ),
            ),
            // an effect-free set: its finding counts as one, its shrink nowhere
            (
                true,
                sc(
                    vec![],
                    vec![("sensor_offset", "LHipRoll")],
                    vec![],
                    1.0,
                    20.0,
                ),
            ),
            // dry friction named as play with the right band: a miss, and a look-alike
            (
                false,
                sc(
                    vec![h(Effect::CoulombFriction, Joint::LKneePitch)],
                    vec![("backlash", "LKneePitch")],
                    vec![None],
                    5.0,
                    20.0,
                ),
            ),
        ];
        let mut scores = scores;
        scores[0].1.hit = true;
        let t = totals(&scores);
        assert_eq!((t.exactly_right, t.with_effects), (1, 3));
        assert_eq!((t.free_with_finding, t.effect_free), (1, 1));
        assert_eq!(t.slowest_s, 30.0);
        assert_eq!((t.hidden, t.named), (4, 2));
        assert_eq!((t.with_param, t.within_20), (2, 1));
        assert_eq!(t.shrink_3x, 2);
        assert_eq!(t.median_shrink, 4.0);
        assert_eq!(t.median_s, 20.0);
        // no look-alike was marked: counting them changes nothing
        assert_eq!((t.stick_bands, t.load_sags), (0, 0));
        assert_eq!((t.right_but_look_alikes, t.free_with_other_finding), (1, 1));
        // marked (as the scorer marks them against the truth), each counts where it stands for
        // a miss; one marked on another joint than its miss counts for nothing
        scores[3].1.look_alikes = vec![(bench::LookAlike::StickBand, "LKneePitch".into())];
        scores[2].1.look_alikes = vec![(bench::LookAlike::LoadSag, "LHipRoll".into())];
        scores[1].1.look_alikes = vec![(bench::LookAlike::StickBand, "RAnkleRoll".into())];
        let t = totals(&scores);
        assert_eq!((t.stick_bands, t.load_sags), (1, 1));
        assert_eq!((t.right_but_look_alikes, t.free_with_other_finding), (2, 0));
        assert_eq!(
            (t.exactly_right, t.free_with_finding),
            (1, 1),
            "they stay misses"
        );
    }
}
