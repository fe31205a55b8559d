//! Optimising the kick's DMP weights with the Rust CMA-ES on 2 threads (30 generations), until
//! `nao-kick optimize` exists: `cargo run --release -p nao-kick-env --example optimize_kick`.
//! Each evaluation builds its own env (≈ 2 ms) so the evaluator needs no shared state.
use nao_kick_env::{KickEnv, KickEnvConfig};
use nao_kick_optim::cmaes::{CmaEs, CmaOptions};
use nao_kick_optim::eval::Evaluator;
fn main() {
    let env0 = KickEnv::new(KickEnvConfig::default()).unwrap();
    let d = env0.action_dim();
    let eval = Evaluator::new(2, 1).unwrap();
    let mut es = CmaEs::new(
        &vec![0.0; d],
        0.3,
        CmaOptions {
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let t0 = std::time::Instant::now();
    for g in 0..30 {
        let xs = es.ask();
        let v = eval.evaluate(g, &xs, |x, _s| {
            let mut env = KickEnv::new(KickEnvConfig::default()).unwrap();
            env.reset(0);
            -env.step(x).unwrap().reward
        });
        es.tell(&v).unwrap();
        let best = v.iter().cloned().fold(f64::INFINITY, f64::min);
        println!(
            "gen {g}: best reward {:.3} (so far {:.3}) sigma {:.3} t {:.1}s",
            -best,
            -es.best().1,
            es.sigma(),
            t0.elapsed().as_secs_f64()
        );
    }
}
