//! `nao-kick optimize --config JOB.toml --out DIR [--resume DIR]`: search the kick's DMP weights.

use crate::optim_cmd::ProgressObserver;
use anyhow::{bail, Context, Result};
use nao_kick_env::{KickContext, KickEnv, KickEnvConfig};
use nao_kick_optim::cmaes::{CmaEs, CmaOptions};
use nao_kick_optim::eval::Evaluator;
use nao_kick_optim::pibb::{CovarianceUpdate, Pibb, PibbOptions};
use nao_kick_optim::runner::{self, AskTell, Checkpoint, CsvLog, GenerationRecord, RunLimits};
use nao_kick_sim::io::write_atomic;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A job file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    /// `cmaes` or `pibb`.
    pub optimizer: String,
    /// Run seed.
    pub seed: u64,
    /// Evaluation threads.
    pub threads: usize,
    /// Generations.
    pub generations: usize,
    /// Initial step size / exploration, action units.
    pub sigma0: f64,
    /// Population (PI^BB; CMA-ES default when absent).
    #[serde(default)]
    pub population: Option<usize>,
    /// Ball placement noise during the search, m.
    #[serde(default)]
    pub ball_noise_m: f64,
    /// Motor spread during the search: leg servo kp/kd × U(1 ± spread).
    #[serde(default)]
    pub motor_spread: f64,
    /// Turf spread during the search: rolling resistance × U(1 ± spread).
    #[serde(default)]
    pub turf_spread: f64,
    /// Contexts: each evaluation kicks once in each and scores the mean reward (the nominal
    /// context alone when empty).
    #[serde(default, rename = "context")]
    pub contexts: Vec<KickContext>,
    /// Trials of the final check.
    pub check_trials: usize,
    /// Ball placement noise of the check, m.
    pub check_ball_noise_m: f64,
}

/// The shipped CMA-ES job, used when no `--config` is given.
pub const DEFAULT_JOB: &str = include_str!("../configs/jobs/cmaes_kick.toml");

impl Job {
    fn load(path: &Path) -> Result<Job> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    fn parse(text: &str, name: &str) -> Result<Job> {
        let job: Job = toml::from_str(text).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let bad = |field: &str, why: String| anyhow::anyhow!("{name}: field `{field}`: {why}");
        if job.optimizer != "cmaes" && job.optimizer != "pibb" {
            return Err(bad(
                "optimizer",
                format!("must be cmaes or pibb, got `{}`", job.optimizer),
            ));
        }
        if job.threads == 0 {
            return Err(bad("threads", "must be ≥ 1".into()));
        }
        if job.generations == 0 {
            return Err(bad("generations", "must be ≥ 1".into()));
        }
        if !(job.sigma0.is_finite() && job.sigma0 > 0.0) {
            return Err(bad(
                "sigma0",
                format!("must be positive, got {}", job.sigma0),
            ));
        }
        if !(job.ball_noise_m >= 0.0 && job.check_ball_noise_m >= 0.0) {
            return Err(bad("ball_noise_m", "must be ≥ 0".into()));
        }
        if job.check_trials == 0 {
            return Err(bad("check_trials", "must be ≥ 1".into()));
        }
        for (f, v) in [
            ("motor_spread", job.motor_spread),
            ("turf_spread", job.turf_spread),
        ] {
            if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                return Err(bad(f, format!("must be in [0, 1), got {v}")));
            }
        }
        for (i, c) in job.contexts.iter().enumerate() {
            c.validate()
                .map_err(|e| bad(&format!("context[{i}]"), e.to_string()))?;
        }
        Ok(job)
    }
}

/// What an evaluation runs in: the env's randomisation and the contexts it averages over.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSettings {
    /// Ball placement noise, m.
    pub ball_noise_m: f64,
    /// Motor spread.
    pub motor_spread: f64,
    /// Turf spread.
    pub turf_spread: f64,
    /// Contexts (mean reward over them); empty = nominal.
    pub contexts: Vec<KickContext>,
}

impl EvalSettings {
    fn env_config(&self) -> KickEnvConfig {
        KickEnvConfig {
            ball_noise_m: self.ball_noise_m,
            motor_spread: self.motor_spread,
            turf_spread: self.turf_spread,
            ..Default::default()
        }
    }
    /// Nominal context, the given ball noise, no other randomisation.
    pub fn noise(ball_noise_m: f64) -> Self {
        EvalSettings {
            ball_noise_m,
            motor_spread: 0.0,
            turf_spread: 0.0,
            contexts: Vec::new(),
        }
    }
}

thread_local! {
    /// One env per evaluation thread (by settings), built once: `reset` restores the world's
    /// snapshot, which gives the same episode as a fresh env (tested).
    static ENV: std::cell::RefCell<Option<([u64; 3], KickEnv)>> = const { std::cell::RefCell::new(None) };
}

/// Kicks run by `episode` and how many of them fell (for the progress bar's fall rate).
static EPISODES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
static FALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// The job's progress bar: generation, evaluations, best distance, this generation's fall rate,
/// ETA.
struct KickProgress {
    bar: ProgressObserver,
    seen: (usize, usize),
}

impl KickProgress {
    fn new(total: u64) -> Self {
        let seen = (
            EPISODES.load(std::sync::atomic::Ordering::Relaxed),
            FALLS.load(std::sync::atomic::Ordering::Relaxed),
        );
        KickProgress {
            bar: ProgressObserver::new(total),
            seen,
        }
    }
}

impl nao_kick_optim::runner::Observer for KickProgress {
    fn on_generation(&mut self, r: &GenerationRecord, _values: &[f64]) {
        let (e, f) = (
            EPISODES.load(std::sync::atomic::Ordering::Relaxed),
            FALLS.load(std::sync::atomic::Ordering::Relaxed),
        );
        let (de, df) = (e - self.seen.0, f - self.seen.1);
        self.seen = (e, f);
        self.bar.show(
            r.evaluations as u64,
            format!(
                "gen {}  best reward {:.3} (≈ distance, m)  falls {:.0} %",
                r.generation,
                -r.best_so_far,
                if de > 0 {
                    100.0 * df as f64 / de as f64
                } else {
                    0.0
                }
            ),
        );
    }
}

/// Mean reward of `x` over the settings' contexts in this thread's env, each reset with `seed`,
/// and the step result of the last context.
pub fn episode(x: &[f64], seed: u64, st: &EvalSettings) -> (f64, nao_kick_env::StepResult) {
    let key = [
        st.ball_noise_m.to_bits(),
        st.motor_spread.to_bits(),
        st.turf_spread.to_bits(),
    ];
    ENV.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.as_ref().is_none_or(|(k, _)| *k != key) {
            let env = KickEnv::new(st.env_config())
                .expect("the env settings were checked before the run");
            *slot = Some((key, env));
        }
        let env = &mut slot.as_mut().expect("set above").1;
        let contexts = if st.contexts.is_empty() {
            vec![KickContext::default()]
        } else {
            st.contexts.clone()
        };
        let mut sum = 0.0;
        let mut last = None;
        for c in &contexts {
            env.reset_with(seed, *c)
                .expect("contexts were checked before the run");
            let r = env
                .step(x)
                .expect("actions from the optimiser have the right length and are finite");
            EPISODES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if r.info.outcome.as_ref().is_none_or(|o| o.fell.is_some()) {
                FALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            sum += r.reward;
            last = Some(r);
        }
        (
            sum / contexts.len() as f64,
            last.expect("at least one context"),
        )
    })
}

/// Runs (or resumes) a job.
pub fn run_job(config: Option<&Path>, out: &Path, resume: bool) -> Result<()> {
    let job_path = if resume {
        Some(out.join("job.toml"))
    } else {
        config.map(Path::to_path_buf)
    };
    let job = match &job_path {
        Some(p) => Job::load(p)?,
        None => Job::parse(DEFAULT_JOB, "<embedded configs/jobs/cmaes_kick.toml>")?,
    };
    let job_name = job_path
        .as_ref()
        .map_or("<embedded configs/jobs/cmaes_kick.toml>".to_string(), |p| {
            p.display().to_string()
        });
    let settings = EvalSettings {
        ball_noise_m: job.ball_noise_m,
        motor_spread: job.motor_spread,
        turf_spread: job.turf_spread,
        contexts: job.contexts.clone(),
    };
    let env0 = KickEnv::new(settings.env_config())?;
    let d = env0.action_dim();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if !resume {
        write_atomic(
            &out.join("job.toml"),
            toml::to_string_pretty(&job)?.as_bytes(),
        )?;
    }
    let t0 = Instant::now();
    let eval = Evaluator::new(job.threads, job.seed)?;
    let st = settings.clone();
    let objective = move |x: &[f64], seed: u64| -episode(x, seed, &st).0;
    let limits = RunLimits {
        max_generations: job.generations,
        max_evaluations: usize::MAX,
        target: None,
    };
    let ck = out.join("checkpoint.json");
    #[allow(clippy::too_many_arguments)] // a local helper, called twice
    fn go<O: AskTell>(
        opt: &mut O,
        history: &mut Vec<GenerationRecord>,
        eval: &Evaluator,
        f: &(dyn Fn(&[f64], u64) -> f64 + Sync),
        limits: RunLimits,
        out: &Path,
        ck: &Path,
        budget: u64,
    ) -> Result<nao_kick_optim::runner::RunOutcome> {
        let mut log = CsvLog::new(&out.join("generations.csv"), history);
        let mut bar = KickProgress::new(budget);
        let observers: &mut [&mut dyn nao_kick_optim::runner::Observer] = &mut [&mut log, &mut bar];
        Ok(runner::run(
            opt,
            history,
            eval,
            f,
            limits,
            observers,
            Some(ck),
        )?)
    }
    let budget = (job.generations
        * job
            .population
            .unwrap_or(4 + (3.0 * (d as f64).ln()) as usize)) as u64;
    let (outcome, history) = match job.optimizer.as_str() {
        "cmaes" => {
            let (mut o, mut h) = if resume {
                let c: Checkpoint<CmaEs> = Checkpoint::load(&ck)?;
                (c.optimizer, c.history)
            } else {
                let opts = CmaOptions {
                    seed: job.seed,
                    lambda: job.population,
                    nan_policy: nao_kick_optim::NanPolicy::Error,
                    ..Default::default()
                };
                (CmaEs::new(&vec![0.0; d], job.sigma0, opts)?, Vec::new())
            };
            (
                go(&mut o, &mut h, &eval, &objective, limits, out, &ck, budget)?,
                h,
            )
        }
        _ => {
            let (mut o, mut h) = if resume {
                let c: Checkpoint<Pibb> = Checkpoint::load(&ck)?;
                (c.optimizer, c.history)
            } else {
                let opts = PibbOptions {
                    seed: job.seed,
                    population: job.population.unwrap_or(20),
                    covariance: CovarianceUpdate::Adapt { learning_rate: 0.2 },
                    ..Default::default()
                };
                (Pibb::new(&vec![0.0; d], job.sigma0, opts)?, Vec::new())
            };
            (
                go(&mut o, &mut h, &eval, &objective, limits, out, &ck, budget)?,
                h,
            )
        }
    };
    let search_s = t0.elapsed().as_secs_f64();
    // the best kick and the imitated one, checked on noisy trials
    let best = outcome.best_x.clone();
    let kick_file = env0.kick_file_for(
        &best,
        &format!("{}_learned", job.optimizer),
        &format!("nao-kick optimize, job {job_name}"),
    )?;
    let kick_path = out.join("best_kick.toml");
    write_atomic(&kick_path, toml::to_string(&kick_file)?.as_bytes())?;
    write_atomic(
        &out.join("best_weights.json"),
        serde_json::to_string_pretty(
            &json!({"action": best, "weights": env0.weights_for(&best)?}),
        )?
        .as_bytes(),
    )?;
    let check_in = |x: &[f64], c: KickContext| -> Vec<nao_kick_env::StepResult> {
        let st = EvalSettings {
            contexts: vec![c],
            ..EvalSettings::noise(job.check_ball_noise_m)
        };
        let xs = vec![x.to_vec(); job.check_trials];
        Evaluator::new(job.threads, job.seed ^ 0xC4EC)
            .expect("threads checked")
            .evaluate(0, &xs, move |x, s| episode(x, s, &st).1)
    };
    let check = |x: &[f64]| check_in(x, KickContext::default());
    let learned = check(&best);
    let imitated = check(&vec![0.0; d]);
    let stats = |r: &[nao_kick_env::StepResult]| {
        let falls = r
            .iter()
            .filter(|s| s.info.outcome.as_ref().is_none_or(|o| o.fell.is_some()))
            .count();
        let dist = r
            .iter()
            .map(|s| {
                s.info
                    .outcome
                    .as_ref()
                    .map_or(0.0, |o| o.ball_rest[0] - o.ball_start[0])
            })
            .sum::<f64>()
            / r.len() as f64;
        let zmp = r
            .iter()
            .map(|s| {
                s.info
                    .outcome
                    .as_ref()
                    .map_or(f64::INFINITY, |o| o.max_zmp_outside_m)
            })
            .fold(0.0, f64::max);
        (falls, dist, zmp)
    };
    let (lf, ld, lz) = stats(&learned);
    let (imf, imd, _) = stats(&imitated);
    // per context (multi-context jobs): the same 30-trial check in each
    let per_context: Vec<serde_json::Value> = job
        .contexts
        .iter()
        .map(|c| {
            let (f, dl, z) = stats(&check_in(&best, *c));
            let (fi, di, _) = stats(&check_in(&vec![0.0; d], *c));
            json!({"context": c, "falls": f, "mean_distance_m": dl, "max_zmp_outside_m": z, "imitated_falls": fi, "imitated_mean_distance_m": di})
        })
        .collect();
    convergence_plot(&history, &out.join("convergence.svg"))?;
    let summary = json!({
        "optimizer": job.optimizer,
        "evaluations": outcome.evaluations,
        "generations": outcome.generations,
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "search_seconds": search_s,
        "best_reward": -outcome.best_f,
        "best_distance_m": ld,
        "imitated_distance_m": imd,
        "imitated_falls": imf,
        "best_kick": kick_path.display().to_string(),
        "check_trials": job.check_trials,
        "check_falls": lf,
        "check_mean_distance_m": ld,
        "check_max_zmp_outside_m": lz,
        "threads": job.threads,
        "seed": job.seed,
        "contexts": per_context,
    });
    write_atomic(
        &out.join("summary.json"),
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

fn convergence_plot(history: &[GenerationRecord], path: &Path) -> Result<()> {
    use plotters::prelude::*;
    if history.is_empty() {
        return Ok(());
    }
    let best: Vec<(f64, f64)> = history
        .iter()
        .map(|r| (r.evaluations as f64, -r.best_so_far))
        .collect();
    let gen: Vec<(f64, f64)> = history
        .iter()
        .map(|r| (r.evaluations as f64, -r.best))
        .collect();
    let ymax = best
        .iter()
        .chain(gen.iter())
        .map(|p| p.1)
        .fold(0.1, f64::max)
        * 1.1;
    let ymin = gen.iter().map(|p| p.1).fold(0.0, f64::min);
    let xmax = best.last().map_or(1.0, |p| p.0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 440)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut c = ChartBuilder::on(&root)
            .caption(
                "kick optimisation: reward (≈ distance along the kick, m)",
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..xmax, ymin..ymax)?;
        c.configure_mesh()
            .x_desc("evaluations")
            .y_desc("reward")
            .draw()?;
        c.draw_series(LineSeries::new(best, BLUE.stroke_width(2)))?
            .label("best so far")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
        c.draw_series(LineSeries::new(gen, RED.mix(0.6)))?
            .label("best of the generation")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}

/// Resolves `--config` / `--resume`.
pub fn run(config: Option<PathBuf>, out: Option<PathBuf>, resume: Option<PathBuf>) -> Result<()> {
    match (config, out, resume) {
        (Some(_), _, Some(_)) => {
            bail!("--resume DIR takes the job from DIR/job.toml; drop --config")
        }
        (None, _, Some(dir)) => run_job(None, &dir, true),
        (c, o, None) => run_job(
            c.as_deref(),
            o.as_deref().unwrap_or(Path::new("runs/optimize")),
            false,
        ),
    }
}
