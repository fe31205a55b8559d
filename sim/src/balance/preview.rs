//! LQR preview control of the ZMP (Kajita et al. 2003; Katayama's augmented form), with the
//! cart-table model of the COM.
//!
//! Cart-table model at COM height z_c, cycle T, state x = [c, ċ, c̈], input u = jerk:
//! `x(k+1) = A x(k) + B u(k)`, `p(k) = C x(k)` with
//! A = [[1, T, T²/2], [0, 1, T], [0, 0, 1]], B = [T³/6, T²/2, T]ᵀ, C = [1, 0, −z_c/g].
//!
//! Augmented with the integral of the ZMP error e = p − p_ref, the cost Σ Qe e² + Δxᵀ Qx Δx + R Δu²
//! gives the gains from the discrete algebraic Riccati equation (solved by iterating the Riccati
//! recursion to convergence), and the control law
//! `u(k) = −Gi Σ_{i≤k} e(i) − Gx x(k) − Σ_{j=1}^{N} Gd(j) p_ref(k + j)`.
//!
//! [`PreviewGains::czarnetzki`] builds B-Human's variant (Czarnetzki 2009): state [c, ċ, p],
//! input ṗ, Euler model A0 = [[1, T, 0], [gT/z_h, 1, −gT/z_h], [0, 0, 1]], b0 = [0, 0, T]ᵀ.

use crate::error::{Result, SimError};
use nalgebra::{Matrix1, Matrix3, Matrix4, RowVector3, RowVector4, Vector3, Vector4};

/// Gains of a preview controller.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewGains {
    /// Integral gain.
    pub gi: f64,
    /// State gain.
    pub gx: RowVector3<f64>,
    /// Preview gains Gd(1..N).
    pub gd: Vec<f64>,
    /// Closed-loop matrix eigenvalues (complex as (re, im)).
    pub eigenvalues: Vec<(f64, f64)>,
    /// The model.
    pub a: Matrix3<f64>,
    /// Input vector.
    pub b: Vector3<f64>,
    /// Output row.
    pub c: RowVector3<f64>,
}

/// Solves the DARE P = AᵀPA − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q for a 4-state, 1-input system with the
/// structured doubling algorithm (quadratically convergent; the plain Riccati recursion diverges
/// in floating point for the unstable Czarnetzki model). A weight of 1e-9·max(Q, R) is added to
/// Q's diagonal: with a semi-definite Q an unstable mode can be undetectable, and the doubling
/// then finds a non-stabilising solution; the regularised one is the stabilising solution to
/// about 1e-9 relative (checked against scipy's solve_discrete_are).
fn dare(a: &Matrix4<f64>, b: &Vector4<f64>, q: &Matrix4<f64>, r: f64) -> Result<Matrix4<f64>> {
    let mut ak = *a;
    let mut gk = b * b.transpose() / r;
    let eps = 1e-9 * q.abs().max().max(r);
    let mut hk = q + Matrix4::identity() * eps;
    for _ in 0..100 {
        let m = (Matrix4::identity() + gk * hk)
            .try_inverse()
            .ok_or_else(|| {
                SimError::InvalidInput(
                    "preview control: singular step in the Riccati solver".into(),
                )
            })?;
        let a_next = ak * m * ak;
        let g_next = gk + ak * m * gk * ak.transpose();
        let h_next = hk + ak.transpose() * hk * m * ak;
        let diff = (h_next - hk).abs().max();
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if !hk.iter().all(|v| v.is_finite()) {
            break;
        }
        if diff <= 1e-14 * hk.abs().max() {
            return Ok((hk + hk.transpose()) * 0.5);
        }
    }
    Err(SimError::InvalidInput(
        "preview control: the Riccati equation has no stabilising solution".into(),
    ))
}

impl PreviewGains {
    /// Gains for a general 3-state model (A, B, C) with weights Qe, Qx (a 3×3 weight on the state
    /// increments), R, and N preview steps.
    pub fn for_model(
        a: Matrix3<f64>,
        b: Vector3<f64>,
        c: RowVector3<f64>,
        qe: f64,
        qx: Matrix3<f64>,
        r: f64,
        n: usize,
    ) -> Result<Self> {
        if !(qe > 0.0 && r > 0.0 && qx.iter().all(|v| v.is_finite())) || n == 0 {
            return Err(SimError::InvalidInput(
                "preview control needs Qe > 0, Qx ≥ 0, R > 0, N ≥ 1".into(),
            ));
        }
        let ca = c * a;
        let cb = (c * b)[(0, 0)];
        let mut at = Matrix4::zeros();
        at[(0, 0)] = 1.0;
        at.fixed_view_mut::<1, 3>(0, 1).copy_from(&ca);
        at.fixed_view_mut::<3, 3>(1, 1).copy_from(&a);
        let bt = Vector4::new(cb, b[0], b[1], b[2]);
        let it = Vector4::new(1.0, 0.0, 0.0, 0.0);
        let mut ft = Matrix4::<f64>::zeros()
            .fixed_view::<4, 3>(0, 0)
            .into_owned();
        ft.fixed_view_mut::<1, 3>(0, 0).copy_from(&ca);
        ft.fixed_view_mut::<3, 3>(1, 0).copy_from(&a);
        let mut q = Matrix4::zeros();
        q[(0, 0)] = qe;
        q.fixed_view_mut::<3, 3>(1, 1).copy_from(&qx);
        let p = dare(&at, &bt, &q, r)?;
        let s = Matrix1::new(r + (bt.transpose() * p * bt)[(0, 0)]);
        let s_inv = 1.0 / s[(0, 0)];
        let gi = s_inv * (bt.transpose() * p * it)[(0, 0)];
        let gx_row: RowVector4<f64> = (bt.transpose() * p * at) * s_inv;
        let gx_aug = (bt.transpose() * p * ft) * s_inv;
        let gx = RowVector3::new(gx_aug[(0, 0)], gx_aug[(0, 1)], gx_aug[(0, 2)]);
        let ac = at - bt * gx_row;
        let mut x = -ac.transpose() * p * it;
        let mut gd = Vec::with_capacity(n);
        gd.push(-gi);
        for _ in 1..n {
            gd.push(s_inv * (bt.transpose() * x)[(0, 0)]);
            x = ac.transpose() * x;
        }
        let eig = ac.complex_eigenvalues();
        let eigenvalues = eig.iter().map(|z| (z.re, z.im)).collect();
        Ok(PreviewGains {
            gi,
            gx,
            gd,
            eigenvalues,
            a,
            b,
            c,
        })
    }

    /// Kajita's cart-table with jerk input at COM height `z_c` (m), cycle `t` (s), N previews;
    /// Qx weighs every state increment (Qx·I).
    pub fn kajita(z_c: f64, t: f64, g: f64, qe: f64, qx: f64, r: f64, n: usize) -> Result<Self> {
        let a = Matrix3::new(1.0, t, t * t / 2.0, 0.0, 1.0, t, 0.0, 0.0, 1.0);
        let b = Vector3::new(t * t * t / 6.0, t * t / 2.0, t);
        let c = RowVector3::new(1.0, 0.0, -z_c / g);
        Self::for_model(a, b, c, qe, Matrix3::identity() * qx, r, n)
    }

    /// Czarnetzki's (B-Human's) variant with state [c, ċ, p] and input ṗ; Qx weighs the ZMP
    /// increment only (Qx·CᵀC), which is what reproduces B-Human's 2015 kick gains.
    pub fn czarnetzki(
        z_h: f64,
        t: f64,
        g: f64,
        qe: f64,
        qx: f64,
        r: f64,
        n: usize,
    ) -> Result<Self> {
        let k = g * t / z_h;
        let a = Matrix3::new(1.0, t, 0.0, k, 1.0, -k, 0.0, 0.0, 1.0);
        let b = Vector3::new(0.0, 0.0, t);
        let c = RowVector3::new(0.0, 0.0, 1.0);
        Self::for_model(a, b, c, qe, c.transpose() * c * qx, r, n)
    }
}

/// A running preview controller for one axis.
#[derive(Clone, Debug)]
pub struct PreviewController {
    /// Gains.
    pub gains: PreviewGains,
    /// State.
    pub x: Vector3<f64>,
    /// Integral of the ZMP error.
    pub error_sum: f64,
}

impl PreviewController {
    /// Starts at rest with the COM at `c0`.
    pub fn new(gains: PreviewGains, c0: f64) -> Self {
        let x = if gains.c[(0, 2)] == 1.0 {
            Vector3::new(c0, 0.0, c0)
        } else {
            Vector3::new(c0, 0.0, 0.0)
        };
        PreviewController {
            gains,
            x,
            error_sum: 0.0,
        }
    }

    /// The ZMP of the model state.
    pub fn zmp(&self) -> f64 {
        (self.gains.c * self.x)[(0, 0)]
    }

    /// One cycle: `measured_zmp` replaces the model's ZMP in the error (None: the model's own), and
    /// in Czarnetzki's form also the ZMP state itself,
    /// `reference` holds p_ref(k+1..k+N) (padded with its last value when shorter). Returns the
    /// new COM position.
    pub fn step(&mut self, measured_zmp: Option<f64>, reference: &[f64]) -> f64 {
        // where the ZMP is a state (Czarnetzki's form), the measurement replaces it
        if let (Some(m), true) = (measured_zmp, self.gains.c == RowVector3::new(0.0, 0.0, 1.0)) {
            self.x[2] = m;
        }
        let g = &self.gains;
        let p = measured_zmp.unwrap_or_else(|| self.zmp());
        let now = reference.first().copied().unwrap_or(p);
        self.error_sum += p - now;
        let last = reference.last().copied().unwrap_or(p);
        let preview: f64 =
            g.gd.iter()
                .enumerate()
                .map(|(j, gd)| gd * reference.get(j + 1).copied().unwrap_or(last))
                .sum();
        let u = -g.gi * self.error_sum - (g.gx * self.x)[(0, 0)] - preview;
        self.x = g.a * self.x + g.b * u;
        self.x[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn kajita_gains_match_the_reference_values() {
        let g = PreviewGains::kajita(0.26, 0.01, 9.81, 1.0, 0.0, 1e-6, 50).unwrap();
        // issue bound: 1e-3 relative (values.md prints 7 significant digits)
        assert!(rel(g.gi, 652.6095) < 1e-3, "Gi {}", g.gi);
        for (a, b) in g.gx.iter().zip([23095.03, 4201.995, 78.0351]) {
            assert!(rel(*a, b) < 1e-3, "Gx {a} vs {b}");
        }
        for (i, b) in [
            (0, -652.61),
            (1, -765.42),
            (2, -897.94),
            (3, -1002.55),
            (4, -1062.22),
            (10, -837.99),
            (20, -439.77),
            (30, -238.25),
            (40, -128.91),
            (49, -74.163),
        ] {
            assert!(rel(g.gd[i], b) < 1e-3, "Gd({}) {} vs {b}", i + 1, g.gd[i]);
        }
        let sum: f64 = g.gd.iter().sum();
        assert!(rel(sum, -21924.4) < 1e-3, "ΣGd {sum}");
        let mut eig = g.eigenvalues.clone();
        eig.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(
            (eig[0].0 - 0.6489).abs() < 1e-3 && (eig[0].1.abs() - 0.2461).abs() < 1e-3,
            "{eig:?}"
        );
        assert!((eig[3].0 - 0.94042).abs() < 1e-3, "{eig:?}");
        // the infinite preview sums to −Gx[0]
        let long = PreviewGains::kajita(0.26, 0.01, 9.81, 1.0, 0.0, 1e-6, 3000).unwrap();
        let total: f64 = long.gd.iter().sum();
        assert!(rel(total, -long.gx[0]) < 1e-6, "{total} vs {}", -long.gx[0]);
        let g2 = PreviewGains::kajita(0.262, 0.01, 9.81, 1.0, 0.0, 1e-6, 50).unwrap();
        assert!(
            rel(g2.gi, 651.80) < 1e-3
                && rel(g2.gx[0], 23141.5) < 1e-3
                && rel(g2.gx[2], 78.248) < 1e-3
        );
    }

    #[test]
    fn czarnetzki_gains_match_bhumans_values() {
        let g = PreviewGains::czarnetzki(0.262, 0.01, 9.81, 0.1, 0.1, 0.1, 50).unwrap();
        assert!(rel(g.gi, -0.87783) < 1e-3, "Gi {}", g.gi);
        for (a, b) in g.gx.iter().zip([-68.952, -11.270, 26.916]) {
            assert!(rel(*a, b) < 1e-3, "Gx {a} vs {b}");
        }
        for (i, b) in [(0, 0.8778), (1, 0.8855), (2, 0.8989)] {
            assert!(rel(g.gd[i], b) < 1e-3, "Gd({i}) {} vs {b}", g.gd[i]);
        }
    }

    #[test]
    fn the_controller_walks_the_zmp_onto_a_new_reference() {
        let g = PreviewGains::kajita(0.26, 0.01, 9.81, 1.0, 0.0, 1e-6, 50).unwrap();
        let mut c = PreviewController::new(g, 0.0);
        let reference: Vec<f64> = (0..400).map(|k| if k < 100 { 0.0 } else { 0.05 }).collect();
        let mut zmps = Vec::new();
        for k in 0..300 {
            c.step(None, &reference[k..(k + 51).min(400)]);
            zmps.push(c.zmp());
        }
        assert!((zmps[299] - 0.05).abs() < 1e-3);
        assert!((c.x[0] - 0.05).abs() < 1e-3);
    }
}
