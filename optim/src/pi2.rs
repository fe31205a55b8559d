//! PI² (Theodorou, Buchli & Schaal, "A Generalized Path Integral Control Approach to
//! Reinforcement Learning", JMLR 2010), for parameterised policies whose rollouts return a cost
//! per time step, with the same ask/tell shape as the other optimisers.
//!
//! The parameter vector is `dims` blocks of `n_basis` weights (one block per DMP dimension), all
//! blocks sharing the basis activations g_i (N time steps × n_basis). For rollout k with
//! exploration ε_k (constant over the rollout) and step costs r_{k,i}:
//!
//! - cost-to-go S_{k,i} = Σ_{j ≥ i} r_{k,j};
//! - P_{k,i} = exp(−h (S_{k,i} − min_k S_{·,i})/(max_k S_{·,i} − min_k S_{·,i})), normalised over k
//!   (uniform where all S are equal);
//! - projection of the exploration onto the active bases, M_i ε = g_i g_iᵀ ε/(g_iᵀ g_i) (R = I);
//! - per-step update δθ_i = Σ_k P_{k,i} M_i ε_k;
//! - time average weighted by the remaining steps and the activations,
//!   δθ\[j\] = Σ_i (N − i) g_i\[j\] δθ_i\[j\] / Σ_i (N − i) g_i\[j\];
//! - θ ← θ + δθ, and the exploration is fixed or decays (Σ ← d²Σ) down to a floor.
//!
//! With one-hot activations and only a terminal cost this reduces exactly to PI^BB's mean update
//! (tested).

use crate::error::{OptimError, Result};
use crate::pibb::cost_weights;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Options of PI².
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Pi2Options {
    /// Rollouts per update.
    pub population: usize,
    /// Eliteness h.
    pub eliteness: f64,
    /// Exploration decay d per update (1 = fixed).
    pub decay: f64,
    /// Exploration floor (standard deviation).
    pub min_std: f64,
    /// RNG seed.
    pub seed: u64,
}

impl Default for Pi2Options {
    fn default() -> Self {
        Pi2Options {
            population: 10,
            eliteness: 10.0,
            decay: 1.0,
            min_std: 0.0,
            seed: 1,
        }
    }
}

/// The state of a PI² run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Pi2 {
    /// Options.
    pub options: Pi2Options,
    theta: Vec<f64>,
    dims: usize,
    n_basis: usize,
    std: f64,
    rng: ChaCha8Rng,
    pending: Option<Vec<Vec<f64>>>,
    generation: usize,
    evaluations: usize,
}

impl Pi2 {
    /// Starts from θ0 (`dims` × `n_basis` values, dimension-major) with exploration `sigma0`.
    pub fn new(theta0: &[f64], dims: usize, sigma0: f64, options: Pi2Options) -> Result<Self> {
        if dims == 0 || theta0.is_empty() || theta0.len() % dims != 0 {
            return Err(OptimError::InvalidArgument(format!(
                "θ0 has {} values, not a multiple of {dims} dimensions",
                theta0.len()
            )));
        }
        if let Some(i) = theta0.iter().position(|v| !v.is_finite()) {
            return Err(OptimError::InvalidArgument(format!(
                "θ0[{i}] is {}",
                theta0[i]
            )));
        }
        if !(sigma0.is_finite() && sigma0 > 0.0) {
            return Err(OptimError::InvalidArgument(format!(
                "sigma0 must be positive, got {sigma0}"
            )));
        }
        if options.population < 2
            || !(options.decay > 0.0 && options.decay <= 1.0)
            || !(options.eliteness > 0.0)
        {
            return Err(OptimError::InvalidArgument(
                "need population ≥ 2, decay in (0, 1], eliteness > 0".into(),
            ));
        }
        Ok(Pi2 {
            rng: ChaCha8Rng::seed_from_u64(options.seed),
            options,
            theta: theta0.to_vec(),
            dims,
            n_basis: theta0.len() / dims,
            std: sigma0,
            pending: None,
            generation: 0,
            evaluations: 0,
        })
    }

    /// The exploratory parameter vectors θ + ε_k.
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        if self.pending.is_none() {
            let eps = (0..self.options.population)
                .map(|_| {
                    (0..self.theta.len())
                        .map(|_| {
                            let g: f64 = StandardNormal.sample(&mut self.rng);
                            self.std * g
                        })
                        .collect()
                })
                .collect();
            self.pending = Some(eps);
        }
        let eps = self.pending.as_ref().expect("set above");
        eps.iter()
            .map(|e: &Vec<f64>| self.theta.iter().zip(e).map(|(t, x)| t + x).collect())
            .collect()
    }

    /// Updates from per-step costs (`costs[k][i]`, rollout k, step i; put a terminal cost in the
    /// last step) and the basis activations of each step (`activations[i]\[j\]`).
    pub fn tell(&mut self, costs: &[Vec<f64>], activations: &[Vec<f64>]) -> Result<()> {
        let eps = self.pending.take().ok_or(OptimError::NoPendingAsk)?;
        let k_count = eps.len();
        let restore = |s: &mut Self, e: Vec<Vec<f64>>, err: OptimError| -> Result<()> {
            s.pending = Some(e);
            Err(err)
        };
        if costs.len() != k_count {
            return restore(
                self,
                eps,
                OptimError::WrongCount {
                    expected: k_count,
                    got: costs.len(),
                },
            );
        }
        let n = activations.len();
        if n == 0
            || costs.iter().any(|c| c.len() != n)
            || activations.iter().any(|g| g.len() != self.n_basis)
        {
            return restore(
                self,
                eps,
                OptimError::InvalidArgument(format!(
                    "need {k_count} cost rows of {n} steps and {n} activation rows of {} bases",
                    self.n_basis
                )),
            );
        }
        for (k, row) in costs.iter().enumerate() {
            if row.iter().any(|c| c.is_nan()) {
                return restore(
                    self,
                    eps,
                    OptimError::NanFitness {
                        index: k,
                        generation: self.generation,
                    },
                );
            }
        }
        self.evaluations += k_count;
        // cost-to-go per rollout and step
        let s: Vec<Vec<f64>> = costs
            .iter()
            .map(|row| {
                let mut acc = 0.0;
                let mut out = vec![0.0; n];
                for i in (0..n).rev() {
                    acc += row[i];
                    out[i] = acc;
                }
                out
            })
            .collect();
        let mut num = vec![0.0; self.theta.len()];
        let mut den = vec![0.0; self.theta.len()];
        for i in 0..n {
            let col: Vec<f64> = s.iter().map(|r| r[i]).collect();
            let p = cost_weights(&col, self.options.eliteness);
            let g = &activations[i];
            let gg: f64 = g.iter().map(|x| x * x).sum();
            if gg <= 0.0 {
                continue;
            }
            let remaining = (n - i) as f64;
            for d in 0..self.dims {
                let block = d * self.n_basis..(d + 1) * self.n_basis;
                // Σ_k P_k M_i ε_k = g (gᵀ ε̄_i)/(gᵀg) with ε̄_i = Σ_k P_k ε_k
                let mut proj = 0.0;
                for (pk, e) in p.iter().zip(&eps) {
                    proj += pk
                        * g.iter()
                            .zip(&e[block.clone()])
                            .map(|(a, b)| a * b)
                            .sum::<f64>();
                }
                proj /= gg;
                for (j, idx) in block.enumerate() {
                    let w = remaining * g[j];
                    num[idx] += w * g[j] * proj;
                    den[idx] += w;
                }
            }
        }
        for ((t, nu), de) in self.theta.iter_mut().zip(&num).zip(&den) {
            if *de > 0.0 {
                *t += nu / de;
            }
        }
        if self.theta.iter().any(|v| !v.is_finite()) {
            return Err(OptimError::Numerical(format!(
                "non-finite parameters at generation {}",
                self.generation
            )));
        }
        self.std = (self.std * self.options.decay).max(self.options.min_std);
        self.generation += 1;
        Ok(())
    }

    /// Current parameters.
    pub fn mean(&self) -> &[f64] {
        &self.theta
    }

    /// Current exploration standard deviation.
    pub fn sigma(&self) -> f64 {
        self.std
    }

    /// Completed updates.
    pub fn generation(&self) -> usize {
        self.generation
    }

    /// Rollouts told.
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pibb::{CovarianceUpdate, Pibb, PibbOptions};

    #[test]
    fn with_one_hot_bases_and_a_terminal_cost_pi2_equals_the_pibb_mean_update() {
        // 2 dims × 4 bases; 8 steps, each activating one basis fully
        let theta0: Vec<f64> = (0..8).map(|i| i as f64 * 0.1).collect();
        let mut pi2 = Pi2::new(
            &theta0,
            2,
            0.3,
            Pi2Options {
                population: 6,
                ..Default::default()
            },
        )
        .unwrap();
        let samples = pi2.ask();
        let cost = |x: &[f64]| x.iter().map(|v| (v - 1.0).powi(2)).sum::<f64>();
        let n = 8;
        let activations: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..4).map(|j| if j == i / 2 { 1.0 } else { 0.0 }).collect())
            .collect();
        let costs: Vec<Vec<f64>> = samples
            .iter()
            .map(|x| {
                (0..n)
                    .map(|i| if i == n - 1 { cost(x) } else { 0.0 })
                    .collect()
            })
            .collect();
        pi2.tell(&costs, &activations).unwrap();
        let j: Vec<f64> = samples.iter().map(|x| cost(x)).collect();
        let w = cost_weights(&j, 10.0);
        for (d, t) in pi2.mean().iter().enumerate() {
            let expected: f64 = w.iter().zip(&samples).map(|(wk, x)| wk * x[d]).sum();
            assert!((t - expected).abs() < 1e-12, "{d}: {t} vs {expected}");
        }
        // and PI^BB's update on the same samples gives the same mean
        let mut pibb = Pibb::new(
            &theta0,
            0.3,
            PibbOptions {
                population: 6,
                covariance: CovarianceUpdate::Fixed,
                ..Default::default()
            },
        )
        .unwrap();
        pibb.update_distribution(&samples, &j).unwrap();
        for (a, b) in pibb.mean().iter().zip(pi2.mean()) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn pi2_descends_a_quadratic_with_gaussian_bases() {
        let n_basis = 6;
        let n = 40;
        let activations: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                let g: Vec<f64> = (0..n_basis)
                    .map(|j| (-30.0 * (s - j as f64 / (n_basis - 1) as f64).powi(2)).exp())
                    .collect();
                let sum: f64 = g.iter().sum();
                g.into_iter().map(|x| x / sum).collect()
            })
            .collect();
        let target: Vec<f64> = (0..n_basis).map(|j| (j as f64).sin()).collect();
        let mut pi2 = Pi2::new(
            &vec![0.0; n_basis],
            1,
            0.5,
            Pi2Options {
                population: 10,
                decay: 0.97,
                ..Default::default()
            },
        )
        .unwrap();
        let cost_of = |x: &[f64]| -> Vec<f64> {
            // per-step cost: squared error of the trajectory value g_i·x against g_i·target
            activations
                .iter()
                .map(|g| {
                    let v: f64 = g.iter().zip(x).map(|(a, b)| a * b).sum();
                    let t: f64 = g.iter().zip(&target).map(|(a, b)| a * b).sum();
                    (v - t).powi(2)
                })
                .collect()
        };
        let start: f64 = cost_of(pi2.mean()).iter().sum();
        for _ in 0..150 {
            let xs = pi2.ask();
            let costs: Vec<Vec<f64>> = xs.iter().map(|x| cost_of(x)).collect();
            pi2.tell(&costs, &activations).unwrap();
        }
        let end: f64 = cost_of(pi2.mean()).iter().sum();
        assert!(end < 1e-2 * start, "{start} -> {end}");
    }
}
