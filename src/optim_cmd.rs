//! `nao-kick bbob` and `nao-kick bench-optim`.

use anyhow::{bail, Result};
use nao_kick_optim::bbob::{BbobFunction, BbobInstance};
use nao_kick_optim::cmaes::{CmaEs, CmaOptions, Decomposition, Restarts};
use nao_kick_optim::seed::mix64;
use serde_json::json;
use std::time::Instant;

/// Evaluations one run needs to reach `target`, or None.
fn run_to_target(
    optimizer: &str,
    inst: &BbobInstance,
    n: usize,
    seed: u64,
    target: f64,
    budget: usize,
    restarts: usize,
) -> Result<(Option<usize>, usize, usize)> {
    match optimizer {
        "cmaes" | "cmaes-cholesky" => {
            // IPOP restarts are only used when a run stops without reaching the target
            let opts = CmaOptions {
                ftarget: Some(target),
                max_fevals: Some(budget),
                seed,
                decomposition: if optimizer == "cmaes-cholesky" {
                    Decomposition::Cholesky
                } else {
                    Decomposition::Eigen
                },
                ..Default::default()
            };
            let r = nao_kick_optim::cmaes::minimize(
                |x| inst.eval(x),
                &vec![0.0; n],
                2.0,
                opts,
                Restarts::Ipop(restarts),
            )?;
            Ok((
                if r.f <= target {
                    Some(r.evaluations)
                } else {
                    None
                },
                r.evaluations,
                r.restarts,
            ))
        }
        "pibb" => {
            let mut pibb = nao_kick_optim::pibb::Pibb::new(
                &vec![0.0; n],
                2.0,
                nao_kick_optim::pibb::PibbOptions {
                    seed,
                    ..Default::default()
                },
            )?;
            let mut evals = 0;
            while evals < budget {
                let xs = pibb.ask();
                let v: Vec<f64> = xs.iter().map(|x| inst.eval(x)).collect();
                for (i, f) in v.iter().enumerate() {
                    if *f <= target {
                        return Ok((Some(evals + i + 1), evals + v.len(), 0));
                    }
                }
                evals += v.len();
                pibb.tell(&v)?;
            }
            Ok((None, evals, 0))
        }
        other => bail!("--optimizer must be cmaes, cmaes-cholesky or pibb, got `{other}`"),
    }
}

/// Runs `runs` seeded runs of one BBOB function and returns the JSON summary.
pub fn bbob(
    function: &str,
    dim: usize,
    runs: usize,
    seed: u64,
    target: f64,
    optimizer: &str,
    restarts: usize,
) -> Result<serde_json::Value> {
    let f = BbobFunction::from_name(function).ok_or_else(|| {
        anyhow::anyhow!("--function must be sphere, rosenbrock or ellipsoid, got `{function}`")
    })?;
    if dim == 0 || runs == 0 {
        bail!("--dim and --runs must be ≥ 1");
    }
    if !(target.is_finite() && target > 0.0) {
        bail!("--target must be positive, got {target}");
    }
    let budget = 2000 * dim * dim.max(10);
    let mut hits = Vec::new();
    let mut all = Vec::new();
    let mut runs_restarted = 0;
    let t0 = Instant::now();
    for r in 0..runs {
        let inst = BbobInstance::new(f, dim, mix64(seed ^ (r as u64 + 1)));
        let (hit, used, restarted) = run_to_target(
            optimizer,
            &inst,
            dim,
            mix64(seed.wrapping_add(1000 + r as u64)),
            target,
            budget,
            restarts,
        )?;
        if restarted > 0 {
            runs_restarted += 1;
        }
        all.push(json!({"run": r, "evals_to_target": hit, "evals": used, "restarts": restarted}));
        if let Some(h) = hit {
            hits.push(h);
        }
    }
    let mut sorted = hits.clone();
    sorted.sort_unstable();
    let median = if sorted.is_empty() {
        None
    } else if sorted.len() % 2 == 1 {
        Some(sorted[sorted.len() / 2] as f64)
    } else {
        Some(0.5 * (sorted[sorted.len() / 2 - 1] + sorted[sorted.len() / 2]) as f64)
    };
    Ok(json!({
        "function": function, "dim": dim, "optimizer": optimizer, "target": target, "seed": seed,
        "runs": runs, "solved": hits.len(), "median_evals": median, "runs_restarted": runs_restarted, "max_restarts": restarts,
        "min_evals": sorted.first(), "max_evals": sorted.last(),
        "wall_seconds": t0.elapsed().as_secs_f64(), "per_run": all,
    }))
}

/// Microseconds per ask+tell iteration on the sphere in `dim` dimensions (median of batches):
/// the default (pycma's eigendecomposition and gap), 5× the gap, and the Cholesky factorisation
/// at the default gap.
pub fn bench_optim(dim: usize) -> Result<serde_json::Value> {
    let default = ask_tell_us(dim, 1.0, Decomposition::Eigen)?;
    let lazy5 = ask_tell_us(dim, 5.0, Decomposition::Eigen)?;
    let chol = ask_tell_us(dim, 1.0, Decomposition::Cholesky)?;
    Ok(
        json!({"dim": dim, "lambda": default.1, "ask_tell_us": default.0,
        "ask_tell_us_gap5": lazy5.0, "ask_tell_us_cholesky": chol.0}),
    )
}

fn ask_tell_us(dim: usize, gap_factor: f64, decomposition: Decomposition) -> Result<(f64, usize)> {
    if dim == 0 {
        bail!("--dim must be ≥ 1");
    }
    let opts = || CmaOptions {
        eigen_gap_factor: gap_factor,
        decomposition,
        ..Default::default()
    };
    let mut batches = Vec::new();
    let mut es = CmaEs::new(&vec![1.0; dim], 0.5, opts())?;
    let iters = (20_000 / dim).clamp(50, 2000);
    for _ in 0..5 {
        let t0 = Instant::now();
        for _ in 0..iters {
            if es.stop().is_some() {
                es = CmaEs::new(&vec![1.0; dim], 0.5, opts())?;
            }
            let xs = es.ask();
            let v: Vec<f64> = xs.iter().map(|x| x.iter().map(|a| a * a).sum()).collect();
            es.tell(&v)?;
        }
        batches.push(t0.elapsed().as_secs_f64() * 1e6 / iters as f64);
    }
    batches.sort_by(f64::total_cmp);
    Ok((batches[2], es.params.lambda))
}

/// A progress bar over evaluations with the best value so far (stderr; where stderr is not a
/// terminal, timed lines instead).
pub struct ProgressObserver {
    bar: indicatif::ProgressBar,
    /// Where stderr is not a terminal (a log file, CI) the bar is hidden: a line is printed
    /// instead, at most every [`LINE_EVERY_S`] and at the end of the budget.
    lines: Option<LineClock>,
    /// The latest line `lines` held back.
    held: Option<String>,
}

/// Seconds between two progress lines when stderr is not a terminal.
pub const LINE_EVERY_S: f64 = 10.0;

/// When the last progress line went out, and when the work started.
pub struct LineClock {
    start: Instant,
    last: Option<Instant>,
}

impl LineClock {
    /// A clock started now.
    pub fn new() -> Self {
        LineClock {
            start: Instant::now(),
            last: None,
        }
    }

    /// Prints `[elapsed] text` on stderr if this is the first line, `last` is true, or
    /// [`LINE_EVERY_S`] have passed since the previous line. Says whether it printed.
    pub fn line(&mut self, text: &str, last: bool) -> bool {
        let due = self
            .last
            .is_none_or(|t| t.elapsed().as_secs_f64() >= LINE_EVERY_S);
        if due || last {
            eprintln!("[{:7.1} s] {text}", self.start.elapsed().as_secs_f64());
            self.last = Some(Instant::now());
        }
        due || last
    }
}

impl Default for LineClock {
    fn default() -> Self {
        Self::new()
    }
}

impl ProgressObserver {
    /// A bar for a budget of `total` evaluations.
    pub fn new(total: u64) -> Self {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} evals  {msg}  ETA {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        let lines = bar.is_hidden().then(LineClock::new);
        ProgressObserver {
            bar,
            lines,
            held: None,
        }
    }

    /// Moves the bar to `evaluations` with `message` beside it (or prints a line: see `lines`).
    pub fn show(&mut self, evaluations: u64, message: String) {
        if let Some(clock) = self.lines.as_mut() {
            let total = self.bar.length().unwrap_or(0);
            let text = format!("{evaluations}/{total} evals  {message}");
            // a line held back is printed when the run ends (Drop), so the last state shows
            self.held = (!clock.line(&text, evaluations >= total)).then_some(text);
        }
        self.bar.set_position(evaluations);
        self.bar.set_message(message);
    }
}

impl nao_kick_optim::runner::Observer for ProgressObserver {
    fn on_generation(&mut self, r: &nao_kick_optim::runner::GenerationRecord, _values: &[f64]) {
        self.show(
            r.evaluations as u64,
            format!(
                "gen {}  best {:.3e}  σ {:.2e}",
                r.generation, r.best_so_far, r.sigma
            ),
        );
    }
}

impl Drop for ProgressObserver {
    fn drop(&mut self) {
        if let (Some(clock), Some(text)) = (self.lines.as_mut(), self.held.take()) {
            clock.line(&text, true);
        }
        self.bar.finish_and_clear();
    }
}

/// Spins for about `ms` milliseconds (a stand-in for an expensive objective).
fn busy_wait(ms: f64) {
    if ms <= 0.0 {
        return;
    }
    let t0 = Instant::now();
    let mut x = 0u64;
    while t0.elapsed().as_secs_f64() * 1e3 < ms {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}

/// Options of `bbob-run`.
pub struct BbobRun<'a> {
    pub function: &'a str,
    pub dim: usize,
    pub seed: u64,
    pub optimizer: &'a str,
    pub threads: usize,
    pub slow_ms: f64,
    pub max_evals: usize,
    pub checkpoint: Option<&'a std::path::Path>,
    pub resume: bool,
}

/// One optimisation run through the runner, with checkpoints; returns the JSON outcome.
pub fn bbob_run(o: BbobRun) -> Result<serde_json::Value> {
    use nao_kick_optim::eval::Evaluator;
    use nao_kick_optim::pibb::{Pibb, PibbOptions};
    use nao_kick_optim::runner::{run, AskTell, Checkpoint, RunLimits};
    let f = BbobFunction::from_name(o.function)
        .ok_or_else(|| anyhow::anyhow!("unknown function `{}`", o.function))?;
    let inst = BbobInstance::new(f, o.dim, mix64(o.seed ^ 1));
    let slow = o.slow_ms;
    let objective = move |x: &[f64], _seed: u64| {
        busy_wait(slow);
        inst.eval(x)
    };
    let limits = RunLimits {
        max_generations: usize::MAX,
        max_evaluations: o.max_evals,
        target: Some(1e-8),
    };
    let t0 = Instant::now();
    fn go<O: AskTell>(
        mut opt: O,
        mut history: Vec<nao_kick_optim::runner::GenerationRecord>,
        seed: u64,
        threads: usize,
        f: &(dyn Fn(&[f64], u64) -> f64 + Sync),
        limits: RunLimits,
        ck: Option<&std::path::Path>,
    ) -> Result<nao_kick_optim::runner::RunOutcome> {
        let eval = Evaluator::new(threads, seed)?;
        let mut bar = ProgressObserver::new(limits.max_evaluations as u64);
        Ok(run(
            &mut opt,
            &mut history,
            &eval,
            f,
            limits,
            &mut [&mut bar],
            ck,
        )?)
    }
    let outcome = match (o.optimizer, o.resume) {
        ("cmaes", false) => {
            let es = CmaEs::new(
                &vec![0.0; o.dim],
                2.0,
                CmaOptions {
                    seed: o.seed,
                    ..Default::default()
                },
            )?;
            go(
                es,
                Vec::new(),
                o.seed,
                o.threads,
                &objective,
                limits,
                o.checkpoint,
            )?
        }
        ("pibb", false) => {
            let p = Pibb::new(
                &vec![0.0; o.dim],
                2.0,
                PibbOptions {
                    seed: o.seed,
                    population: 40,
                    covariance: nao_kick_optim::pibb::CovarianceUpdate::Adapt {
                        learning_rate: 0.2,
                    },
                    ..Default::default()
                },
            )?;
            go(
                p,
                Vec::new(),
                o.seed,
                o.threads,
                &objective,
                limits,
                o.checkpoint,
            )?
        }
        (name, true) => {
            let path = o
                .checkpoint
                .ok_or_else(|| anyhow::anyhow!("--resume needs --checkpoint FILE"))?;
            match name {
                "cmaes" => {
                    let c: Checkpoint<CmaEs> = Checkpoint::load(path)?;
                    go(
                        c.optimizer,
                        c.history,
                        c.run_seed,
                        o.threads,
                        &objective,
                        limits,
                        Some(path),
                    )?
                }
                "pibb" => {
                    let c: Checkpoint<Pibb> = Checkpoint::load(path)?;
                    go(
                        c.optimizer,
                        c.history,
                        c.run_seed,
                        o.threads,
                        &objective,
                        limits,
                        Some(path),
                    )?
                }
                other => bail!("--optimizer must be cmaes or pibb, got `{other}`"),
            }
        }
        (other, _) => bail!("--optimizer must be cmaes or pibb, got `{other}`"),
    };
    Ok(json!({
        "best_f": outcome.best_f, "best_x": outcome.best_x, "evaluations": outcome.evaluations,
        "generations": outcome.generations, "stop": outcome.stop, "threads": o.threads,
        "wall_seconds": t0.elapsed().as_secs_f64(),
    }))
}

/// Speed-up of 2 threads over 1 on a slow objective (same results checked).
pub fn bench_parallel(slow_ms: f64, generations: usize) -> Result<serde_json::Value> {
    use nao_kick_optim::eval::Evaluator;
    let inst = BbobInstance::new(BbobFunction::Ellipsoid, 10, 5);
    let f = |x: &[f64], _s: u64| {
        busy_wait(slow_ms);
        inst.eval(x)
    };
    // three interleaved 1-thread/2-thread pairs; the median pair is reported (the VM's timing
    // bursts hit single measurements)
    let mut pairs = Vec::new();
    let mut identical = true;
    for _ in 0..3 {
        let mut times = Vec::new();
        let mut results = Vec::new();
        for threads in [1usize, 2] {
            let eval = Evaluator::new(threads, 3)?;
            let mut es = CmaEs::new(&[0.0; 10], 2.0, CmaOptions::default())?;
            let t0 = Instant::now();
            for g in 0..generations {
                let xs = es.ask();
                let v = eval.evaluate(g as u64, &xs, f);
                es.tell(&v)?;
            }
            times.push(t0.elapsed().as_secs_f64());
            results.push(es.mean());
        }
        identical &= results[0] == results[1];
        pairs.push((times[0] / times[1], times[0], times[1]));
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (_, t1, t2) = pairs[1];
    let times = [t1, t2];
    let results_identical = identical;
    Ok(json!({
        "slow_ms": slow_ms, "generations": generations,
        "seconds_1thread": times[0], "seconds_2threads": times[1],
        "speedup": times[0] / times[1], "identical": results_identical,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_clock_prints_the_first_and_the_last_line_and_holds_back_those_in_between() {
        let mut c = LineClock::new();
        assert!(c.line("first", false), "the first line always goes out");
        // well within LINE_EVERY_S of the first line (no test waits 10 s)
        assert!(
            !c.line("second", false),
            "a line right after another is held back"
        );
        assert!(c.line("done", true), "the last line always goes out");
        // a clock whose last line is older than LINE_EVERY_S prints again
        c.last = Some(Instant::now() - std::time::Duration::from_secs_f64(LINE_EVERY_S + 1.0));
        assert!(c.line("later", false));
    }
}
