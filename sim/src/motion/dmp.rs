//! Dynamic Movement Primitives in the final form of Böckmann & Laue (RoboCup 2016).
//!
//! Per Cartesian dimension, with phase s, time constant τ (the duration) and moving target g_p:
//!
//! ```text
//! τ ṡ = −α_s s                                   (canonical system, s(0) = 1, s(τ) = s_end)
//! τ ż = α_z (β_z (g_p − y) + τ ġ_p − z) + τ² g̈_p + s f(s) A
//! τ ẏ = z                                        (so z = τ ẏ)
//! f(s) = Σ ψ_i(s) w_i / Σ ψ_i(s),  ψ_i(s) = exp(−h_i (s − c_i)²)
//! ```
//!
//! - α_s = −ln(s_end): the phase reaches `final_phase` at t = τ (the paper: 0.01, B-Human: 0.1).
//! - β_z = α_z / 4 (critical damping) unless set.
//! - Centres are evenly spaced in time, c_i = exp(−α_s i/(N−1)); widths h_i = −ln(overlap)/(c_{i+1} − c_i)²
//!   (the last one repeats the one before).
//! - g_p is the quintic from the start state (y0, ẏ0, ÿ0) at t = 0 to (g, ġ, 0) at t = τ; after τ it
//!   moves on with velocity ġ.
//! - A = (ġ_new − ẏ0)/(ġ_demo − ẏ0) scales the forcing term when the goal velocity changes; it is 1
//!   where the ratio is undefined (|ġ_demo − ẏ0| tiny).
//! - Goal, goal velocity and τ may change during execution: the target polynomial is re-planned from
//!   its current state over the remaining time, and z is rescaled with τ so that ẏ is continuous.
//!
//! Units are those of the data (the kick uses m, s).

use super::quintic::Quintic;
use crate::error::{Result, SimError};
use serde::{Deserialize, Serialize};

/// Integration scheme of [`DmpExecution`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Explicit Euler (B-Human's choice, with 4 substeps of the 10 ms cycle).
    Euler,
    /// Classical 4th-order Runge–Kutta (the default).
    Rk4,
}

/// Settings of a DMP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpSettings {
    /// Number of basis functions per dimension.
    pub n_weights: usize,
    /// Value of one basis function at the neighbouring centre.
    pub overlap: f64,
    /// Phase value at t = τ.
    pub final_phase: f64,
    /// α_z of the transformation system.
    pub alpha_z: f64,
    /// β_z; `None` means α_z/4 (critically damped).
    #[serde(default)]
    pub beta_z: Option<f64>,
    /// Control cycle at which the DMP is stepped, s.
    pub dt_s: f64,
    /// Integration substeps per cycle.
    pub substeps: usize,
    /// Integration scheme.
    pub integrator: Integrator,
    /// Ridge coefficient λ; `None` fits each weight by locally weighted regression (Schaal).
    #[serde(default)]
    pub ridge: Option<f64>,
}

impl Default for DmpSettings {
    /// The project's settings: 35 weights, overlap 0.15, final phase 0.01 (the paper), α_z = 25,
    /// RK4 with 4 substeps of 10 ms, and the ridge fit (λ = 1e-6), which reproduces the 2015 demo
    /// with 0.4 mm RMS where per-basis regression gives 1.7 mm.
    fn default() -> Self {
        DmpSettings {
            n_weights: 35,
            overlap: 0.15,
            final_phase: 0.01,
            alpha_z: 25.0,
            beta_z: None,
            dt_s: 0.01,
            substeps: 4,
            integrator: Integrator::Rk4,
            ridge: Some(1e-6),
        }
    }
}

impl DmpSettings {
    /// B-Human's 2015 kick settings: 35 weights, overlap 0.15, final phase 0.1, α_z = 25,
    /// explicit Euler with 4 substeps of the 10 ms cycle.
    pub fn bhuman_2015() -> Self {
        DmpSettings {
            final_phase: 0.1,
            integrator: Integrator::Euler,
            ridge: None,
            ..Default::default()
        }
    }

    /// β_z in use.
    pub fn beta(&self) -> f64 {
        self.beta_z.unwrap_or(self.alpha_z / 4.0)
    }

    /// α_s in use.
    pub fn alpha_s(&self) -> f64 {
        -self.final_phase.ln()
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(SimError::InvalidInput(format!("DMP settings: {m}")));
        if self.n_weights < 2 {
            return bad(format!("n_weights must be ≥ 2, got {}", self.n_weights));
        }
        if !(self.overlap > 0.0 && self.overlap < 1.0) {
            return bad(format!("overlap must be in (0, 1), got {}", self.overlap));
        }
        if !(self.final_phase > 0.0 && self.final_phase < 1.0) {
            return bad(format!(
                "final_phase must be in (0, 1), got {}",
                self.final_phase
            ));
        }
        if !(self.alpha_z.is_finite() && self.alpha_z > 0.0)
            || !(self.beta().is_finite() && self.beta() > 0.0)
        {
            return bad("alpha_z and beta_z must be positive".into());
        }
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) || self.substeps == 0 {
            return bad("dt_s must be positive and substeps ≥ 1".into());
        }
        if let Some(l) = self.ridge {
            if !(l.is_finite() && l >= 0.0) {
                return bad(format!("ridge must be ≥ 0, got {l}"));
            }
        }
        Ok(())
    }
}

/// Normalised Gaussian basis over the phase.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Basis {
    /// Centres c_i (phase values).
    pub centres: Vec<f64>,
    /// Widths h_i.
    pub widths: Vec<f64>,
}

impl Basis {
    /// Centres evenly spaced in time and mapped to phase; widths from the overlap.
    pub fn new(n: usize, overlap: f64, alpha_s: f64) -> Self {
        let centres: Vec<f64> = (0..n)
            .map(|i| (-alpha_s * i as f64 / (n - 1) as f64).exp())
            .collect();
        let mut widths: Vec<f64> = centres
            .windows(2)
            .map(|c| -overlap.ln() / (c[1] - c[0]).powi(2))
            .collect();
        widths.push(*widths.last().expect("n ≥ 2"));
        Basis { centres, widths }
    }

    /// Unnormalised activations ψ_i(s) into `out`.
    pub fn activations(&self, s: f64, out: &mut [f64]) {
        for ((o, c), h) in out.iter_mut().zip(&self.centres).zip(&self.widths) {
            *o = (-h * (s - c) * (s - c)).exp();
        }
    }

    /// Normalised activations ψ_i/Σψ into `out`.
    pub fn normalised(&self, s: f64, out: &mut [f64]) {
        self.activations(s, out);
        let sum: f64 = out.iter().sum();
        if sum > 0.0 {
            out.iter_mut().for_each(|x| *x /= sum);
        }
    }

    /// f(s) = Σψw/Σψ without allocation.
    pub fn forcing(&self, s: f64, w: &[f64]) -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for ((c, h), wi) in self.centres.iter().zip(&self.widths).zip(w) {
            let p = (-h * (s - c) * (s - c)).exp();
            num += p * wi;
            den += p;
        }
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    }
}

/// A demonstrated trajectory: sample times and positions, optionally velocities and accelerations.
#[derive(Clone, Debug, Default)]
pub struct Demonstration {
    /// Sample times, strictly increasing, s.
    pub t: Vec<f64>,
    /// Positions, one row per sample, one column per dimension.
    pub y: Vec<Vec<f64>>,
    /// Velocities, if given.
    pub yd: Option<Vec<Vec<f64>>>,
    /// Accelerations, if given.
    pub ydd: Option<Vec<Vec<f64>>>,
}

fn gradient(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = y.len();
    (0..n)
        .map(|i| {
            if i == 0 {
                (y[1] - y[0]) / (t[1] - t[0])
            } else if i == n - 1 {
                (y[n - 1] - y[n - 2]) / (t[n - 1] - t[n - 2])
            } else {
                let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
                // second-order central difference on an uneven grid
                (h0 * h0 * y[i + 1] - h1 * h1 * y[i - 1] + (h1 * h1 - h0 * h0) * y[i])
                    / (h0 * h1 * (h0 + h1))
            }
        })
        .collect()
}

/// Which of a demonstration's derivative columns an imitation uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DerivativeSource {
    /// Velocities and accelerations as given (differences only for what is missing).
    #[default]
    Given,
    /// Velocities as given; accelerations by differences of the velocities. For demonstrations
    /// whose acceleration column disagrees with their velocity column (a last acceleration
    /// forced to 0 while the velocity still changes).
    FromVelocity,
    /// Both by differences of the positions.
    FromPosition,
}

impl std::str::FromStr for DerivativeSource {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "given" => Ok(Self::Given),
            "from-velocity" => Ok(Self::FromVelocity),
            "from-position" => Ok(Self::FromPosition),
            other => Err(SimError::InvalidInput(format!(
                "derivative source must be given, from-velocity or from-position, got `{other}`"
            ))),
        }
    }
}

impl Demonstration {
    /// The same demonstration with only the derivative columns `source` keeps.
    pub fn with_derivatives(mut self, source: DerivativeSource) -> Self {
        match source {
            DerivativeSource::Given => {}
            DerivativeSource::FromVelocity => self.ydd = None,
            DerivativeSource::FromPosition => {
                self.yd = None;
                self.ydd = None;
            }
        }
        self
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.y.first().map_or(0, Vec::len)
    }

    /// Checks shapes and values.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(SimError::InvalidInput(format!("demonstration: {m}")));
        let n = self.t.len();
        if n < 4 {
            return bad(format!("needs at least 4 samples, got {n}"));
        }
        if self.y.len() != n {
            return bad(format!("{} times but {} positions", n, self.y.len()));
        }
        let d = self.dims();
        if d == 0 {
            return bad("no dimensions".into());
        }
        for (name, rows) in [
            ("positions", Some(&self.y)),
            ("velocities", self.yd.as_ref()),
            ("accelerations", self.ydd.as_ref()),
        ] {
            let Some(rows) = rows else { continue };
            if rows.len() != n {
                return bad(format!("{n} times but {} {name}", rows.len()));
            }
            for (i, r) in rows.iter().enumerate() {
                if r.len() != d {
                    return bad(format!(
                        "{name} row {i} has {} values, expected {d}",
                        r.len()
                    ));
                }
                if r.iter().any(|x| !x.is_finite()) {
                    return bad(format!("{name} row {i} is not finite"));
                }
            }
        }
        for (i, w) in self.t.windows(2).enumerate() {
            if !(w[1] > w[0]) || !w[0].is_finite() || !w[1].is_finite() {
                return bad(format!("time must increase strictly (sample {})", i + 1));
            }
        }
        Ok(())
    }

    /// Column `k` of velocities (given or by differences).
    fn column(rows: &[Vec<f64>], k: usize) -> Vec<f64> {
        rows.iter().map(|r| r[k]).collect()
    }

    /// (y, ẏ, ÿ) of dimension k, derivatives by differences where not given.
    pub fn derivatives(&self, k: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let y = Self::column(&self.y, k);
        let yd = self
            .yd
            .as_ref()
            .map_or_else(|| gradient(&self.t, &y), |v| Self::column(v, k));
        let ydd = self
            .ydd
            .as_ref()
            .map_or_else(|| gradient(&self.t, &yd), |v| Self::column(v, k));
        (y, yd, ydd)
    }
}

/// A learned DMP: settings, basis, weights and the demonstrated boundary states.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dmp {
    /// Settings.
    pub settings: DmpSettings,
    /// Basis functions.
    pub basis: Basis,
    /// Weights, one vector of `n_weights` per dimension.
    pub weights: Vec<Vec<f64>>,
    /// Demonstrated duration τ, s.
    pub tau: f64,
    /// Start position.
    pub y0: Vec<f64>,
    /// Start velocity.
    pub yd0: Vec<f64>,
    /// Start acceleration.
    pub ydd0: Vec<f64>,
    /// Demonstrated goal.
    pub goal: Vec<f64>,
    /// Demonstrated goal velocity.
    pub goal_velocity: Vec<f64>,
}

impl Dmp {
    /// Learns the weights from a demonstration (locally weighted regression, or ridge).
    pub fn imitate(demo: &Demonstration, settings: &DmpSettings) -> Result<Dmp> {
        settings.validate()?;
        demo.validate()?;
        let alpha_s = settings.alpha_s();
        let basis = Basis::new(settings.n_weights, settings.overlap, alpha_s);
        let t0 = demo.t[0];
        let n = demo.t.len();
        let tau = demo.t[n - 1] - t0;
        let (az, bz) = (settings.alpha_z, settings.beta());
        let s: Vec<f64> = demo
            .t
            .iter()
            .map(|t| (-alpha_s * (t - t0) / tau).exp())
            .collect();
        let mut psi = vec![vec![0.0; settings.n_weights]; n];
        for (row, si) in psi.iter_mut().zip(&s) {
            basis.activations(*si, row);
        }
        let mut weights = Vec::new();
        let (mut y0, mut yd0, mut ydd0, mut goal, mut gd) =
            (vec![], vec![], vec![], vec![], vec![]);
        for k in 0..demo.dims() {
            let (y, yd, ydd) = demo.derivatives(k);
            let target = Quintic::new(0.0, tau, (y[0], yd[0], ydd[0]), (y[n - 1], yd[n - 1], 0.0));
            // the forcing term the demo needs: s f(s) = τ²ÿ − α_z(β_z(g_p − y) + τġ_p − τẏ) − τ²g̈_p
            let f: Vec<f64> = (0..n)
                .map(|i| {
                    let (gp, gpd, gpdd) = target.eval(demo.t[i] - t0);
                    tau * tau * ydd[i]
                        - az * (bz * (gp - y[i]) + tau * gpd - tau * yd[i])
                        - tau * tau * gpdd
                })
                .collect();
            let w = match settings.ridge {
                None => (0..settings.n_weights)
                    .map(|j| {
                        let (mut num, mut den) = (0.0, 0.0);
                        for i in 0..n {
                            num += psi[i][j] * s[i] * f[i];
                            den += psi[i][j] * s[i] * s[i];
                        }
                        if den > 0.0 {
                            num / den
                        } else {
                            0.0
                        }
                    })
                    .collect(),
                Some(lambda) => ridge_fit(&psi, &s, &f, lambda)?,
            };
            weights.push(w);
            y0.push(y[0]);
            yd0.push(yd[0]);
            ydd0.push(ydd[0]);
            goal.push(y[n - 1]);
            gd.push(yd[n - 1]);
        }
        Ok(Dmp {
            settings: settings.clone(),
            basis,
            weights,
            tau,
            y0,
            yd0,
            ydd0,
            goal,
            goal_velocity: gd,
        })
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.weights.len()
    }

    /// All weights as one vector (dimension-major): the parameter vector for optimisation.
    pub fn flat_weights(&self) -> Vec<f64> {
        self.weights.iter().flatten().copied().collect()
    }

    /// Replaces all weights from a dimension-major vector.
    pub fn set_flat_weights(&mut self, w: &[f64]) -> Result<()> {
        let n = self.settings.n_weights;
        if w.len() != n * self.dims() {
            return Err(SimError::InvalidInput(format!(
                "expected {} weights, got {}",
                n * self.dims(),
                w.len()
            )));
        }
        if let Some(i) = w.iter().position(|x| !x.is_finite()) {
            return Err(SimError::InvalidInput(format!("weight {i} is {}", w[i])));
        }
        for (k, chunk) in w.chunks(n).enumerate() {
            self.weights[k].copy_from_slice(chunk);
        }
        Ok(())
    }

    /// Time-scales the whole movement by k: τ ← k·τ and the goal velocity ← ġ/k, A unchanged, so
    /// the path keeps its shape (it is traversed k times slower).
    /// The start velocity and acceleration scale with it (by 1/k and 1/k²).
    pub fn scaled_start(&self, k: f64) -> Result<DmpExecution<'_>> {
        if !(k.is_finite() && k > 0.0) {
            return Err(SimError::InvalidInput(format!(
                "time scale must be positive, got {k}"
            )));
        }
        let yd0: Vec<f64> = self.yd0.iter().map(|v| v / k).collect();
        let ydd0: Vec<f64> = self.ydd0.iter().map(|a| a / (k * k)).collect();
        let mut e = DmpExecution::new(self, &self.y0, &yd0, &ydd0);
        e.tau = k * self.tau;
        e.z = yd0.iter().map(|v| v * e.tau).collect();
        e.goal_velocity = self.goal_velocity.iter().map(|g| g / k).collect();
        e.replan();
        Ok(e)
    }

    /// Starts an execution from the demonstrated start state with the demonstrated goal.
    pub fn start(&self) -> DmpExecution<'_> {
        DmpExecution::new(self, &self.y0, &self.yd0, &self.ydd0)
    }

    /// Runs the DMP open loop and samples (t, y, ẏ) at every cycle up to `duration`.
    pub fn rollout(
        &self,
        exec: &mut DmpExecution<'_>,
        duration: f64,
    ) -> Vec<(f64, Vec<f64>, Vec<f64>)> {
        let mut out = vec![(exec.time(), exec.y.clone(), exec.velocity())];
        let cycles = (duration / self.settings.dt_s).round() as usize;
        for _ in 0..cycles {
            exec.step();
            out.push((exec.time(), exec.y.clone(), exec.velocity()));
        }
        out
    }
}

fn ridge_fit(psi: &[Vec<f64>], s: &[f64], f: &[f64], lambda: f64) -> Result<Vec<f64>> {
    let m = psi[0].len();
    let n = psi.len();
    let mut phi = nalgebra::DMatrix::zeros(n, m);
    for i in 0..n {
        let sum: f64 = psi[i].iter().sum();
        for j in 0..m {
            phi[(i, j)] = if sum > 0.0 {
                s[i] * psi[i][j] / sum
            } else {
                0.0
            };
        }
    }
    let a = phi.transpose() * &phi + nalgebra::DMatrix::identity(m, m) * lambda;
    let b = phi.transpose() * nalgebra::DVector::from_column_slice(f);
    a.clone()
        .cholesky()
        .map(|c| c.solve(&b).iter().copied().collect())
        .or_else(|| a.lu().solve(&b).map(|x| x.iter().copied().collect()))
        .ok_or_else(|| SimError::InvalidInput("ridge regression is singular; use λ > 0".into()))
}

/// A running DMP: its state (y, z, s) and the current goal, goal velocity, τ and A.
#[derive(Clone, Debug)]
pub struct DmpExecution<'a> {
    dmp: &'a Dmp,
    /// Position per dimension.
    pub y: Vec<f64>,
    z: Vec<f64>,
    s: f64,
    t: f64,
    tau: f64,
    goal: Vec<f64>,
    goal_velocity: Vec<f64>,
    a_scale: Vec<f64>,
    start_velocity: Vec<f64>,
    targets: Vec<Quintic>,
}

impl<'a> DmpExecution<'a> {
    /// Starts from (y0, ẏ0, ÿ0) with the DMP's demonstrated goal, goal velocity and τ.
    pub fn new(dmp: &'a Dmp, y0: &[f64], yd0: &[f64], ydd0: &[f64]) -> Self {
        let tau = dmp.tau;
        let targets = (0..dmp.dims())
            .map(|k| {
                Quintic::new(
                    0.0,
                    tau,
                    (y0[k], yd0[k], ydd0[k]),
                    (dmp.goal[k], dmp.goal_velocity[k], 0.0),
                )
            })
            .collect();
        DmpExecution {
            dmp,
            y: y0.to_vec(),
            z: yd0.iter().map(|v| v * tau).collect(),
            s: 1.0,
            t: 0.0,
            tau,
            goal: dmp.goal.clone(),
            goal_velocity: dmp.goal_velocity.clone(),
            a_scale: vec![1.0; dmp.dims()],
            start_velocity: yd0.to_vec(),
            targets,
        }
    }

    /// Time since the start, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Phase s.
    pub fn phase(&self) -> f64 {
        self.s
    }

    /// Current τ.
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// Velocity ẏ = z/τ.
    pub fn velocity(&self) -> Vec<f64> {
        self.z.iter().map(|z| z / self.tau).collect()
    }

    /// The forcing scale A per dimension.
    pub fn a_scale(&self) -> &[f64] {
        &self.a_scale
    }

    /// Time at which the phase reaches its final value with the current τ.
    pub fn end_time(&self) -> f64 {
        self.t + self.remaining()
    }

    fn remaining(&self) -> f64 {
        let fp = self.dmp.settings.final_phase;
        (self.tau * (self.s / fp).ln() / self.dmp.settings.alpha_s()).max(0.0)
    }

    fn replan(&mut self) {
        let end = self.end_time().max(self.t + 1e-9);
        for k in 0..self.y.len() {
            let now = self.targets[k].eval(self.t);
            self.targets[k] =
                Quintic::new(self.t, end, now, (self.goal[k], self.goal_velocity[k], 0.0));
        }
    }

    /// New goal position; the moving target is re-planned from its current state.
    pub fn set_goal(&mut self, goal: &[f64]) -> Result<()> {
        check_vec("goal", goal, self.y.len())?;
        self.goal = goal.to_vec();
        self.replan();
        Ok(())
    }

    /// New goal velocity; also sets A = (ġ_new − ẏ0)/(ġ_demo − ẏ0) per dimension (1 where undefined).
    pub fn set_goal_velocity(&mut self, gd: &[f64]) -> Result<()> {
        check_vec("goal velocity", gd, self.y.len())?;
        for k in 0..gd.len() {
            let den = self.dmp.goal_velocity[k] - self.start_velocity[k];
            let scale =
                1e-9 * (1.0 + self.dmp.goal_velocity[k].abs() + self.start_velocity[k].abs());
            self.a_scale[k] = if den.abs() > scale {
                (gd[k] - self.start_velocity[k]) / den
            } else {
                1.0
            };
        }
        self.goal_velocity = gd.to_vec();
        self.replan();
        Ok(())
    }

    /// New duration τ; z is rescaled so that the velocity does not jump.
    pub fn set_duration(&mut self, tau: f64) -> Result<()> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(SimError::InvalidInput(format!(
                "duration τ must be positive, got {tau}"
            )));
        }
        for z in &mut self.z {
            *z *= tau / self.tau;
        }
        self.tau = tau;
        self.replan();
        Ok(())
    }

    /// Sets the forcing scale A directly (1 = the demonstrated shape).
    pub fn set_a_scale(&mut self, a: &[f64]) -> Result<()> {
        check_vec("A", a, self.y.len())?;
        self.a_scale = a.to_vec();
        Ok(())
    }

    /// Derivatives (ẏ, ż, ṡ) of the state at time t; `psi` is scratch for the activations, which
    /// all dimensions share.
    #[allow(clippy::too_many_arguments)]
    fn derivs(
        &self,
        t: f64,
        y: &[f64],
        z: &[f64],
        s: f64,
        dy: &mut [f64],
        dz: &mut [f64],
        psi: &mut [f64],
    ) -> f64 {
        let st = &self.dmp.settings;
        let (az, bz, tau) = (st.alpha_z, st.beta(), self.tau);
        self.dmp.basis.normalised(s, psi);
        for k in 0..y.len() {
            let (gp, gpd, gpdd) = self.targets[k].eval(t);
            let f: f64 = psi
                .iter()
                .zip(&self.dmp.weights[k])
                .map(|(p, w)| p * w)
                .sum();
            dz[k] = (az * (bz * (gp - y[k]) + tau * gpd - z[k])
                + tau * tau * gpdd
                + s * f * self.a_scale[k])
                / tau;
            dy[k] = z[k] / tau;
        }
        -st.alpha_s() * s / tau
    }

    /// Advances one control cycle (`dt_s`, in `substeps` integration steps).
    pub fn step(&mut self) {
        let st = &self.dmp.settings;
        let h = st.dt_s / st.substeps as f64;
        let d = self.y.len();
        let mut k = [
            vec![0.0; d],
            vec![0.0; d],
            vec![0.0; d],
            vec![0.0; d],
            vec![0.0; d],
            vec![0.0; d],
            vec![0.0; d],
            vec![0.0; d],
        ];
        let mut psi = vec![0.0; self.dmp.settings.n_weights];
        for _ in 0..st.substeps {
            match st.integrator {
                Integrator::Euler => {
                    let (dy, dz) = k.split_at_mut(1);
                    let ds = self.derivs(
                        self.t, &self.y, &self.z, self.s, &mut dy[0], &mut dz[0], &mut psi,
                    );
                    for i in 0..d {
                        self.y[i] += h * dy[0][i];
                        self.z[i] += h * dz[0][i];
                    }
                    self.s += h * ds;
                }
                Integrator::Rk4 => {
                    let (y0, z0, s0, t0) = (self.y.clone(), self.z.clone(), self.s, self.t);
                    let [ky1, kz1, ky2, kz2, ky3, kz3, ky4, kz4] = &mut k;
                    let ks1 = self.derivs(t0, &y0, &z0, s0, ky1, kz1, &mut psi);
                    let ya: Vec<f64> = (0..d).map(|i| y0[i] + 0.5 * h * ky1[i]).collect();
                    let za: Vec<f64> = (0..d).map(|i| z0[i] + 0.5 * h * kz1[i]).collect();
                    let ks2 = self.derivs(
                        t0 + 0.5 * h,
                        &ya,
                        &za,
                        s0 + 0.5 * h * ks1,
                        ky2,
                        kz2,
                        &mut psi,
                    );
                    let yb: Vec<f64> = (0..d).map(|i| y0[i] + 0.5 * h * ky2[i]).collect();
                    let zb: Vec<f64> = (0..d).map(|i| z0[i] + 0.5 * h * kz2[i]).collect();
                    let ks3 = self.derivs(
                        t0 + 0.5 * h,
                        &yb,
                        &zb,
                        s0 + 0.5 * h * ks2,
                        ky3,
                        kz3,
                        &mut psi,
                    );
                    let yc: Vec<f64> = (0..d).map(|i| y0[i] + h * ky3[i]).collect();
                    let zc: Vec<f64> = (0..d).map(|i| z0[i] + h * kz3[i]).collect();
                    let ks4 = self.derivs(t0 + h, &yc, &zc, s0 + h * ks3, ky4, kz4, &mut psi);
                    for i in 0..d {
                        self.y[i] =
                            y0[i] + h / 6.0 * (ky1[i] + 2.0 * ky2[i] + 2.0 * ky3[i] + ky4[i]);
                        self.z[i] =
                            z0[i] + h / 6.0 * (kz1[i] + 2.0 * kz2[i] + 2.0 * kz3[i] + kz4[i]);
                    }
                    self.s = s0 + h / 6.0 * (ks1 + 2.0 * ks2 + 2.0 * ks3 + ks4);
                }
            }
            self.t += h;
        }
    }
}

fn check_vec(name: &str, v: &[f64], d: usize) -> Result<()> {
    if v.len() != d {
        return Err(SimError::InvalidInput(format!(
            "{name} has {} values, expected {d}",
            v.len()
        )));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(SimError::InvalidInput(format!("{name}[{i}] is {}", v[i])));
    }
    Ok(())
}
