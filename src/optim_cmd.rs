//! `nao-kick bbob` and `nao-kick bench-optim`.

use anyhow::{bail, Result};
use nao_kick_optim::bbob::{BbobFunction, BbobInstance};
use nao_kick_optim::cmaes::{CmaEs, CmaOptions};
use nao_kick_optim::seed::mix64;
use serde_json::json;
use std::time::Instant;

/// Evaluations one run needs to reach `target`, or None.
fn run_to_target(optimizer: &str, inst: &BbobInstance, n: usize, seed: u64, target: f64, budget: usize) -> Result<(Option<usize>, usize)> {
    match optimizer {
        "cmaes" => {
            let opts = CmaOptions { ftarget: Some(target), max_fevals: Some(budget), seed, ..Default::default() };
            let mut es = CmaEs::new(&vec![0.0; n], 2.0, opts)?;
            let mut evals = 0;
            while es.stop().is_none() {
                let xs = es.ask();
                let mut hit = None;
                let v: Vec<f64> = xs
                    .iter()
                    .enumerate()
                    .map(|(i, x)| {
                        let f = inst.eval(x);
                        if f <= target && hit.is_none() {
                            hit = Some(evals + i + 1);
                        }
                        f
                    })
                    .collect();
                evals += v.len();
                if hit.is_some() {
                    return Ok((hit, evals));
                }
                es.tell(&v)?;
            }
            Ok((None, evals))
        }
        "pibb" => {
            let mut pibb = nao_kick_optim::pibb::Pibb::new(&vec![0.0; n], 2.0, nao_kick_optim::pibb::PibbOptions { seed, ..Default::default() })?;
            let mut evals = 0;
            while evals < budget {
                let xs = pibb.ask();
                let v: Vec<f64> = xs.iter().map(|x| inst.eval(x)).collect();
                for (i, f) in v.iter().enumerate() {
                    if *f <= target {
                        return Ok((Some(evals + i + 1), evals + v.len()));
                    }
                }
                evals += v.len();
                pibb.tell(&v)?;
            }
            Ok((None, evals))
        }
        other => bail!("--optimizer must be cmaes or pibb, got `{other}`"),
    }
}

/// Runs `runs` seeded runs of one BBOB function and returns the JSON summary.
pub fn bbob(function: &str, dim: usize, runs: usize, seed: u64, target: f64, optimizer: &str) -> Result<serde_json::Value> {
    let f = BbobFunction::from_name(function)
        .ok_or_else(|| anyhow::anyhow!("--function must be sphere, rosenbrock or ellipsoid, got `{function}`"))?;
    if dim == 0 || runs == 0 {
        bail!("--dim and --runs must be ≥ 1");
    }
    if !(target.is_finite() && target > 0.0) {
        bail!("--target must be positive, got {target}");
    }
    let budget = 2000 * dim * dim.max(10);
    let mut hits = Vec::new();
    let mut all = Vec::new();
    let t0 = Instant::now();
    for r in 0..runs {
        let inst = BbobInstance::new(f, dim, mix64(seed ^ (r as u64 + 1)));
        let (hit, used) = run_to_target(optimizer, &inst, dim, mix64(seed.wrapping_add(1000 + r as u64)), target, budget)?;
        all.push(json!({"run": r, "evals_to_target": hit, "evals": used}));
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
        "runs": runs, "solved": hits.len(), "median_evals": median,
        "min_evals": sorted.first(), "max_evals": sorted.last(),
        "wall_seconds": t0.elapsed().as_secs_f64(), "per_run": all,
    }))
}

/// Microseconds per ask+tell iteration on the sphere in `dim` dimensions (median of batches).
pub fn bench_optim(dim: usize) -> Result<serde_json::Value> {
    if dim == 0 {
        bail!("--dim must be ≥ 1");
    }
    let mut batches = Vec::new();
    let mut es = CmaEs::new(&vec![1.0; dim], 0.5, CmaOptions::default())?;
    let iters = (20_000 / dim).clamp(50, 2000);
    for _ in 0..5 {
        let t0 = Instant::now();
        for _ in 0..iters {
            if es.stop().is_some() {
                es = CmaEs::new(&vec![1.0; dim], 0.5, CmaOptions::default())?;
            }
            let xs = es.ask();
            let v: Vec<f64> = xs.iter().map(|x| x.iter().map(|a| a * a).sum()).collect();
            es.tell(&v)?;
        }
        batches.push(t0.elapsed().as_secs_f64() * 1e6 / iters as f64);
    }
    batches.sort_by(f64::total_cmp);
    Ok(json!({"dim": dim, "lambda": es.params.lambda, "ask_tell_us": batches[2], "iterations_per_batch": iters, "batches": 5}))
}
