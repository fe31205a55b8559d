//! `nao-kick motor delay|fit|evaluate`.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use nao_kick_sim::io::write_atomic;
use nao_kick_sim::motor::identify::{
    fit_joint_and_delay, leg_motors, measure_delays, perturbed_robot, prediction_errors,
    simulate_delay_experiment, simulate_step_responses, simulate_walking, DelayStats,
    PredictionError,
};
use nao_kick_sim::motor::model::{MotorFile, MotorParams};
use nao_kick_sim::motor::Recording;
use nao_kick_sim::{Joint, WorldConfig};
use plotters::prelude::*;
use serde_json::json;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Motor tools.
#[derive(Subcommand)]
pub enum MotorCommand {
    /// Delay experiment (Fig. 1): time from a step command to the first changed reading.
    Delay(Source),
    /// Fit (T, D, V_max) per joint to step responses (eq. 2).
    Fit(Source),
    /// Prediction errors (Table 1) and transfer to other robots (Table 2).
    Evaluate(EvalArgs),
}

/// Where the data come from.
#[derive(Args)]
pub struct Source {
    /// Recorded data (trial,time_s,joint,command_rad,measured_rad).
    #[arg(long, conflicts_with = "simulate")]
    data: Option<PathBuf>,
    /// Record the data on the simulated robot instead.
    #[arg(long)]
    simulate: bool,
    /// Trials per motor (delay experiment).
    #[arg(long, default_value_t = 100)]
    trials: usize,
    /// Seed of the simulated experiment.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// Options of `motor evaluate`.
#[derive(Args)]
pub struct EvalArgs {
    /// Recorded data of a motion (not steps).
    #[arg(long, conflicts_with = "simulate")]
    data: Option<PathBuf>,
    /// Parameters (params.json from `motor fit`, or a motors TOML) for --data.
    #[arg(long)]
    params: Option<PathBuf>,
    /// Run the whole evaluation on simulated robots (fit on one, evaluate on it and 5 others).
    #[arg(long)]
    simulate: bool,
    /// Spread of the other robots' servo gains (±fraction).
    #[arg(long, default_value_t = 0.2)]
    spread: f64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// Runs a motor subcommand.
pub fn run(cmd: MotorCommand, cfg: &WorldConfig) -> Result<()> {
    match cmd {
        MotorCommand::Delay(s) => delay(s, cfg),
        MotorCommand::Fit(s) => fit(s, cfg),
        MotorCommand::Evaluate(a) => evaluate(a, cfg),
    }
}

fn source_data(s: &Source, simulate: impl FnOnce() -> Result<Recording>) -> Result<Recording> {
    match (&s.data, s.simulate) {
        (Some(p), _) => Ok(Recording::read(p)?),
        (None, true) => simulate(),
        (None, false) => bail!("give --data FILE or --simulate"),
    }
}

fn delay(s: Source, cfg: &WorldConfig) -> Result<()> {
    if s.trials == 0 {
        bail!("--trials must be ≥ 1");
    }
    let rec = source_data(&s, || {
        Ok(simulate_delay_experiment(
            cfg,
            &leg_motors(),
            s.trials,
            s.seed,
        )?)
    })?;
    let delays = measure_delays(&rec);
    if delays.is_empty() {
        bail!("no step commands found in the data");
    }
    std::fs::create_dir_all(&s.out)?;
    if s.simulate {
        write_atomic(&s.out.join("data.csv"), rec.to_csv().as_bytes())?;
    }
    let mut js = serde_json::Map::new();
    let mut csv = String::from("joint,steps,mode_s,mean_s,not_seen\n");
    let mut md = String::from(
        "| joint | steps | mode (ms) | mean (ms) | never seen |\n|---|---|---|---|---|\n",
    );
    for (j, d) in &delays {
        js.insert(j.name().into(), json!({"mode_s": d.mode_s, "mean_s": d.mean_s, "steps": d.samples_s.len(), "not_seen": d.not_seen}));
        let _ = writeln!(
            csv,
            "{},{},{},{},{}",
            j.name(),
            d.samples_s.len(),
            d.mode_s,
            d.mean_s,
            d.not_seen
        );
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} | {:.1} | {} |",
            j.name(),
            d.samples_s.len(),
            d.mode_s * 1e3,
            d.mean_s * 1e3,
            d.not_seen
        );
    }
    write_atomic(
        &s.out.join("delays.json"),
        (serde_json::to_string_pretty(&js)? + "\n").as_bytes(),
    )?;
    write_atomic(&s.out.join("delays.csv"), csv.as_bytes())?;
    write_atomic(&s.out.join("delays.md"), md.as_bytes())?;
    histograms(&s.out.join("delay_histograms.svg"), &delays)?;
    print!("{md}");
    Ok(())
}

fn histograms(path: &Path, delays: &BTreeMap<Joint, DelayStats>) -> Result<()> {
    let mut svg = String::new();
    {
        let cols = 4;
        let rows = delays.len().div_ceil(cols);
        let root = SVGBackend::with_string(&mut svg, (1200, 260 * rows as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((rows, cols));
        for ((j, d), area) in delays.iter().zip(panels.iter()) {
            let mut counts: BTreeMap<i64, u32> = BTreeMap::new();
            for s in &d.samples_s {
                *counts.entry((s * 1e3).round() as i64).or_default() += 1;
            }
            let ymax = counts.values().copied().max().unwrap_or(1) + 1;
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("{} (mode {:.0} ms)", j.name(), d.mode_s * 1e3),
                    ("sans-serif", 16),
                )
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(35)
                .build_cartesian_2d(0i64..80i64, 0u32..ymax)?;
            chart
                .configure_mesh()
                .x_desc("delay [ms]")
                .y_desc("steps")
                .disable_x_mesh()
                .draw()?;
            chart.draw_series(
                counts
                    .iter()
                    .map(|(ms, c)| Rectangle::new([(*ms - 4, 0), (*ms + 4, *c)], BLUE.filled())),
            )?;
        }
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}

fn write_params(out: &Path, params: &BTreeMap<Joint, MotorParams>, source: &str) -> Result<()> {
    let mut js = serde_json::Map::new();
    for (j, p) in params {
        js.insert(j.name().into(), json!({"T_s": p.t_s, "D": p.d, "K": p.k, "v_max_rad_s": p.v_max_rad_s, "delay_s": p.delay_s}));
    }
    write_atomic(
        &out.join("params.json"),
        (serde_json::to_string_pretty(&js)? + "\n").as_bytes(),
    )?;
    write_atomic(
        &out.join("motors.toml"),
        MotorFile::to_toml(source, params).as_bytes(),
    )?;
    Ok(())
}

fn fit_all(rec: &Recording, seed: u64) -> Result<(BTreeMap<Joint, MotorParams>, String)> {
    let delays = measure_delays(rec);
    let mut params = BTreeMap::new();
    let mut md = String::from("| joint | steps | delay (ms) | T (ms) | D | V_max (rad/s) | J |\n|---|---|---|---|---|---|---|\n");
    for j in rec.joints() {
        // candidates around the delay histogram's mode, in 10 ms steps; the fit picks the best J
        let mode = delays.get(&j).map_or(0.03, |d| d.mode_s);
        let candidates: Vec<f64> = (-2..=2)
            .map(|k| mode + 0.01 * k as f64)
            .filter(|d| *d >= 0.0)
            .collect();
        let f = fit_joint_and_delay(rec, j, &candidates, seed)?;
        let delay = f.params.delay_s;
        let p = f.params;
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} | {:.2} | {:.3} | {:.2} | {:.3e} |",
            j.name(),
            f.steps,
            delay * 1e3,
            p.t_s * 1e3,
            p.d,
            p.v_max_rad_s,
            f.cost
        );
        params.insert(j, p);
    }
    Ok((params, md))
}

fn fit(s: Source, cfg: &WorldConfig) -> Result<()> {
    let rec = source_data(&s, || {
        Ok(simulate_step_responses(
            cfg,
            &leg_motors(),
            &[0.05, 0.1, 0.2, 0.4],
        )?)
    })?;
    let (params, md) = fit_all(&rec, s.seed)?;
    std::fs::create_dir_all(&s.out)?;
    if s.simulate {
        write_atomic(&s.out.join("data.csv"), rec.to_csv().as_bytes())?;
    }
    let source = match &s.data {
        Some(p) => format!("nao-kick motor fit --data {}", p.display()),
        None => "nao-kick motor fit --simulate (hung-up simulated robot)".into(),
    };
    write_params(&s.out, &params, &source)?;
    write_atomic(&s.out.join("fit.md"), md.as_bytes())?;
    print!("{md}");
    Ok(())
}

fn load_params(path: &Path) -> Result<BTreeMap<Joint, MotorParams>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    if path.extension().is_some_and(|e| e == "toml") {
        return Ok(MotorFile::parse(&text, &path.display().to_string())?);
    }
    let v: BTreeMap<String, MotorParams> = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a params.json", path.display()))?;
    v.into_iter()
        .map(|(k, p)| {
            Ok((
                Joint::from_name(&k)
                    .ok_or_else(|| anyhow::anyhow!("{}: unknown joint `{k}`", path.display()))?,
                p,
            ))
        })
        .collect()
}

fn table1(errors: &BTreeMap<Joint, PredictionError>) -> (String, String) {
    let mut md = String::from("| joint | model: mean abs error (°) | variance (°²) | last measured (°) | command reached (°) |\n|---|---|---|---|---|\n");
    let mut csv = String::from("joint,model_mean_deg,model_var_deg2,last_measured_mean_deg,command_reached_mean_deg,samples\n");
    for (j, e) in errors {
        let _ = writeln!(
            md,
            "| {} | {:.3} | {:.4} | {:.3} | {:.3} |",
            j.name(),
            e.model_mean_deg,
            e.model_var_deg2,
            e.last_measured_mean_deg,
            e.command_reached_mean_deg
        );
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{}",
            j.name(),
            e.model_mean_deg,
            e.model_var_deg2,
            e.last_measured_mean_deg,
            e.command_reached_mean_deg,
            e.samples
        );
    }
    let avg = errors.values().map(|e| e.model_mean_deg).sum::<f64>() / errors.len().max(1) as f64;
    let _ = writeln!(md, "| **average** | {avg:.3} | | | |");
    (md, csv)
}

fn evaluate(a: EvalArgs, cfg: &WorldConfig) -> Result<()> {
    std::fs::create_dir_all(&a.out)?;
    if let Some(data) = &a.data {
        let p = a
            .params
            .as_ref()
            .ok_or_else(|| anyhow::anyhow!("--data needs --params FILE"))?;
        let params = load_params(p)?;
        let rec = Recording::read(data)?;
        let (md, csv) = table1(&prediction_errors(&rec, &params, 3));
        write_atomic(&a.out.join("table1.md"), md.as_bytes())?;
        write_atomic(&a.out.join("table1.csv"), csv.as_bytes())?;
        print!("{md}");
        return Ok(());
    }
    if !a.simulate {
        bail!("give --data FILE --params FILE, or --simulate");
    }
    eprintln!("fitting robot 0 on step responses …");
    let steps = simulate_step_responses(cfg, &leg_motors(), &[0.05, 0.1, 0.2, 0.4])?;
    let (params, fit_md) = fit_all(&steps, a.seed)?;
    write_params(
        &a.out,
        &params,
        "nao-kick motor evaluate --simulate: robot 0",
    )?;
    write_atomic(&a.out.join("fit.md"), fit_md.as_bytes())?;
    eprintln!("Table 1: 5 s walking-like motion on robot 0 …");
    let walk = simulate_walking(cfg, 5.0, a.seed)?;
    write_atomic(&a.out.join("walk_robot0.csv"), walk.to_csv().as_bytes())?;
    let (md1, csv1) = table1(&prediction_errors(&walk, &params, 3));
    write_atomic(&a.out.join("table1.md"), md1.as_bytes())?;
    write_atomic(&a.out.join("table1.csv"), csv1.as_bytes())?;
    eprintln!("Table 2: robot 0's parameters on 5 other robots …");
    let mut md2 = String::from(
        "| robot | servo gains | average error (°) | worst joint (°) |\n|---|---|---|---|\n",
    );
    let mut csv2 = String::from("robot,average_error_deg,worst_joint,worst_error_deg\n");
    for r in 0..=5u64 {
        let (robot_cfg, note) = if r == 0 {
            (cfg.clone(), "as fitted".to_string())
        } else {
            (
                perturbed_robot(cfg, a.spread, a.seed * 100 + r),
                format!("kp, kd × U(1 ± {})", a.spread),
            )
        };
        let walk = simulate_walking(&robot_cfg, 5.0, a.seed)?;
        let e = prediction_errors(&walk, &params, 3);
        let avg = e.values().map(|x| x.model_mean_deg).sum::<f64>() / e.len() as f64;
        let (wj, we) =
            e.iter()
                .map(|(j, x)| (*j, x.model_mean_deg))
                .fold(
                    (Joint::LKneePitch, 0.0),
                    |b, x| if x.1 > b.1 { x } else { b },
                );
        let _ = writeln!(md2, "| {r} | {note} | {avg:.3} | {} {we:.3} |", wj.name());
        let _ = writeln!(csv2, "{r},{avg},{},{we}", wj.name());
    }
    write_atomic(&a.out.join("table2.md"), md2.as_bytes())?;
    write_atomic(&a.out.join("table2.csv"), csv2.as_bytes())?;
    println!("Fitted parameters (robot 0):\n\n{fit_md}\nTable 1 (30 ms ahead, walking-like motion):\n\n{md1}\nTable 2:\n\n{md2}");
    Ok(())
}
