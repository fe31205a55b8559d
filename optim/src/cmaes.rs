//! CMA-ES with pycma's current default parameters, as an ask/tell state machine.
//!
//! Sources of the equations (N. Hansen, "The CMA Evolution Strategy: A Tutorial",
//! arXiv:1604.00772, 2016, referred to as \[T\]; and pycma 4.x, `cma/evolution_strategy.py`, \[P\]):
//!
//! - λ = 4 + ⌊3 ln n⌋, μ = ⌊λ/2⌋, w'_i = ln((λ+1)/2) − ln i, i = 1..λ  (\[T\] eq. 48–49).
//! - Positive weights normalised to sum 1, μ_eff = (Σw⁺)²/Σ(w⁺)²; negative weights (active CMA)
//!   scaled by min(1 + c1/c_μ, 1 + 2μ⁻_eff/(μ_eff + 2), (1 − c1 − c_μ)/(n c_μ)) / Σ|w⁻|  (\[T\] eq. 50–53).
//! - c_c = (4 + μ_eff/n)/(n + 4 + 2μ_eff/n)  (\[T\] eq. 56).
//! - c1 = 2/((n + 1.3)² + μ_eff) · min(1, λ/6)  (\[T\] eq. 57, the factor from \[P\]).
//! - c_μ = min(1 − c1, 2(0.25 + μ_eff + 1/μ_eff − 2)/((n + 2)² + μ_eff))  (\[P\]; \[T\] eq. 58 has
//!   μ_eff − 2 + 1/μ_eff).
//! - c_σ = (μ_eff + 2)/(n + μ_eff + 3)  (\[P\]; \[T\] eq. 55 has n + μ_eff + 5).
//! - d_σ = 1 + 2 max(0, √((μ_eff − 1)/(n + 1)) − 1) + c_σ  (\[T\] eq. 55).
//! - h_σ = 1 iff ‖p_σ‖²/(1 − (1 − c_σ)^{2(g+1)})/n < 2 + 4/(n + 1)  (\[P\]).
//! - Mean, paths and covariance (\[T\] eq. 41–47, with w°_i = w_i · n/‖C^{-1/2} y_i‖² for w_i < 0):
//!   C ← (1 + c1 δ(h_σ) − c1 − c_μ Σw) C + c1 p_c p_cᵀ + c_μ Σ w°_i y_i y_iᵀ.
//! - σ ← σ · exp(clip((c_σ/d_σ)(‖p_σ‖/E‖N(0, I)‖ − 1), −1, 1))  (\[T\] eq. 44, the clip from \[P\]).
//! - The eigendecomposition of C is lazy: redone once 1/((c1 + c_μ) n 10) iterations have passed
//!   since the last one (\[T\] B.2, pycma's `lazy_update_gap` of its `GaussFullSampler`), times
//!   `CmaOptions::eigen_gap_factor` (1 by default). A larger factor is cheaper for large n but
//!   changes the search: with 5× the gap, 8 of 60 Rosenbrock-10D runs end in the local optimum
//!   instead of 1 of 60 (pycma: 1 of 60).
//! - `CmaOptions::decomposition = Decomposition::Cholesky` (not pycma's; opt-in) factors C = L Lᵀ
//!   at the same lazy gap instead, samples L z and whitens the σ path with L⁻¹ (Krause, Arbonès &
//!   Igel, NIPS 2016). Cheaper for large n; same evaluation counts on the BBOB tests, a slightly
//!   higher rate of Rosenbrock's local optimum (README).
//! - Bounds are handled by pycma's default, a transformation into the box (`BoundTransform`):
//!   the search runs unbounded and each candidate is mapped into [lb, ub] by a periodic,
//!   piecewise quadratic/linear map (see [`BoxTransform`]).
//!
//! NaN objective values follow [`NanPolicy`]: by default `tell` refuses them with an error.
//! `ParamSet::Tutorial` gives \[T\]'s values for c_μ and c_σ (and no λ/6 factor on c1).

use crate::error::{OptimError, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Which published parameter set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParamSet {
    /// pycma's production defaults.
    Pycma,
    /// Hansen's tutorial (arXiv:1604.00772).
    Tutorial,
}

/// The strategy parameters for dimension n and population size λ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Dimension.
    pub n: usize,
    /// Population size.
    pub lambda: usize,
    /// Parent number.
    pub mu: usize,
    /// Recombination weights (λ of them; the last λ − μ negative).
    pub weights: Vec<f64>,
    /// Variance-effective selection mass.
    pub mu_eff: f64,
    /// Rank-one learning rate.
    pub c1: f64,
    /// Rank-μ learning rate.
    pub c_mu: f64,
    /// Step-size path learning rate.
    pub c_sigma: f64,
    /// Step-size damping.
    pub d_sigma: f64,
    /// Covariance path learning rate.
    pub c_c: f64,
    /// E‖N(0, I)‖.
    pub chi_n: f64,
}

impl Params {
    /// Parameters with the default λ = 4 + ⌊3 ln n⌋.
    pub fn new(n: usize, set: ParamSet) -> Self {
        Self::with_lambda(n, 4 + (3.0 * (n as f64).ln()).floor() as usize, set)
    }

    /// Parameters for a given λ (≥ 2).
    pub fn with_lambda(n: usize, lambda: usize, set: ParamSet) -> Self {
        let nf = n as f64;
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=lambda)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let pos_sum: f64 = raw.iter().filter(|w| **w > 0.0).sum();
        let pos_sq: f64 = raw.iter().filter(|w| **w > 0.0).map(|w| w * w).sum();
        let mu_eff = pos_sum * pos_sum / pos_sq;
        let neg_sum: f64 = raw.iter().filter(|w| **w < 0.0).map(|w| -w).sum();
        let neg_sq: f64 = raw.iter().filter(|w| **w < 0.0).map(|w| w * w).sum();
        let mu_eff_neg = if neg_sq > 0.0 {
            neg_sum * neg_sum / neg_sq
        } else {
            0.0
        };
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let (c1, c_mu, c_sigma) = match set {
            ParamSet::Pycma => {
                let c1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff) * (lambda as f64 / 6.0).min(1.0);
                let c_mu = (1.0 - c1).min(
                    2.0 * (0.25 + mu_eff + 1.0 / mu_eff - 2.0) / ((nf + 2.0).powi(2) + mu_eff),
                );
                (c1, c_mu, (mu_eff + 2.0) / (nf + mu_eff + 3.0))
            }
            ParamSet::Tutorial => {
                let c1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
                let c_mu = (1.0 - c1)
                    .min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
                (c1, c_mu, (mu_eff + 2.0) / (nf + mu_eff + 5.0))
            }
        };
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let alpha_mu = 1.0 + c1 / c_mu;
        let alpha_mu_eff = 1.0 + 2.0 * mu_eff_neg / (mu_eff + 2.0);
        let alpha_posdef = (1.0 - c1 - c_mu) / (nf * c_mu);
        let neg_scale = alpha_mu.min(alpha_mu_eff).min(alpha_posdef);
        let weights = raw
            .iter()
            .map(|w| {
                if *w >= 0.0 {
                    w / pos_sum
                } else {
                    neg_scale * w / neg_sum
                }
            })
            .collect();
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Params {
            n,
            lambda,
            mu,
            weights,
            mu_eff,
            c1,
            c_mu,
            c_sigma,
            d_sigma,
            c_c,
            chi_n,
        }
    }
}

/// What to do with a NaN objective value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NanPolicy {
    /// `tell` returns [`OptimError::NanFitness`] (the default).
    #[default]
    Error,
    /// A NaN ranks below every finite value; the count is kept in `nan_count`.
    Worst,
}

/// Box constraints handled by pycma's transformation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxTransform {
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl BoxTransform {
    /// Bounds per coordinate (lower < upper, both finite).
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Result<Self> {
        if lower.len() != upper.len() {
            return Err(OptimError::InvalidArgument(
                "lower and upper bounds differ in length".into(),
            ));
        }
        for (i, (l, u)) in lower.iter().zip(&upper).enumerate() {
            if !(l.is_finite() && u.is_finite()) || l >= u {
                return Err(OptimError::InvalidArgument(format!(
                    "bounds of coordinate {i} are inverted or not finite: [{l}, {u}]"
                )));
            }
        }
        Ok(BoxTransform { lower, upper })
    }

    /// Maps an unbounded point into the box: identity in the interior, quadratic within a margin
    /// a = min((ub − lb)/20, (1 + |bound|)/20) of each bound, periodic (reflecting) outside.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(&v, (&lb, &ub))| {
                let al = ((ub - lb) / 20.0).min((1.0 + lb.abs()) / 20.0);
                let au = ((ub - lb) / 20.0).min((1.0 + ub.abs()) / 20.0);
                // shift into the period [lb − 2al, ub + 2au), of length 2(ub − lb + al + au)
                let (lo, hi) = (
                    lb - 2.0 * al - (ub - lb) / 2.0,
                    ub + 2.0 * au + (ub - lb) / 2.0,
                );
                let mut y = v;
                if y < lb - al || y > ub + au {
                    let r = 2.0 * (ub - lb + al + au);
                    y -= r * ((y - lo) / r).floor();
                    if y > ub + au {
                        y -= 2.0 * (y - ub - au);
                    }
                    if y < lb - al {
                        y += 2.0 * (lb - al - y);
                    }
                    let _ = hi;
                }
                if y < lb + al {
                    y = lb + (y - (lb - al)).powi(2) / (4.0 * al);
                } else if y > ub - au {
                    y = ub - (y - (ub + au)).powi(2) / (4.0 * au);
                }
                y.clamp(lb, ub)
            })
            .collect()
    }
}

/// Options of a CMA-ES run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CmaOptions {
    /// Parameter set.
    pub params: ParamSet,
    /// Population size; `None` = 4 + ⌊3 ln n⌋.
    pub lambda: Option<usize>,
    /// Box constraints, if any.
    pub bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Stop when the recent best and current values span less than this.
    pub tolfun: f64,
    /// Stop when every coordinate's standard deviation and p_c are below this.
    pub tolx: f64,
    /// Stop when the condition number of C exceeds this.
    pub tol_condition: f64,
    /// Stop after this many evaluations.
    pub max_fevals: Option<usize>,
    /// Stop when a value ≤ this is found.
    pub ftarget: Option<f64>,
    /// NaN policy.
    pub nan_policy: NanPolicy,
    /// Multiplier of the lazy eigendecomposition gap (1 = pycma's).
    pub eigen_gap_factor: f64,
    /// How C is factored for sampling and for the σ path (pycma's eigendecomposition by default).
    #[serde(default)]
    pub decomposition: Decomposition,
    /// RNG seed.
    pub seed: u64,
}

impl Default for CmaOptions {
    fn default() -> Self {
        CmaOptions {
            params: ParamSet::Pycma,
            lambda: None,
            bounds: None,
            tolfun: 1e-11,
            tolx: 1e-11,
            tol_condition: 1e14,
            max_fevals: None,
            ftarget: None,
            nan_policy: NanPolicy::Error,
            eigen_gap_factor: 1.0,
            decomposition: Decomposition::Eigen,
            seed: 1,
        }
    }
}

/// How the covariance matrix is factored, at the same lazy gap either way.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decomposition {
    /// pycma's: C = B D² Bᵀ; samples B D z, and C^{-1/2} = B D⁻¹ Bᵀ whitens the σ path.
    #[default]
    Eigen,
    /// C = L Lᵀ (Cholesky): samples L z, and L⁻¹ whitens the σ path in place of C^{-1/2}
    /// (Krause, Arbonès & Igel, NIPS 2016, show the search behaves the same). L⁻¹y and C^{-1/2}y
    /// have the same norm, so the negative weights' rescaling and h_σ are unchanged; the samples
    /// have the same distribution, not the same values. The factorisation costs about a sixth of
    /// an eigendecomposition (n³/3 flops). The condition number for the stopping test comes from
    /// the eigenvalues alone, every [`CONDITION_EVERY`]-th factorisation; a C that is not
    /// numerically positive definite is repaired as in the eigen mode (eigenvalues floored).
    Cholesky,
}

/// In the Cholesky mode, the eigenvalues (for the condition number) are recomputed at every
/// this-many-th factorisation.
pub const CONDITION_EVERY: usize = 25;

fn one() -> f64 {
    1.0
}

/// Why a run stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The target value was reached.
    Ftarget,
    /// The function values stopped changing.
    Tolfun,
    /// The search distribution became tiny.
    Tolx,
    /// No improvement of the median over a long stretch.
    Stagnation,
    /// The evaluation budget is spent.
    MaxFevals,
    /// C became too ill-conditioned.
    ConditionCov,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self {
            StopReason::Ftarget => "ftarget reached",
            StopReason::Tolfun => "tolfun: function values stopped changing",
            StopReason::Tolx => "tolx: step sizes below tolerance",
            StopReason::Stagnation => "stagnation of the median",
            StopReason::MaxFevals => "maxfevals: budget spent",
            StopReason::ConditionCov => "condition number of C too large",
        };
        f.write_str(s)
    }
}

/// The full, serialisable state of a CMA-ES run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CmaEs {
    /// Strategy parameters.
    pub params: Params,
    /// Options.
    pub options: CmaOptions,
    mean: DVector<f64>,
    sigma: f64,
    cov: DMatrix<f64>,
    b: DMatrix<f64>,
    d: DVector<f64>,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    rng: ChaCha8Rng,
    generation: usize,
    evaluations: usize,
    eigen_evals: usize,
    /// Condition number of C at the last factorisation (eigenvalue ratio).
    #[serde(default = "one")]
    condition: f64,
    /// Factorisations done (the Cholesky mode's condition schedule).
    #[serde(default)]
    factorisations: usize,
    pending: Option<Vec<DVector<f64>>>,
    pending_z: Option<DMatrix<f64>>,
    transform: Option<BoxTransform>,
    best_x: Vec<f64>,
    #[serde(with = "crate::serde_f64")]
    best_f: f64,
    best_history: Vec<f64>,
    median_history: Vec<f64>,
    recent: Vec<f64>,
    /// NaN values seen under [`NanPolicy::Worst`].
    pub nan_count: usize,
    stop: Option<StopReason>,
}

fn finite_vec(name: &str, v: &[f64]) -> Result<()> {
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(OptimError::InvalidArgument(format!(
            "{name}[{i}] is {}",
            v[i]
        )));
    }
    Ok(())
}

impl CmaEs {
    /// Starts at `x0` with step size `sigma0`.
    pub fn new(x0: &[f64], sigma0: f64, options: CmaOptions) -> Result<Self> {
        let n = x0.len();
        if n == 0 {
            return Err(OptimError::InvalidArgument(
                "dimension n must be ≥ 1 (x0 is empty)".into(),
            ));
        }
        finite_vec("x0", x0)?;
        if !(sigma0.is_finite() && sigma0 > 0.0) {
            return Err(OptimError::InvalidArgument(format!(
                "sigma0 must be positive and finite, got {sigma0}"
            )));
        }
        let lambda = options
            .lambda
            .unwrap_or(4 + (3.0 * (n as f64).ln()).floor() as usize);
        if lambda < 2 {
            return Err(OptimError::InvalidArgument(format!(
                "population size must be ≥ 2, got {lambda}"
            )));
        }
        if !(options.eigen_gap_factor.is_finite() && options.eigen_gap_factor >= 0.0) {
            return Err(OptimError::InvalidArgument(format!(
                "eigen_gap_factor must be ≥ 0, got {}",
                options.eigen_gap_factor
            )));
        }
        let transform = match &options.bounds {
            Some((l, u)) => {
                if l.len() != n || u.len() != n {
                    return Err(OptimError::InvalidArgument(format!(
                        "bounds must have {n} entries"
                    )));
                }
                Some(BoxTransform::new(l.clone(), u.clone())?)
            }
            None => None,
        };
        let params = Params::with_lambda(n, lambda, options.params);
        Ok(CmaEs {
            rng: ChaCha8Rng::seed_from_u64(options.seed),
            params,
            options,
            mean: DVector::from_column_slice(x0),
            sigma: sigma0,
            cov: DMatrix::identity(n, n),
            b: DMatrix::identity(n, n),
            d: DVector::from_element(n, 1.0),
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            generation: 0,
            evaluations: 0,
            eigen_evals: 0,
            condition: 1.0,
            factorisations: 0,
            pending: None,
            pending_z: None,
            transform,
            best_x: x0.to_vec(),
            best_f: f64::INFINITY,
            best_history: Vec::new(),
            median_history: Vec::new(),
            recent: Vec::new(),
            nan_count: 0,
            stop: None,
        })
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.params.n
    }

    /// Samples λ candidates (mapped into the bounds if any). Asking again before `tell` returns
    /// the same candidates.
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        if self.pending.is_none() {
            let (n, lambda) = (self.params.n, self.params.lambda);
            // Y = B·diag(D)·Z in one product, X = m + σY
            let z = DMatrix::from_fn(n, lambda, |_, _| StandardNormal.sample(&mut self.rng));
            let mut y = z.clone();
            for (mut row, d) in y.row_iter_mut().zip(self.d.iter()) {
                row *= *d;
            }
            let y = &self.b * y;
            let genotypes: Vec<DVector<f64>> = y
                .column_iter()
                .map(|c| &self.mean + c * self.sigma)
                .collect();
            self.pending_z = Some(z);
            self.pending = Some(genotypes);
        }
        self.pending
            .as_ref()
            .expect("set above")
            .iter()
            .map(|g| self.phenotype(g))
            .collect()
    }

    fn phenotype(&self, g: &DVector<f64>) -> Vec<f64> {
        match &self.transform {
            Some(t) => t.apply(g.as_slice()),
            None => g.iter().copied().collect(),
        }
    }

    /// Gives the objective values of the last `ask`, in its order, and updates the distribution.
    pub fn tell(&mut self, values: &[f64]) -> Result<()> {
        let genotypes = self.pending.take().ok_or(OptimError::NoPendingAsk)?;
        let p = self.params.clone();
        if values.len() != p.lambda {
            let expected = p.lambda;
            self.pending = Some(genotypes);
            return Err(OptimError::WrongCount {
                expected,
                got: values.len(),
            });
        }
        let mut f = values.to_vec();
        for (i, v) in f.iter_mut().enumerate() {
            if v.is_nan() {
                match self.options.nan_policy {
                    NanPolicy::Error => {
                        self.pending = Some(genotypes);
                        return Err(OptimError::NanFitness {
                            index: i,
                            generation: self.generation,
                        });
                    }
                    NanPolicy::Worst => {
                        self.nan_count += 1;
                        *v = f64::MAX; // ranks below every finite value; stays serialisable
                    }
                }
            }
        }
        let mut order: Vec<usize> = (0..p.lambda).collect();
        order.sort_by(|&a, &b| f[a].total_cmp(&f[b]).then(a.cmp(&b)));
        self.evaluations += p.lambda;
        if f[order[0]] < self.best_f {
            self.best_f = f[order[0]];
            self.best_x = self.phenotype(&genotypes[order[0]]);
        }
        let n = p.n as f64;
        let old_mean = self.mean.clone();
        // sorted steps as columns of an n×λ matrix
        let mut ys = DMatrix::zeros(p.n, p.lambda);
        for (col, &i) in order.iter().enumerate() {
            ys.set_column(col, &((&genotypes[i] - &old_mean) / self.sigma));
        }
        let w = DVector::from_column_slice(&p.weights);
        let mut w_pos = w.clone();
        w_pos.iter_mut().skip(p.mu).for_each(|v| *v = 0.0);
        let y_w = &ys * &w_pos;
        self.mean = &old_mean + &y_w * self.sigma;
        // y_k = B D z_k, so D^{-1} Bᵀ y_k = z_k: C^{-1/2} y = B z and ‖C^{-1/2} y‖ = ‖z‖
        let z_all = self.pending_z.take().expect("stored with the genotypes");
        let mut bty = DMatrix::zeros(p.n, p.lambda);
        for (col, &i) in order.iter().enumerate() {
            bty.set_column(col, &z_all.column(i));
        }
        // whitened weighted step: C^{-1/2} y_w = B z_w, or L⁻¹ y_w = z_w in the Cholesky mode
        let c_inv_sqrt_yw = match self.options.decomposition {
            Decomposition::Eigen => &self.b * (&bty * &w_pos),
            Decomposition::Cholesky => &bty * &w_pos,
        };
        let cs = p.c_sigma;
        self.p_sigma =
            &self.p_sigma * (1.0 - cs) + c_inv_sqrt_yw * (cs * (2.0 - cs) * p.mu_eff).sqrt();
        let g = (self.generation + 1) as f64;
        let ps2 = self.p_sigma.norm_squared();
        let h_sigma = ps2 / (1.0 - (1.0 - cs).powf(2.0 * g)) / n < 2.0 + 4.0 / (n + 1.0);
        let hs = if h_sigma { 1.0 } else { 0.0 };
        let cc = p.c_c;
        self.p_c = &self.p_c * (1.0 - cc) + &y_w * (hs * (cc * (2.0 - cc) * p.mu_eff).sqrt());
        let delta_h = (1.0 - hs) * cc * (2.0 - cc);
        let w_sum: f64 = p.weights.iter().sum();
        // w°: negative weights rescaled by n/‖C^{-1/2} y‖²
        let mut scaled = ys.clone();
        for (k, mut col) in scaled.column_iter_mut().enumerate() {
            let wk = p.weights[k];
            let wo = if wk >= 0.0 {
                wk
            } else {
                wk * n / bty.column(k).norm_squared().max(1e-300)
            };
            col *= wo;
        }
        self.cov *= 1.0 + p.c1 * delta_h - p.c1 - p.c_mu * w_sum;
        self.cov.ger(p.c1, &self.p_c, &self.p_c, 1.0);
        self.cov.gemm(p.c_mu, &scaled, &ys.transpose(), 1.0);
        let step = (cs / p.d_sigma * (self.p_sigma.norm() / p.chi_n - 1.0)).clamp(-1.0, 1.0);
        self.sigma *= step.exp();
        // C itself is checked at every eigendecomposition (before any sample is drawn from it)
        if !self.sigma.is_finite()
            || self.mean.iter().any(|v| !v.is_finite())
            || self.p_c.iter().any(|v| !v.is_finite())
        {
            return Err(OptimError::Numerical(format!(
                "non-finite state at generation {} (σ = {})",
                self.generation, self.sigma
            )));
        }
        self.generation += 1;
        // lazy eigendecomposition (or Cholesky factorisation)
        let gap_iterations = self.options.eigen_gap_factor / ((p.c1 + p.c_mu) * n * 10.0);
        let iterations_since = (self.evaluations - self.eigen_evals) / p.lambda;
        if iterations_since as f64 >= gap_iterations {
            self.update_factorisation()?;
        }
        // bookkeeping for the stopping criteria
        let mut sorted = f.clone();
        sorted.sort_by(f64::total_cmp);
        self.best_history.push(sorted[0]);
        self.median_history.push(sorted[sorted.len() / 2]);
        self.recent = sorted;
        self.stop = self.check_stop();
        Ok(())
    }

    #[inline(never)]
    fn update_factorisation(&mut self) -> Result<()> {
        if self.cov.iter().any(|v| !v.is_finite()) {
            return Err(OptimError::Numerical(format!(
                "covariance is not finite at generation {}",
                self.generation
            )));
        }
        self.cov = (&self.cov + self.cov.transpose()) * 0.5;
        self.factorisations += 1;
        self.eigen_evals = self.evaluations;
        if self.options.decomposition == Decomposition::Cholesky {
            if (self.factorisations - 1).is_multiple_of(CONDITION_EVERY) {
                let vals = self.cov.clone().symmetric_eigenvalues();
                let (min, max) = (vals.min(), vals.max());
                if !min.is_finite() || !max.is_finite() {
                    return Err(OptimError::Numerical(
                        "covariance eigenvalues are not finite".into(),
                    ));
                }
                self.condition = max / min.max(max * 1e-20);
            }
            let ch = match self.cov.clone().cholesky() {
                Some(ch) => ch,
                None => {
                    // not numerically positive definite: floor the eigenvalues, factor again
                    let (vectors, vals) = self.floored_eigen()?;
                    self.cov = &vectors * DMatrix::from_diagonal(&vals) * vectors.transpose();
                    self.condition = vals.max() / vals.min();
                    self.cov.clone().cholesky().ok_or_else(|| {
                        OptimError::Numerical(
                            "covariance has no Cholesky factor after repair".into(),
                        )
                    })?
                }
            };
            self.b = ch.l();
            self.d = DVector::from_element(self.params.n, 1.0);
            return Ok(());
        }
        let (vectors, vals) = self.floored_eigen()?;
        self.b = vectors;
        self.d = vals.map(f64::sqrt);
        self.condition = (self.d.max() / self.d.min()).powi(2);
        Ok(())
    }

    /// Eigenvectors and eigenvalues of C, the eigenvalues floored at max·1e-20 (C itself is
    /// rebuilt from them when the floor was hit, so that it stays numerically positive definite).
    fn floored_eigen(&mut self) -> Result<(DMatrix<f64>, DVector<f64>)> {
        let eig = self.cov.clone().symmetric_eigen();
        let min = eig.eigenvalues.min();
        if !min.is_finite() || eig.eigenvalues.iter().any(|v| !v.is_finite()) {
            return Err(OptimError::Numerical(
                "covariance eigenvalues are not finite".into(),
            ));
        }
        let max = eig.eigenvalues.max();
        let floor = max * 1e-20;
        let vals = eig.eigenvalues.map(|v| v.max(floor));
        if min < floor {
            self.cov =
                &eig.eigenvectors * DMatrix::from_diagonal(&vals) * eig.eigenvectors.transpose();
        }
        Ok((eig.eigenvectors, vals))
    }

    fn check_stop(&self) -> Option<StopReason> {
        let p = &self.params;
        let n = p.n as f64;
        if let Some(t) = self.options.ftarget {
            if self.best_f <= t {
                return Some(StopReason::Ftarget);
            }
        }
        if let Some(m) = self.options.max_fevals {
            if self.evaluations >= m {
                return Some(StopReason::MaxFevals);
            }
        }
        let hist = 10 + (30.0 * n / p.lambda as f64).ceil() as usize;
        if self.best_history.len() >= hist {
            let recent = &self.best_history[self.best_history.len() - hist..];
            let (lo, hi) = recent
                .iter()
                .chain(self.recent.iter())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(*v), b.max(*v))
                });
            if hi - lo < self.options.tolfun {
                return Some(StopReason::Tolfun);
            }
        }
        let sd_max = (0..p.n)
            .map(|i| self.cov[(i, i)].sqrt())
            .fold(0.0, f64::max)
            * self.sigma;
        let pc_max = self.p_c.amax() * self.sigma;
        if sd_max < self.options.tolx && pc_max < self.options.tolx {
            return Some(StopReason::Tolx);
        }
        if self.condition() > self.options.tol_condition {
            return Some(StopReason::ConditionCov);
        }
        // stagnation (pycma's tolstagnation): the median of the last 20 % of the best and median
        // histories no better than that of the first 20 % of the last window
        let window = (100.0 + 100.0 * n.powf(1.5) / p.lambda as f64) as usize;
        let g = self.best_history.len();
        if g > window {
            let k = (0.2 * window as f64).max(20.0) as usize;
            let med = |v: &[f64]| {
                let mut s = v.to_vec();
                s.sort_by(f64::total_cmp);
                s[s.len() / 2]
            };
            let early_b = med(&self.best_history[g - window..g - window + k]);
            let late_b = med(&self.best_history[g - k..]);
            let early_m = med(&self.median_history[g - window..g - window + k]);
            let late_m = med(&self.median_history[g - k..]);
            if late_b >= early_b && late_m >= early_m {
                return Some(StopReason::Stagnation);
            }
        }
        None
    }

    /// Why the run stopped, if it did.
    pub fn stop(&self) -> Option<&StopReason> {
        self.stop.as_ref()
    }

    /// Best solution seen and its value.
    pub fn best(&self) -> (&[f64], f64) {
        (&self.best_x, self.best_f)
    }

    /// Current mean (in the bounds if any).
    pub fn mean(&self) -> Vec<f64> {
        self.phenotype(&self.mean)
    }

    /// Current step size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Completed generations.
    pub fn generation(&self) -> usize {
        self.generation
    }

    /// Evaluations told so far.
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }

    /// Condition number of C.
    pub fn condition(&self) -> f64 {
        self.condition
    }
}

/// Outcome of [`minimize`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MinimizeResult {
    /// Best solution.
    pub x: Vec<f64>,
    /// Its value.
    pub f: f64,
    /// Evaluations used (all restarts).
    pub evaluations: usize,
    /// Stop reason of the last run.
    pub stop: StopReason,
    /// Restarts performed.
    pub restarts: usize,
}

/// Restart strategy of [`minimize`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Restarts {
    /// One run.
    None,
    /// IPOP: restart with a doubled population until the budget is spent or the target met.
    Ipop(usize),
    /// BIPOP: alternate IPOP regimes with small-population runs of random σ (Hansen 2009).
    Bipop(usize),
}

/// Minimises `f` from `x0` with step size `sigma0`, with optional restarts.
pub fn minimize(
    mut f: impl FnMut(&[f64]) -> f64,
    x0: &[f64],
    sigma0: f64,
    options: CmaOptions,
    restarts: Restarts,
) -> Result<MinimizeResult> {
    let max_restarts = match restarts {
        Restarts::None => 0,
        Restarts::Ipop(k) | Restarts::Bipop(k) => k,
    };
    let default_lambda = options
        .lambda
        .unwrap_or(4 + (3.0 * (x0.len() as f64).ln()).floor() as usize);
    let mut best: Option<(Vec<f64>, f64)> = None;
    let mut evals = 0;
    let mut large_lambda = default_lambda;
    let mut large_budget = 0usize;
    let mut small_budget = 0usize;
    let mut seed_rng = ChaCha8Rng::seed_from_u64(options.seed ^ 0x5EED);
    let mut last_stop = StopReason::MaxFevals;
    for r in 0..=max_restarts {
        let mut opts = options.clone();
        opts.seed = crate::seed::mix64(options.seed.wrapping_add(r as u64));
        let mut s0 = sigma0;
        let small = matches!(restarts, Restarts::Bipop(_)) && r > 0 && small_budget < large_budget;
        if r > 0 {
            if small {
                let u: f64 = rand::Rng::random(&mut seed_rng);
                let v: f64 = rand::Rng::random(&mut seed_rng);
                let lam = (default_lambda as f64
                    * (0.5 * large_lambda as f64 / default_lambda as f64).powf(u * u))
                .floor() as usize;
                opts.lambda = Some(lam.max(default_lambda));
                s0 = sigma0 * 10f64.powf(-2.0 * v);
            } else {
                large_lambda *= 2;
                opts.lambda = Some(large_lambda);
            }
        }
        if let Some(m) = options.max_fevals {
            if evals >= m {
                break;
            }
            opts.max_fevals = Some(m - evals);
        }
        let mut es = CmaEs::new(x0, s0, opts)?;
        while es.stop().is_none() {
            let xs = es.ask();
            let vals: Vec<f64> = xs.iter().map(|x| f(x)).collect();
            es.tell(&vals)?;
        }
        let used = es.evaluations();
        evals += used;
        if small {
            small_budget += used;
        } else {
            large_budget += used;
        }
        let (bx, bf) = es.best();
        if best.as_ref().is_none_or(|b| bf < b.1) {
            best = Some((bx.to_vec(), bf));
        }
        last_stop = es.stop().cloned().expect("loop ended on a stop");
        if matches!(last_stop, StopReason::Ftarget | StopReason::MaxFevals) {
            let (x, f) = best.expect("at least one run");
            return Ok(MinimizeResult {
                x,
                f,
                evaluations: evals,
                stop: last_stop,
                restarts: r,
            });
        }
    }
    let (x, f) = best.expect("at least one run");
    Ok(MinimizeResult {
        x,
        f,
        evaluations: evals,
        stop: last_stop,
        restarts: max_restarts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        // "to 6 digits": relative 5e-6 against a reference printed with 6 significant digits
        (a - b).abs() <= 5e-6 * b.abs().max(1e-300)
    }

    #[test]
    fn pycma_parameters_match_the_reference_values() {
        for (n, lambda, mu_eff, c1, c_mu, c_sigma, d_sigma, c_c) in [
            (
                10, 10, 3.1673, 0.0152838, 0.0235518, 0.319614, 1.31961, 0.29499,
            ),
            (
                20, 12, 3.72946, 0.00437235, 0.00921656, 0.21435, 1.21435, 0.171767,
            ),
            (
                100,
                17,
                5.09619,
                0.000194803,
                0.000680638,
                0.065647,
                1.06565,
                0.0389134,
            ),
        ] {
            let p = Params::new(n, ParamSet::Pycma);
            assert_eq!(p.lambda, lambda);
            assert!(close(p.mu_eff, mu_eff), "n={n} mu_eff {}", p.mu_eff);
            assert!(close(p.c1, c1), "n={n} c1 {}", p.c1);
            assert!(close(p.c_mu, c_mu), "n={n} c_mu {}", p.c_mu);
            assert!(close(p.c_sigma, c_sigma), "n={n} c_sigma {}", p.c_sigma);
            assert!(close(p.d_sigma, d_sigma), "n={n} d_sigma {}", p.d_sigma);
            assert!(close(p.c_c, c_c), "n={n} c_c {}", p.c_c);
        }
        let p = Params::new(20, ParamSet::Pycma);
        assert!(close(p.weights[0], 0.402403));
        assert!(
            close(*p.weights.last().unwrap(), -0.415204),
            "{}",
            p.weights.last().unwrap()
        );
    }

    #[test]
    fn tutorial_parameters_match_the_reference_values() {
        for (n, c_mu, c_sigma, d_sigma) in [
            (10, 0.0201543, 0.284429, 1.28443),
            (20, 0.0081914, 0.199428, 1.19943),
            (100, 0.000632603, 0.0644544, 1.06445),
        ] {
            let p = Params::new(n, ParamSet::Tutorial);
            assert!(
                close(p.c_mu, c_mu) && close(p.c_sigma, c_sigma) && close(p.d_sigma, d_sigma),
                "n={n} {p:?}"
            );
        }
        let p = Params::new(20, ParamSet::Tutorial);
        assert!(close(*p.weights.last().unwrap(), -0.431924));
        // n = 4, the Rust crate `cmaes` 0.2.2 (tutorial form), to more digits
        let p = Params::new(4, ParamSet::Tutorial);
        for (a, b) in [
            (p.mu_eff, 2.6001788261131793),
            (p.c1, 0.06516742738228268),
            (p.c_sigma, 0.39656102677983807),
            (p.c_mu, 0.05102399983259446),
            (p.d_sigma, 1.396561026779838),
        ] {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn bad_arguments_are_errors() {
        let o = CmaOptions::default;
        assert!(CmaEs::new(&[], 1.0, o()).is_err());
        assert!(CmaEs::new(&[0.0; 3], 0.0, o()).is_err());
        assert!(CmaEs::new(&[0.0; 3], -1.0, o()).is_err());
        assert!(CmaEs::new(&[0.0, f64::NAN], 1.0, o())
            .unwrap_err()
            .to_string()
            .contains("x0[1]"));
        let inv = CmaOptions {
            bounds: Some((vec![0.0, 1.0], vec![1.0, 0.0])),
            ..o()
        };
        assert!(CmaEs::new(&[0.5, 0.5], 0.1, inv)
            .unwrap_err()
            .to_string()
            .contains("coordinate 1"));
    }

    #[test]
    fn nan_is_refused_by_default_and_ranked_last_when_asked() {
        let mut es = CmaEs::new(&[1.0; 4], 0.5, CmaOptions::default()).unwrap();
        let xs = es.ask();
        let mut v: Vec<f64> = xs.iter().map(|x| x.iter().map(|a| a * a).sum()).collect();
        v[2] = f64::NAN;
        let e = es.tell(&v).unwrap_err();
        assert!(matches!(e, OptimError::NanFitness { index: 2, .. }), "{e}");
        // still usable: the same candidates are pending
        assert_eq!(es.ask(), xs);
        let mut es = CmaEs::new(
            &[1.0; 4],
            0.5,
            CmaOptions {
                nan_policy: NanPolicy::Worst,
                ..Default::default()
            },
        )
        .unwrap();
        let _ = es.ask();
        es.tell(&v).unwrap();
        assert_eq!(es.nan_count, 1);
        assert!(es.best().1.is_finite());
    }

    /// On an ill-conditioned quadratic the Cholesky mode's factor reproduces C, its condition
    /// number is the eigenvalue ratio, and a run serialised mid-way continues identically.
    #[test]
    fn the_cholesky_factor_reproduces_c_and_a_restored_run_continues_identically() {
        let f = |x: &[f64]| -> f64 {
            x.iter()
                .enumerate()
                .map(|(i, v)| 10f64.powf(3.0 * i as f64 / 7.0) * v * v)
                .sum()
        };
        let opts = CmaOptions {
            decomposition: Decomposition::Cholesky,
            seed: 3,
            ..Default::default()
        };
        let mut es = CmaEs::new(&[1.0; 8], 0.5, opts).unwrap();
        let step = |es: &mut CmaEs| {
            let xs = es.ask();
            let v: Vec<f64> = xs.iter().map(|x| f(x)).collect();
            es.tell(&v).unwrap();
        };
        for _ in 0..60 {
            step(&mut es);
        }
        // L is the factor of C at the last factorisation: refactor now and compare
        es.update_factorisation().unwrap();
        let llt = &es.b * es.b.transpose();
        let err = (&llt - &es.cov).amax() / es.cov.amax();
        assert!(err < 1e-12, "L Lᵀ differs from C by {err:e} (relative)");
        assert!(es.b.upper_triangle().iter().enumerate().all(|(k, v)| {
            let (i, j) = (k % 8, k / 8);
            i == j || *v == 0.0
        }));
        let vals = es.cov.clone().symmetric_eigenvalues();
        let cond = vals.max() / vals.min();
        // the condition is refreshed every CONDITION_EVERY factorisations: force one
        es.factorisations = 0;
        es.update_factorisation().unwrap();
        assert!(
            (es.condition() / cond - 1.0).abs() < 1e-9,
            "{} vs {cond}",
            es.condition()
        );
        assert!(es.condition() > 10.0, "the run has learnt the scaling");
        let saved = serde_json::to_string(&es).unwrap();
        let mut copy: CmaEs = serde_json::from_str(&saved).unwrap();
        for _ in 0..40 {
            step(&mut es);
            step(&mut copy);
        }
        assert_eq!(es.best().1.to_bits(), copy.best().1.to_bits());
        assert_eq!(es.mean(), copy.mean());
    }

    #[test]
    fn wrong_number_of_values_is_an_error() {
        let mut es = CmaEs::new(&[1.0; 4], 0.5, CmaOptions::default()).unwrap();
        let xs = es.ask();
        assert!(matches!(
            es.tell(&vec![1.0; xs.len() - 1]),
            Err(OptimError::WrongCount { .. })
        ));
        assert!(CmaEs::new(&[1.0; 4], 0.5, CmaOptions::default())
            .unwrap()
            .tell(&[1.0])
            .is_err());
    }

    #[test]
    fn box_transform_keeps_candidates_inside_and_the_interior_unchanged() {
        let t = BoxTransform::new(vec![-1.0, 0.0], vec![1.0, 10.0]).unwrap();
        assert_eq!(t.apply(&[0.3, 5.0]), vec![0.3, 5.0]);
        for v in [-100.0, -3.3, -1.05, 1.02, 7.7, 1e6] {
            let y = t.apply(&[v, v]);
            assert!(
                (-1.0..=1.0).contains(&y[0]) && (0.0..=10.0).contains(&y[1]),
                "{v} -> {y:?}"
            );
        }
    }
}
