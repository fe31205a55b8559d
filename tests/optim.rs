//! Black-box optimisers: CMA-ES against pycma's evaluation counts, PI^BB, PI², parallel
//! reproducibility, checkpoint/resume after SIGKILL, and bad input.

use nao_kick_optim::bbob::{BbobFunction, BbobInstance};
use nao_kick_optim::cmaes::{minimize, CmaEs, CmaOptions, Decomposition, Restarts};
use nao_kick_optim::eval::Evaluator;
use nao_kick_optim::pibb::{CovarianceUpdate, Pibb, PibbOptions};
use nao_kick_optim::runner::{run, Checkpoint, RunLimits};
use nao_kick_optim::seed::mix64;
use std::process::Command;

/// Median evaluations to f − f_opt ≤ 1e-8 over `runs` seeded instances, from the origin with
/// σ0 = 2; IPOP restarts only where a run stops short (counted, and their evaluations included).
fn median_evals(
    f: BbobFunction,
    n: usize,
    runs: usize,
    seed: u64,
    decomposition: Decomposition,
) -> (f64, usize, usize) {
    let mut evals = Vec::new();
    let mut restarted = 0;
    for r in 0..runs {
        let inst = BbobInstance::new(f, n, mix64(seed ^ (r as u64 + 1)));
        let opts = CmaOptions {
            ftarget: Some(1e-8),
            max_fevals: Some(2_000_000),
            seed: mix64(seed + 1000 + r as u64),
            decomposition,
            ..Default::default()
        };
        let res = minimize(
            |x| inst.eval(x),
            &vec![0.0; n],
            2.0,
            opts,
            Restarts::Ipop(4),
        )
        .unwrap();
        assert!(
            res.f <= 1e-8,
            "{f:?} {n}D run {r} failed even with restarts: {}",
            res.f
        );
        if res.restarts > 0 {
            restarted += 1;
        }
        evals.push(res.evaluations as f64);
    }
    evals.sort_by(f64::total_cmp);
    (evals[runs / 2], restarted, runs)
}

/// pycma 4.6.0 medians from shared/reference/values.md (COCO instances 1–5, x0 = 0, σ0 = 2).
const PYCMA_MEDIANS: [(BbobFunction, usize, f64); 6] = [
    (BbobFunction::Sphere, 10, 1393.0),
    (BbobFunction::Sphere, 20, 2645.0),
    (BbobFunction::Rosenbrock, 10, 5366.0),
    (BbobFunction::Rosenbrock, 20, 17919.0),
    (BbobFunction::Ellipsoid, 10, 4015.0),
    (BbobFunction::Ellipsoid, 20, 13421.0),
];

#[test]
fn cmaes_evaluation_counts_are_within_15_percent_of_pycma() {
    check_against_pycma(Decomposition::Eigen);
}

/// The Cholesky factorisation samples the same distribution and whitens with L⁻¹: the search
/// costs the same evaluations.
#[test]
fn cmaes_with_the_cholesky_factorisation_is_within_15_percent_of_pycma() {
    check_against_pycma(Decomposition::Cholesky);
}

fn check_against_pycma(decomposition: Decomposition) {
    let mut restarted_total = 0;
    for (f, n, pycma) in PYCMA_MEDIANS {
        let (median, restarted, runs) = median_evals(f, n, 9, 1, decomposition);
        restarted_total += restarted;
        let ratio = median / pycma;
        assert!(
            (0.85..=1.15).contains(&ratio),
            "{decomposition:?} {f:?} {n}D: median {median} vs pycma {pycma} ({ratio:.3})"
        );
        // Rosenbrock's local optimum catches a default-population run now and then (pycma's own
        // rate is of the same order); the other functions never need a restart
        if f != BbobFunction::Rosenbrock {
            assert_eq!(
                restarted, 0,
                "{f:?} {n}D needed restarts in {restarted} of {runs} runs"
            );
        }
    }
    assert!(
        restarted_total <= 2,
        "{restarted_total} of 54 runs needed a restart"
    );
}

#[test]
fn pibb_takes_a_20d_sphere_from_1e2_to_1e_minus_6() {
    let n = 20;
    let x0 = vec![5f64.sqrt(); n]; // f(x0) = 100
    for seed in 1..=3 {
        let opts = PibbOptions {
            population: 40,
            covariance: CovarianceUpdate::Adapt { learning_rate: 0.2 },
            seed,
            ..Default::default()
        };
        let mut p = Pibb::new(&x0, 1.0, opts).unwrap();
        let f = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>();
        assert!((f(&x0) - 100.0).abs() < 1e-9);
        let mut reached = false;
        for _ in 0..1000 {
            let xs = p.ask();
            let v: Vec<f64> = xs.iter().map(|x| f(x)).collect();
            p.tell(&v).unwrap();
            if f(&p.mean()) <= 1e-6 {
                reached = true;
                break;
            }
        }
        assert!(
            reached,
            "seed {seed}: mean stuck at f = {:.3e} after {} evaluations",
            f(&p.mean()),
            p.evaluations()
        );
        assert!(
            p.evaluations() < 20_000,
            "seed {seed}: {} evaluations",
            p.evaluations()
        );
    }
}

/// dmpbbo's UpdaterCovarAdaptation on a fixed example, computed by hand from its documented rule
/// (dmpbbo is not on PyPI, so its code cannot run here): mean = Σ P_k x_k, covariance
/// Σ P_k (x_k − m_old)(x_k − m_old)ᵀ, learning rate 0.5, then the diagonal floor 0.3² (as std).
#[test]
fn pibb_update_follows_dmpbbo_on_a_fixed_example() {
    let samples = vec![
        vec![1.0, 2.0],
        vec![0.5, -1.0],
        vec![-1.0, 0.0],
        vec![2.0, 1.0],
    ];
    let costs = [3.0, 1.0, 2.0, 5.0];
    let old_mean = [0.25, 0.5];
    let opts = PibbOptions {
        population: 4,
        covariance: CovarianceUpdate::Adapt { learning_rate: 0.5 },
        min_std: 0.3,
        ..Default::default()
    };
    let mut p = Pibb::new(&old_mean, 1.0, opts).unwrap();
    p.update_distribution(&samples, &costs).unwrap();
    // weights exp(−10 (J − 1)/4), normalised
    let raw: Vec<f64> = costs
        .iter()
        .map(|c| (-10.0 * (c - 1.0) / 4.0f64).exp())
        .collect();
    let s: f64 = raw.iter().sum();
    let w: Vec<f64> = raw.iter().map(|r| r / s).collect();
    for d in 0..2 {
        let m: f64 = w.iter().zip(&samples).map(|(wk, x)| wk * x[d]).sum();
        assert!((p.mean()[d] - m).abs() < 1e-12);
    }
    for (i, j) in [(0, 0), (0, 1), (1, 1)] {
        let c: f64 = w
            .iter()
            .zip(&samples)
            .map(|(wk, x)| wk * (x[i] - old_mean[i]) * (x[j] - old_mean[j]))
            .sum();
        let mut expected = 0.5 * if i == j { 1.0 } else { 0.0 } + 0.5 * c;
        if i == j && expected < 0.09 {
            expected = 0.09;
        }
        assert!(
            (p.covariance()[(i, j)] - expected).abs() < 1e-12,
            "({i},{j}) {} vs {expected}",
            p.covariance()[(i, j)]
        );
    }
}

#[test]
fn one_and_two_threads_give_bit_identical_runs() {
    let inst = BbobInstance::new(BbobFunction::Ellipsoid, 8, 11);
    // the objective uses its evaluation seed, as a noisy simulation would
    let f = |x: &[f64], seed: u64| inst.eval(x) + (seed % 1000) as f64 * 1e-12;
    let mut outs = Vec::new();
    for threads in [1, 2] {
        let eval = Evaluator::new(threads, 42).unwrap();
        let mut es = CmaEs::new(
            &[0.5; 8],
            1.0,
            CmaOptions {
                seed: 7,
                ..Default::default()
            },
        )
        .unwrap();
        let mut hist = Vec::new();
        let limits = RunLimits {
            max_generations: 60,
            max_evaluations: usize::MAX,
            target: None,
        };
        let o = run(&mut es, &mut hist, &eval, &f, limits, &mut [], None).unwrap();
        outs.push((o.best_x, o.best_f, es.mean(), hist));
    }
    assert_eq!(outs[0].0, outs[1].0);
    assert_eq!(outs[0].1.to_bits(), outs[1].1.to_bits());
    assert_eq!(outs[0].2, outs[1].2);
    assert_eq!(outs[0].3, outs[1].3);
}

#[test]
fn a_resumed_checkpoint_continues_exactly_as_the_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let inst = BbobInstance::new(BbobFunction::Rosenbrock, 6, 3);
    let f = |x: &[f64], _s: u64| inst.eval(x);
    let eval = Evaluator::new(2, 5).unwrap();
    let limits = |g| RunLimits {
        max_generations: g,
        max_evaluations: usize::MAX,
        target: None,
    };
    let mut full = CmaEs::new(&[0.0; 6], 1.0, CmaOptions::default()).unwrap();
    let mut h_full = Vec::new();
    let o_full = run(
        &mut full,
        &mut h_full,
        &eval,
        &f,
        limits(120),
        &mut [],
        None,
    )
    .unwrap();
    let ck = dir.path().join("ck.json");
    let mut part = CmaEs::new(&[0.0; 6], 1.0, CmaOptions::default()).unwrap();
    let mut h_part = Vec::new();
    run(
        &mut part,
        &mut h_part,
        &eval,
        &f,
        limits(50),
        &mut [],
        Some(&ck),
    )
    .unwrap();
    drop(part);
    let c: Checkpoint<CmaEs> = Checkpoint::load(&ck).unwrap();
    let (mut resumed, mut h) = (c.optimizer, c.history);
    let o = run(
        &mut resumed,
        &mut h,
        &eval,
        &f,
        limits(120),
        &mut [],
        Some(&ck),
    )
    .unwrap();
    assert_eq!(o.best_x, o_full.best_x);
    assert_eq!(h, h_full);
    // PI^BB too
    let mut full = Pibb::new(&[0.0; 6], 1.0, PibbOptions::default()).unwrap();
    let mut hf = Vec::new();
    let of = run(&mut full, &mut hf, &eval, &f, limits(40), &mut [], None).unwrap();
    let mut part = Pibb::new(&[0.0; 6], 1.0, PibbOptions::default()).unwrap();
    let mut hp = Vec::new();
    run(
        &mut part,
        &mut hp,
        &eval,
        &f,
        limits(15),
        &mut [],
        Some(&ck),
    )
    .unwrap();
    let c: Checkpoint<Pibb> = Checkpoint::load(&ck).unwrap();
    let (mut r, mut h) = (c.optimizer, c.history);
    let or = run(&mut r, &mut h, &eval, &f, limits(40), &mut [], None).unwrap();
    assert_eq!(or.best_x, of.best_x);
}

#[test]
fn a_run_killed_with_sigkill_resumes_to_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck.json");
    let exe = env!("CARGO_BIN_EXE_nao-kick");
    let args = [
        "bbob-run",
        "--function",
        "ellipsoid",
        "--dim",
        "6",
        "--seed",
        "3",
        "--slow-ms",
        "1",
        "--max-evals",
        "2000",
    ];
    let reference = Command::new(exe).args(args).output().unwrap();
    assert!(reference.status.success());
    let reference: serde_json::Value = serde_json::from_slice(&reference.stdout).unwrap();
    let mut child = Command::new(exe)
        .args(args)
        .arg("--checkpoint")
        .arg(&ck)
        .spawn()
        .unwrap();
    // wait until a few generations are checkpointed, then kill without warning
    let t0 = std::time::Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(&ck) {
            let v: serde_json::Value =
                serde_json::from_str(&text).expect("a checkpoint is never half-written");
            if v["history"].as_array().map_or(0, Vec::len) >= 10 {
                break;
            }
        }
        assert!(t0.elapsed().as_secs() < 60, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run should have been killed mid-way");
    let resumed = Command::new(exe)
        .args(args)
        .arg("--checkpoint")
        .arg(&ck)
        .arg("--resume")
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let resumed: serde_json::Value = serde_json::from_slice(&resumed.stdout).unwrap();
    assert_eq!(resumed["best_x"], reference["best_x"]);
    assert_eq!(resumed["evaluations"], reference["evaluations"]);
}

#[test]
fn bad_optimiser_input_gets_clear_errors() {
    assert!(CmaEs::new(&[], 1.0, CmaOptions::default())
        .unwrap_err()
        .to_string()
        .contains("n must be"));
    assert!(CmaEs::new(&[0.0], -2.0, CmaOptions::default())
        .unwrap_err()
        .to_string()
        .contains("sigma0"));
    assert!(Pibb::new(&[f64::NAN], 1.0, PibbOptions::default())
        .unwrap_err()
        .to_string()
        .contains("x0[0]"));
    assert!(Evaluator::new(0, 1).is_err());
    let mut es = CmaEs::new(&[0.0; 3], 1.0, CmaOptions::default()).unwrap();
    let xs = es.ask();
    let e = es.tell(&vec![f64::NAN; xs.len()]).unwrap_err().to_string();
    assert!(e.contains("NaN"), "{e}");
    let e = Checkpoint::<CmaEs>::load(std::path::Path::new("/nonexistent/ck.json"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("/nonexistent/ck.json"), "{e}");
}

/// Rosenbrock's local optimum catches a run now and then; pycma 4.6 (same instance distribution,
/// 60 runs from the origin with σ0 = 2, no restarts) reaches 1e-8 in 59 of 60. The lazy
/// eigendecomposition gap changes this rate (5× pycma's gap: 52 of 60), so it is guarded here.
#[test]
fn rosenbrock_10d_success_rate_without_restarts_is_pycmas() {
    let mut solved = 0;
    for r in 0..60u64 {
        let inst = BbobInstance::new(BbobFunction::Rosenbrock, 10, mix64(7 ^ (r + 1)));
        let opts = CmaOptions {
            ftarget: Some(1e-8),
            max_fevals: Some(100_000),
            seed: mix64(7 + 1000 + r),
            ..Default::default()
        };
        let res = minimize(|x| inst.eval(x), &[0.0; 10], 2.0, opts, Restarts::None).unwrap();
        if res.f <= 1e-8 {
            solved += 1;
        }
    }
    // binomial spread around pycma's 59/60: require at least 55
    assert!(solved >= 55, "{solved} of 60 solved");
}
