//! `nao-kick`: the command line of the NAO kick simulation and optimisation environment.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use nao_kick_sim::io::write_atomic;
use nao_kick_sim::scenarios::{roll_ball, run_stand, run_swing};
use nao_kick_sim::trace::Trace;
use nao_kick_sim::{World, WorldConfig};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod accuracy_cmd;
mod compare_cmd;
mod dmp_cmd;
mod gap_cmd;
mod kick_cmd;
mod motor_cmd;
mod optim_cmd;
mod optimize_cmd;
mod stats;

#[derive(Parser)]
#[command(
    name = "nao-kick",
    version,
    about = "NAO kick motions with DMPs: simulation, balance, black-box optimisation"
)]
struct Cli {
    /// World config (TOML); the embedded configs/world.toml when absent.
    #[arg(long, global = true)]
    world: Option<PathBuf>,
    /// Override the robot model of the world config: `legs` (arms and head merged) or `full`.
    #[arg(long, global = true)]
    robot: Option<String>,
    /// Model file (motor model + actuator effects + turf + calibrated servo gains, as `nao-kick
    /// gap` writes it): its actuator effects and turf replace the world config's, its servo gains
    /// go over the world's; `gap` tests it against data.
    #[arg(long, global = true)]
    model: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Hold the stand pose and write trace.csv and summary.json.
    Stand {
        /// Simulated seconds.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Output folder.
        #[arg(long, default_value = "runs/stand")]
        out: PathBuf,
        /// Switch the servos off (the robot should fall).
        #[arg(long)]
        no_servos: bool,
    },
    /// Roll the ball alone from in front of the robot and report where it rests.
    Ball {
        /// Launch speed, m/s (the ball starts rolling without slip).
        #[arg(long, default_value_t = 3.0)]
        speed: f64,
        /// Output folder for summary.json.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// DMP tools (imitation of a demonstration).
    #[command(subcommand)]
    Dmp(dmp_cmd::DmpCommand),
    /// Run kicks on the simulated robot (balanced or open loop) and report distance, ZMP and tilt per kick.
    Kick {
        /// Bézier kick file; the shipped configs/kicks/sim_forward.toml when absent.
        #[arg(long)]
        kick: Option<PathBuf>,
        /// Kicking leg.
        #[arg(long, default_value = "right")]
        leg: String,
        /// Kicks, each with the ball moved ±1 cm at random.
        #[arg(long, default_value_t = 1)]
        trials: usize,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Quasi-static open loop instead of the preview balancer.
        #[arg(long)]
        no_balance: bool,
        /// Run the DMP imitation of the (Bézier) kick instead of the kick itself.
        #[arg(long)]
        dmp: bool,
        /// Context: move the ball by X,Y mm (x forward, y towards the support foot's side for a
        /// right kick, mirrored for the left) and the DMP goal with it (DMP kicks only).
        #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
        ball_offset_mm: Option<String>,
        /// Context: kick speed as a fraction of the demonstrated one (scales the DMP goal
        /// velocity; DMP kicks only).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Output folder.
        #[arg(long, default_value = "runs/kick")]
        out: PathBuf,
    },
    /// Check the physics step: the same seeded kicks on the world and on a fine reference of it
    /// (small steps throughout), kick by kick; writes accuracy.csv and accuracy.json.
    Accuracy(accuracy_cmd::AccuracyArgs),
    /// Search the kick's DMP weights (CMA-ES or PI^BB on 2 cores) and check the best kick.
    Optimize {
        /// Job file (configs/jobs/*.toml); the shipped CMA-ES job when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run folder.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Continue the job in this run folder from its checkpoint.
        #[arg(long)]
        resume: Option<PathBuf>,
    },
    /// Write the DMP imitation of a Bézier kick as a DMP kick file.
    ImitateKick {
        /// Bézier kick file; the shipped configs/kicks/sim_forward.toml when absent.
        #[arg(long)]
        kick: Option<PathBuf>,
        /// Output kick file (TOML).
        #[arg(long)]
        out: PathBuf,
    },
    /// Motor model identification: delay experiment, PT2 fit, prediction errors.
    #[command(subcommand)]
    Motor(motor_cmd::MotorCommand),
    /// The gap workflow: where simulation and measured data disagree, the missing effect, the
    /// model with it (report.json, model.toml, report.md, SVGs).
    Gap(gap_cmd::GapArgs),
    /// The paper's evaluation: hand-crafted, imitated and learned kicks (Tables 3–4, Figs. 6–7).
    Compare {
        /// Experiment file (configs/experiments/*.toml); the shipped paper.toml when absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder (report.md, table3.csv, table4.csv, figures; learned kicks in jobs/).
        #[arg(long, default_value = "runs/compare")]
        out: PathBuf,
    },
    /// Normality statistics (Royston's H, Shapiro–Wilk) on a CSV file.
    #[command(subcommand)]
    Stats(StatsCommand),
    /// Plot the paper's Fig. 4 and Fig. 5 for the 2015 kick demonstration (SVG).
    PlotDmp {
        /// Demonstration CSV.
        #[arg(
            long,
            default_value = "../shared/reference/kicks/judy_kick_demo_2015.csv"
        )]
        demo: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "runs/plot-dmp")]
        out: PathBuf,
    },
    /// Run an optimiser on a BBOB test function (f1, f8, f10) over seeded runs.
    Bbob {
        /// sphere, rosenbrock or ellipsoid.
        #[arg(long)]
        function: String,
        /// Dimension.
        #[arg(long, default_value_t = 10)]
        dim: usize,
        /// Number of runs.
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Seed of the instances and runs.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Target f − f_opt.
        #[arg(long, default_value_t = 1e-8)]
        target: f64,
        /// cmaes, cmaes-cholesky (CMA-ES with the Cholesky factorisation) or pibb.
        #[arg(long, default_value = "cmaes")]
        optimizer: String,
        /// IPOP restarts allowed after a run stops short of the target (CMA-ES).
        #[arg(long, default_value_t = 0)]
        restarts: usize,
    },
    /// One optimisation run on a BBOB function through the runner, with checkpoints.
    BbobRun {
        /// sphere, rosenbrock or ellipsoid.
        #[arg(long)]
        function: String,
        /// Dimension.
        #[arg(long, default_value_t = 10)]
        dim: usize,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// cmaes or pibb.
        #[arg(long, default_value = "cmaes")]
        optimizer: String,
        /// Evaluation threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Extra cost per evaluation, ms (busy wait).
        #[arg(long, default_value_t = 0.0)]
        slow_ms: f64,
        /// Evaluation budget.
        #[arg(long, default_value_t = 100000)]
        max_evals: usize,
        /// Checkpoint file, written after every generation.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Continue from the checkpoint.
        #[arg(long)]
        resume: bool,
    },
    /// Time one CMA-ES ask+tell iteration, and the 2-thread speed-up on a slow objective.
    BenchOptim {
        /// Dimension.
        #[arg(long, default_value_t = 100)]
        dim: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Also measure 1 vs 2 threads on an objective costing this many ms.
        #[arg(long)]
        parallel_ms: Option<f64>,
    },
    /// Measure the simulation's speed on one core.
    Bench {
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Repetitions of each measurement (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
}

#[derive(Subcommand)]
enum StatsCommand {
    /// Royston's H test for multivariate normality (as R's MVN package), one JSON object.
    Royston {
        /// Numeric CSV with a header row; every column is a variable.
        #[arg(long)]
        csv: PathBuf,
        /// Significance level.
        #[arg(long, default_value_t = 0.05)]
        alpha: f64,
        /// Use Shapiro–Wilk for every variable (no Shapiro–Francia switch at kurtosis > 3).
        #[arg(long)]
        no_francia: bool,
    },
    /// Shapiro–Wilk W and p per column (AS R94), one JSON object.
    ShapiroWilk {
        /// Numeric CSV with a header row.
        #[arg(long)]
        csv: PathBuf,
    },
}

/// Reads a numeric CSV with a header: (column names, rows).
fn read_numeric_csv(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let names: Vec<String> = r
        .headers()
        .with_context(|| format!("{}: header", path.display()))?
        .iter()
        .map(str::to_string)
        .collect();
    let mut rows = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let line = i + 2;
        let rec = rec.with_context(|| format!("{}: line {line}", path.display()))?;
        let row = rec
            .iter()
            .enumerate()
            .map(|(j, v)| {
                v.trim().parse::<f64>().map_err(|_| {
                    anyhow::anyhow!(
                        "{}: line {line}, column `{}`: `{v}` is not a number",
                        path.display(),
                        names.get(j).map_or("?", |s| s.as_str())
                    )
                })
            })
            .collect::<Result<Vec<f64>>>()?;
        rows.push(row);
    }
    if rows.is_empty() {
        bail!("{}: no data rows", path.display());
    }
    Ok((names, rows))
}

fn run_stats(cmd: StatsCommand) -> Result<()> {
    match cmd {
        StatsCommand::Royston {
            csv,
            alpha,
            no_francia,
        } => {
            if !(alpha > 0.0 && alpha < 1.0) {
                bail!("--alpha must be in (0, 1), got {alpha}");
            }
            let (names, rows) = read_numeric_csv(&csv)?;
            let r = stats::royston(&rows, alpha, !no_francia)
                .with_context(|| format!("{}", csv.display()))?;
            let w: serde_json::Map<String, serde_json::Value> = names
                .iter()
                .zip(&r.w)
                .map(|(n, (w, sf))| {
                    (
                        n.clone(),
                        serde_json::json!({"W": w, "shapiro_francia": sf}),
                    )
                })
                .collect();
            println!(
                "{}",
                serde_json::json!({"H": r.h, "e": r.e, "p": r.p, "normal": r.normal, "alpha": alpha, "n": rows.len(), "variables": w})
            );
        }
        StatsCommand::ShapiroWilk { csv } => {
            let (names, rows) = read_numeric_csv(&csv)?;
            let mut out = serde_json::Map::new();
            for (j, n) in names.iter().enumerate() {
                let col: Vec<f64> = rows.iter().map(|r| r[j]).collect();
                let (w, p) = stats::shapiro_wilk(&col)
                    .with_context(|| format!("{}: column `{n}`", csv.display()))?;
                out.insert(n.clone(), serde_json::json!({"W": w, "p": p}));
            }
            println!("{}", serde_json::Value::Object(out));
        }
    }
    Ok(())
}

fn load_world_config(path: &Option<PathBuf>) -> Result<WorldConfig> {
    Ok(match path {
        Some(p) => WorldConfig::from_file(p)?,
        None => WorldConfig::embedded(),
    })
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)? + "\n";
    write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// The median (the mean of the middle two for an even count); NaN for no values.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let mut cfg = load_world_config(&cli.world)?;
    let model_file = match &cli.model {
        Some(p) => Some(nao_kick_sim::gap::model::ModelFile::load(p)?),
        None => None,
    };
    if let Some(m) = &model_file {
        cfg = m.apply_to_world(&cfg);
    }
    match cli.robot.as_deref() {
        None => {}
        Some("legs") => cfg.robot.model = nao_kick_sim::config::ModelKind::Legs,
        Some("full") => cfg.robot.model = nao_kick_sim::config::ModelKind::Full,
        Some(other) => bail!("--robot must be `legs` or `full`, got `{other}`"),
    }
    match cli.command {
        Command::Stand {
            seconds,
            out,
            no_servos,
        } => {
            if !(seconds.is_finite() && seconds > 0.0) {
                bail!("--seconds must be a positive number, got {seconds}");
            }
            let mut world = World::new(&cfg)?;
            world.set_servos_enabled(!no_servos);
            let mut trace = Trace::new();
            let s = run_stand(&mut world, seconds, Some(&mut trace), false)?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            write_atomic(
                &out.join("world.toml"),
                toml_of(&cfg.portable())?.as_bytes(),
            )?;
            write_atomic(&out.join("trace.csv"), trace.as_str().as_bytes())?;
            let mut summary = serde_json::to_value(&s)?;
            summary["servos"] = json!(!no_servos);
            summary["model"] = json!(cfg.robot.model);
            write_json(&out.join("summary.json"), &summary)?;
            println!(
                "stand {:.1} s: fell={} max tilt {:.2}° foot slip {:.2} mm, {:.1}× real time -> {}",
                s.sim_seconds,
                s.fell,
                s.max_torso_tilt_deg,
                s.max_foot_slip_m * 1e3,
                s.real_time_factor,
                out.display()
            );
            if let Some(r) = &s.fall_reason {
                println!("fall at {:.2} s: {r}", s.fall_time_s.unwrap_or(0.0));
            }
        }
        Command::Ball { speed, out } => {
            if !(speed.is_finite() && speed > 0.0 && speed < 20.0) {
                bail!("--speed must be in (0, 20) m/s, got {speed}");
            }
            let mut world = World::new(&cfg)?;
            let s = roll_ball(&mut world, speed, 30.0)?;
            println!(
                "ball at {:.2} m/s rests after {:.3} m in {:.2} s{}",
                speed,
                s.rest_distance_m,
                s.rest_time_s,
                if s.came_to_rest {
                    ""
                } else {
                    " (still rolling at the time limit)"
                }
            );
            if let Some(out) = out {
                write_json(&out.join("summary.json"), &serde_json::to_value(&s)?)?;
            }
        }
        Command::Dmp(cmd) => dmp_cmd::run(cmd)?,
        Command::Kick {
            kick,
            leg,
            trials,
            seed,
            no_balance,
            dmp,
            ball_offset_mm,
            speed,
            out,
        } => kick_cmd::run(
            kick_cmd::KickArgs {
                context: kick_cmd::parse_context(ball_offset_mm.as_deref(), speed)?,
                kick,
                leg,
                trials,
                seed,
                no_balance,
                dmp,
                out,
                motors: model_file.as_ref().map(|m| m.motor_params()),
            },
            &cfg,
        )?,
        Command::Accuracy(a) => accuracy_cmd::run(a, &cfg)?,
        Command::Optimize {
            config,
            out,
            resume,
        } => optimize_cmd::run(config, out, resume)?,
        Command::ImitateKick { kick, out } => {
            let text = match &kick {
                Some(p) => std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?,
                None => kick_cmd::DEFAULT_SIM_KICK.to_string(),
            };
            let name = kick.as_ref().map_or(
                "<embedded configs/kicks/sim_forward.toml>".to_string(),
                |p| p.display().to_string(),
            );
            let bez = nao_kick_sim::motion::bezier::BezierKick::from_toml_str(&text, &name)?;
            let k = nao_kick_sim::motion::dmp_kick::DmpKick::imitate(
                &bez,
                &kick_cmd::kick_dmp_settings(),
            )?;
            write_atomic(&out, k.to_toml()?.as_bytes())?;
            println!(
                "DMP imitation of {} ({} weights per dimension) -> {}",
                bez.spec.name,
                k.file.dmp.settings.n_weights,
                out.display()
            );
        }
        Command::Motor(cmd) => motor_cmd::run(cmd, &cfg)?,
        Command::Gap(a) => gap_cmd::run(a, &cfg, cli.model.as_deref())?,
        Command::Stats(cmd) => run_stats(cmd)?,
        Command::Compare { config, out } => compare_cmd::run(config.as_deref(), &out)?,
        Command::Bbob {
            function,
            dim,
            runs,
            seed,
            target,
            optimizer,
            restarts,
        } => {
            let v = optim_cmd::bbob(&function, dim, runs, seed, target, &optimizer, restarts)?;
            println!("{}", serde_json::to_string(&v)?);
        }
        Command::BbobRun {
            function,
            dim,
            seed,
            optimizer,
            threads,
            slow_ms,
            max_evals,
            checkpoint,
            resume,
        } => {
            let v = optim_cmd::bbob_run(optim_cmd::BbobRun {
                function: &function,
                dim,
                seed,
                optimizer: &optimizer,
                threads,
                slow_ms,
                max_evals,
                checkpoint: checkpoint.as_deref(),
                resume,
            })?;
            println!("{}", serde_json::to_string(&v)?);
        }
        Command::BenchOptim {
            dim,
            json: as_json,
            parallel_ms,
        } => {
            let mut v = optim_cmd::bench_optim(dim)?;
            if let Some(ms) = parallel_ms {
                v["parallel"] = optim_cmd::bench_parallel(ms, 20)?;
            }
            if as_json {
                println!("{}", serde_json::to_string(&v)?);
            } else {
                println!(
                    "CMA-ES ask+tell, n = {dim}, λ = {}: {:.1} µs per iteration ({:.1} µs with 5× the eigendecomposition gap, {:.1} µs with the Cholesky factorisation)",
                    v["lambda"],
                    v["ask_tell_us"].as_f64().unwrap_or(0.0),
                    v["ask_tell_us_gap5"].as_f64().unwrap_or(0.0),
                    v["ask_tell_us_cholesky"].as_f64().unwrap_or(0.0)
                );
                if let Some(p) = v.get("parallel") {
                    println!("slow objective ({} ms): 1 thread {:.2} s, 2 threads {:.2} s, speed-up {:.2}×, identical results: {}",
                        p["slow_ms"], p["seconds_1thread"].as_f64().unwrap_or(0.0), p["seconds_2threads"].as_f64().unwrap_or(0.0),
                        p["speedup"].as_f64().unwrap_or(0.0), p["identical"]);
                }
            }
        }
        Command::PlotDmp { demo, out } => dmp_cmd::plot_dmp(&demo, &out)?,
        Command::Bench {
            json: as_json,
            repeats,
        } => bench(&cfg, as_json, repeats.max(1))?,
    }
    Ok(())
}

fn toml_of(cfg: &WorldConfig) -> Result<String> {
    Ok(toml::to_string_pretty(cfg)?)
}

fn bench(cfg: &WorldConfig, as_json: bool, repeats: usize) -> Result<()> {
    let mut world = World::new(cfg)?;
    let steps_per_s = 1.0 / cfg.physics.dt_s;
    let mut stand = Vec::new();
    for _ in 0..repeats {
        world.reset(0);
        let s = run_stand(&mut world, 10.0, None, false)?;
        stand.push(s.real_time_factor);
    }
    let mut swing = Vec::new();
    let mut swing_steps = Vec::new();
    for _ in 0..repeats {
        world.reset(0);
        let (sim, wall, _) = run_swing(&mut world, 3.0)?;
        swing.push(sim / wall);
        // physics steps actually taken (the strike's finer steps included)
        swing_steps.push(world.physics_steps() as f64 / wall);
    }
    let mut resets = Vec::new();
    for _ in 0..repeats {
        let n = 200;
        let t0 = Instant::now();
        for i in 0..n {
            world.reset(i);
        }
        resets.push(t0.elapsed().as_secs_f64() / n as f64 * 1e6);
    }
    let t0 = Instant::now();
    let _fresh = World::new(cfg)?;
    let build_ms = t0.elapsed().as_secs_f64() * 1e3;
    // whole kick evaluations (the imitated kick, ball to rest) on 1 and 2 threads
    // (the batch evaluator: one env per thread, built before the clock starts)
    let kick_rate = |threads: usize| -> Result<(f64, f64)> {
        // the kick episodes run on this bench's world (robot model, step, effects)
        let env_cfg = nao_kick_env::KickEnvConfig {
            world: cfg.clone(),
            ..Default::default()
        };
        let batch = nao_kick_env::BatchEvaluator::new(env_cfg, threads)?;
        let xs = vec![vec![0.0; batch.action_dim()]; 24];
        let t0 = Instant::now();
        let r = batch.evaluate(&xs, 1)?;
        let wall = t0.elapsed().as_secs_f64();
        if r.iter().any(|v| !v.reward.is_finite()) {
            bail!("a benchmark kick failed");
        }
        let steps: u64 = r.iter().map(|v| v.info.physics_steps).sum();
        Ok((xs.len() as f64 / wall, steps as f64 / xs.len() as f64))
    };
    let mut one = Vec::new();
    let mut two = Vec::new();
    let mut kick_steps = 0.0;
    for _ in 0..repeats {
        let (r1, s1) = kick_rate(1)?;
        one.push(r1);
        kick_steps = s1;
        two.push(kick_rate(2)?.0);
    }
    let (k1, k2) = (median(one), median(two));
    let (stand_rtf, swing_rtf, reset_us) = (median(stand), median(swing), median(resets));
    let out = json!({
        "model": cfg.robot.model,
        "dt_s": cfg.physics.dt_s,
        "substeps": cfg.physics.substeps,
        "stand_rtf": stand_rtf,
        "stand_steps_per_s": stand_rtf * steps_per_s,
        "swing_rtf": swing_rtf,
        "swing_steps_per_s": median(swing_steps),
        "reset_us": reset_us,
        "build_world_ms": build_ms,
        "kick_evals_per_s_1thread": k1,
        "kick_evals_per_s_2threads": k2,
        "kick_physics_steps": kick_steps,
        "kick_steps_per_s_1thread": k1 * kick_steps,
        "repeats": repeats,
        "threads": 1,
    });
    if as_json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "model {:?}, dt {} s, {} substep(s), one core, median of {repeats}",
            cfg.robot.model, cfg.physics.dt_s, cfg.physics.substeps
        );
        println!(
            "  stand (10 s):            {:7.1}× real time  ({:.0} steps/s)",
            stand_rtf,
            stand_rtf * steps_per_s
        );
        println!(
            "  leg swing near ball (3 s): {:5.1}× real time  ({:.0} steps/s)",
            swing_rtf,
            swing_rtf * steps_per_s
        );
        println!("  reset from snapshot:     {:7.1} µs", reset_us);
        println!("  build world from config: {:7.1} ms", build_ms);
        println!(
            "  kick evaluations:        {:7.1}/s on 1 thread, {:.1}/s on 2 threads",
            k1, k2
        );
    }
    Ok(())
}
