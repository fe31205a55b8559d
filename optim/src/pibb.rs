//! PI^BB (Stulp & Sigaud, "Path Integral Policy Improvement with Covariance Matrix Adaptation",
//! ICML 2012) as dmpbbo implements it, with the same ask/tell shape as CMA-ES.
//!
//! - Weights: P_k ∝ exp(−h (J_k − min J)/(max J − min J)), eliteness h = 10, normalised to sum 1;
//!   all equal when max J = min J.
//! - Mean: θ ← Σ P_k θ_k.
//! - Covariance, one of:
//!   - adaptation about the **old** mean, Σ_new = Σ P_k (θ_k − θ_old)(θ_k − θ_old)ᵀ, optionally
//!     low-pass filtered Σ ← (1 − α)Σ + αΣ_new (PI²-CMA);
//!   - decay Σ ← d²Σ (d = 0.8 by default);
//!   - fixed.
//!
//!   Diagonal floors/ceilings are given as standard deviations (dmpbbo's `diagonal_min`/`max`)
//!   and are honoured (dmpbbo's demos pass `min_level`, which its code ignores).

use crate::error::{OptimError, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// How the exploration covariance changes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CovarianceUpdate {
    /// PI²-CMA: reward-weighted covariance about the old mean, low-pass filtered with `learning_rate`.
    Adapt {
        /// α in (0, 1]; 1 = no filter.
        learning_rate: f64,
    },
    /// Σ ← d²Σ.
    Decay {
        /// d in (0, 1].
        factor: f64,
    },
    /// Σ unchanged.
    Fixed,
}

/// Options of PI^BB.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PibbOptions {
    /// Samples per update.
    pub population: usize,
    /// Eliteness h.
    pub eliteness: f64,
    /// Covariance rule.
    pub covariance: CovarianceUpdate,
    /// Lower bound of each diagonal standard deviation (the exploration floor).
    pub min_std: f64,
    /// Upper bound of each diagonal standard deviation.
    #[serde(with = "crate::serde_f64")]
    pub max_std: f64,
    /// RNG seed.
    pub seed: u64,
}

impl Default for PibbOptions {
    fn default() -> Self {
        PibbOptions {
            population: 10,
            eliteness: 10.0,
            covariance: CovarianceUpdate::Adapt { learning_rate: 1.0 },
            min_std: 0.0,
            max_std: f64::INFINITY,
            seed: 1,
        }
    }
}

/// Probability weights of PI^BB: exp(−h (J − min)/(max − min)), normalised; uniform if all equal.
pub fn cost_weights(costs: &[f64], h: f64) -> Vec<f64> {
    let (lo, hi) = costs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| {
            (a.min(*c), b.max(*c))
        });
    let n = costs.len() as f64;
    if !(hi > lo) {
        return vec![1.0 / n; costs.len()];
    }
    let w: Vec<f64> = costs
        .iter()
        .map(|c| (-h * (c - lo) / (hi - lo)).exp())
        .collect();
    let s: f64 = w.iter().sum();
    w.into_iter().map(|x| x / s).collect()
}

/// The state of a PI^BB run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Pibb {
    /// Options.
    pub options: PibbOptions,
    mean: DVector<f64>,
    cov: DMatrix<f64>,
    rng: ChaCha8Rng,
    pending: Option<Vec<DVector<f64>>>,
    generation: usize,
    evaluations: usize,
    best_x: Vec<f64>,
    #[serde(with = "crate::serde_f64")]
    best_f: f64,
}

impl Pibb {
    /// Starts at `x0` with isotropic exploration `sigma0` (standard deviation).
    pub fn new(x0: &[f64], sigma0: f64, options: PibbOptions) -> Result<Self> {
        Self::with_covariance(
            x0,
            DMatrix::identity(x0.len().max(1), x0.len().max(1)) * (sigma0 * sigma0),
            options,
            sigma0,
        )
    }

    fn with_covariance(
        x0: &[f64],
        cov: DMatrix<f64>,
        options: PibbOptions,
        sigma0: f64,
    ) -> Result<Self> {
        if x0.is_empty() {
            return Err(OptimError::InvalidArgument(
                "dimension n must be ≥ 1 (x0 is empty)".into(),
            ));
        }
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return Err(OptimError::InvalidArgument(format!("x0[{i}] is {}", x0[i])));
        }
        if !(sigma0.is_finite() && sigma0 > 0.0) {
            return Err(OptimError::InvalidArgument(format!(
                "sigma0 must be positive and finite, got {sigma0}"
            )));
        }
        if options.population < 2 {
            return Err(OptimError::InvalidArgument("population must be ≥ 2".into()));
        }
        if !(options.eliteness.is_finite() && options.eliteness > 0.0) {
            return Err(OptimError::InvalidArgument(
                "eliteness must be positive".into(),
            ));
        }
        if !(options.min_std >= 0.0 && options.max_std > options.min_std) {
            return Err(OptimError::InvalidArgument(
                "need 0 ≤ min_std < max_std".into(),
            ));
        }
        match options.covariance {
            CovarianceUpdate::Adapt { learning_rate: a } if !(a > 0.0 && a <= 1.0) => {
                return Err(OptimError::InvalidArgument(format!(
                    "learning_rate must be in (0, 1], got {a}"
                )));
            }
            CovarianceUpdate::Decay { factor: d } if !(d > 0.0 && d <= 1.0) => {
                return Err(OptimError::InvalidArgument(format!(
                    "decay factor must be in (0, 1], got {d}"
                )));
            }
            _ => {}
        }
        Ok(Pibb {
            rng: ChaCha8Rng::seed_from_u64(options.seed),
            options,
            mean: DVector::from_column_slice(x0),
            cov,
            pending: None,
            generation: 0,
            evaluations: 0,
            best_x: x0.to_vec(),
            best_f: f64::INFINITY,
        })
    }

    /// Samples the population (the same again until `tell`).
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        if self.pending.is_none() {
            let n = self.mean.len();
            let l = self
                .cov
                .clone()
                .cholesky()
                .map(|c| c.l())
                .unwrap_or_else(|| {
                    DMatrix::from_diagonal(&self.cov.diagonal().map(|v| v.max(0.0).sqrt()))
                });
            let xs = (0..self.options.population)
                .map(|_| {
                    let z = DVector::from_fn(n, |_, _| StandardNormal.sample(&mut self.rng));
                    &self.mean + &l * z
                })
                .collect();
            self.pending = Some(xs);
        }
        self.pending
            .as_ref()
            .expect("set above")
            .iter()
            .map(|x| x.iter().copied().collect())
            .collect()
    }

    /// Updates from the costs of the last `ask` (NaN is an error).
    pub fn tell(&mut self, costs: &[f64]) -> Result<()> {
        let xs = self.pending.take().ok_or(OptimError::NoPendingAsk)?;
        if let Err(e) = self.check_costs(xs.len(), costs) {
            self.pending = Some(xs);
            return Err(e);
        }
        self.update(&xs, costs)
    }

    /// dmpbbo's `update_distribution`: updates the distribution from given samples and costs
    /// (not necessarily drawn by `ask`).
    pub fn update_distribution(&mut self, samples: &[Vec<f64>], costs: &[f64]) -> Result<()> {
        self.check_costs(samples.len(), costs)?;
        let n = self.mean.len();
        if let Some(i) = samples
            .iter()
            .position(|x| x.len() != n || x.iter().any(|v| !v.is_finite()))
        {
            return Err(OptimError::InvalidArgument(format!(
                "sample {i} must have {n} finite values"
            )));
        }
        let xs: Vec<DVector<f64>> = samples
            .iter()
            .map(|x| DVector::from_column_slice(x))
            .collect();
        self.pending = None;
        self.update(&xs, costs)
    }

    fn check_costs(&self, expected: usize, costs: &[f64]) -> Result<()> {
        if costs.len() != expected {
            return Err(OptimError::WrongCount {
                expected,
                got: costs.len(),
            });
        }
        if let Some(i) = costs.iter().position(|c| c.is_nan()) {
            return Err(OptimError::NanFitness {
                index: i,
                generation: self.generation,
            });
        }
        Ok(())
    }

    fn update(&mut self, xs: &[DVector<f64>], costs: &[f64]) -> Result<()> {
        self.evaluations += costs.len();
        let (ibest, fbest) =
            costs.iter().enumerate().fold(
                (0, f64::INFINITY),
                |b, (i, c)| if *c < b.1 { (i, *c) } else { b },
            );
        if fbest < self.best_f {
            self.best_f = fbest;
            self.best_x = xs[ibest].iter().copied().collect();
        }
        let p = cost_weights(costs, self.options.eliteness);
        let old = self.mean.clone();
        let mut mean = DVector::zeros(old.len());
        for (w, x) in p.iter().zip(xs) {
            mean += x * *w;
        }
        match self.options.covariance {
            CovarianceUpdate::Adapt { learning_rate } => {
                let mut c = DMatrix::zeros(old.len(), old.len());
                for (w, x) in p.iter().zip(xs) {
                    let d = x - &old;
                    c += &d * d.transpose() * *w;
                }
                self.cov = &self.cov * (1.0 - learning_rate) + c * learning_rate;
            }
            CovarianceUpdate::Decay { factor } => self.cov *= factor * factor,
            CovarianceUpdate::Fixed => {}
        }
        self.clip_diagonal();
        self.mean = mean;
        if self.cov.iter().any(|v| !v.is_finite()) || self.mean.iter().any(|v| !v.is_finite()) {
            return Err(OptimError::Numerical(format!(
                "non-finite state at generation {}",
                self.generation
            )));
        }
        self.generation += 1;
        Ok(())
    }

    /// dmpbbo's rule: each diagonal variance is set to max_std² if above it, then to min_std² if
    /// below it; off-diagonal entries are left as they are.
    fn clip_diagonal(&mut self) {
        let (lo, hi) = (self.options.min_std.powi(2), self.options.max_std.powi(2));
        for i in 0..self.mean.len() {
            if self.cov[(i, i)] > hi {
                self.cov[(i, i)] = hi;
            }
            if self.cov[(i, i)] < lo {
                self.cov[(i, i)] = lo;
            }
        }
    }

    /// Best solution seen and its cost.
    pub fn best(&self) -> (&[f64], f64) {
        (&self.best_x, self.best_f)
    }

    /// Current mean.
    pub fn mean(&self) -> Vec<f64> {
        self.mean.iter().copied().collect()
    }

    /// Mean standard deviation (√(trace Σ / n)).
    pub fn sigma(&self) -> f64 {
        (self.cov.trace() / self.mean.len() as f64).max(0.0).sqrt()
    }

    /// The covariance.
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.cov
    }

    /// Completed updates.
    pub fn generation(&self) -> usize {
        self.generation
    }

    /// Evaluations told.
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_follow_the_eliteness_rule() {
        let w = cost_weights(&[0.0, 1.0, 0.5], 10.0);
        let e = [1.0, (-10.0f64).exp(), (-5.0f64).exp()];
        let s: f64 = e.iter().sum();
        for (a, b) in w.iter().zip(e.iter()) {
            assert!((a - b / s).abs() < 1e-15);
        }
        assert_eq!(cost_weights(&[2.0, 2.0], 10.0), vec![0.5, 0.5]);
    }

    #[test]
    fn covariance_adapts_about_the_old_mean() {
        let mut p = Pibb::new(
            &[0.0, 0.0],
            1.0,
            PibbOptions {
                population: 3,
                ..Default::default()
            },
        )
        .unwrap();
        let xs = p.ask();
        p.tell(&[0.0, 1.0, 2.0]).unwrap();
        let w = cost_weights(&[0.0, 1.0, 2.0], 10.0);
        let mut c00 = 0.0;
        for (wi, x) in w.iter().zip(&xs) {
            c00 += wi * x[0] * x[0];
        }
        assert!((p.covariance()[(0, 0)] - c00).abs() < 1e-12);
    }
}
