//! Parallel evaluation of a population on a chosen number of threads (rayon).
//!
//! Each evaluation gets its own seed from (run seed, generation, index), so the values are
//! bit-identical for any thread count.

use crate::error::{OptimError, Result};
use crate::seed::evaluation_seed;
use rayon::prelude::*;

/// Scores populations on a private rayon pool.
pub struct Evaluator {
    pool: rayon::ThreadPool,
    threads: usize,
    run_seed: u64,
}

impl Evaluator {
    /// An evaluator with `threads` worker threads (≥ 1; the project default is 2).
    pub fn new(threads: usize, run_seed: u64) -> Result<Self> {
        if threads == 0 {
            return Err(OptimError::InvalidArgument("threads must be ≥ 1".into()));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("nao-kick-eval-{i}"))
            .build()
            .map_err(|e| {
                OptimError::InvalidArgument(format!("cannot start {threads} threads: {e}"))
            })?;
        Ok(Evaluator {
            pool,
            threads,
            run_seed,
        })
    }

    /// Number of threads.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The run seed.
    pub fn run_seed(&self) -> u64 {
        self.run_seed
    }

    /// Evaluates `f(x, seed)` for every x of generation `generation`, in population order.
    pub fn evaluate<T, F>(&self, generation: u64, xs: &[Vec<f64>], f: F) -> Vec<T>
    where
        T: Send,
        F: Fn(&[f64], u64) -> T + Sync,
    {
        let seed = self.run_seed;
        self.pool.install(|| {
            xs.par_iter()
                .enumerate()
                .map(|(i, x)| f(x, evaluation_seed(seed, generation, i as u64)))
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let xs: Vec<Vec<f64>> = (0..37).map(|i| vec![i as f64, 1.0]).collect();
        let f = |x: &[f64], s: u64| x[0] * 1e-3 + (s % 1000) as f64;
        let a = Evaluator::new(1, 9).unwrap().evaluate(3, &xs, f);
        let b = Evaluator::new(2, 9).unwrap().evaluate(3, &xs, f);
        assert_eq!(a, b);
    }
}
