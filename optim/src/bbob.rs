//! Test functions with the BBOB definitions (Hansen et al., "Real-parameter black-box optimization
//! benchmarking 2009: noiseless functions definitions"): f1 sphere, f8 Rosenbrock, f10 ellipsoid,
//! each with a random optimum drawn from a seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Which function.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BbobFunction {
    /// f1: ‖x − x_opt‖².
    Sphere,
    /// f8: Rosenbrock, original, shifted and scaled.
    Rosenbrock,
    /// f10: ellipsoid with condition 1e6, rotated, with T_osz.
    Ellipsoid,
}

impl BbobFunction {
    /// Parses `sphere`, `rosenbrock`, `ellipsoid`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "sphere" | "f1" => Some(Self::Sphere),
            "rosenbrock" | "f8" => Some(Self::Rosenbrock),
            "ellipsoid" | "f10" => Some(Self::Ellipsoid),
            _ => None,
        }
    }
}

/// One instance: the function with its shift, rotation and f_opt = 0.
#[derive(Clone, Debug)]
pub struct BbobInstance {
    f: BbobFunction,
    xopt: Vec<f64>,
    rot: Vec<Vec<f64>>,
}

fn t_osz(x: f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    let xh = x.abs().ln();
    let (c1, c2) = if x > 0.0 { (10.0, 7.9) } else { (5.5, 3.1) };
    x.signum() * (xh + 0.049 * ((c1 * xh).sin() + (c2 * xh).sin())).exp()
}

/// A random orthogonal matrix (Gram–Schmidt on a Gaussian matrix), as BBOB draws its rotations.
fn random_rotation(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let mut m: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..n).map(|_| rng.sample(StandardNormal)).collect())
        .collect();
    for i in 0..n {
        for j in 0..i {
            let d: f64 = (0..n).map(|k| m[i][k] * m[j][k]).sum();
            for k in 0..n {
                m[i][k] -= d * m[j][k];
            }
        }
        let norm = m[i].iter().map(|v| v * v).sum::<f64>().sqrt();
        m[i].iter_mut().for_each(|v| *v /= norm);
    }
    m
}

impl BbobInstance {
    /// An instance in `n` dimensions: x_opt uniform in [−4, 4]ⁿ ([−3, 3]ⁿ for Rosenbrock, as in
    /// BBOB), a random rotation for the ellipsoid.
    pub fn new(f: BbobFunction, n: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let span = if f == BbobFunction::Rosenbrock {
            3.0
        } else {
            4.0
        };
        let xopt = (0..n).map(|_| rng.random_range(-span..span)).collect();
        let rot = if f == BbobFunction::Ellipsoid {
            random_rotation(n, &mut rng)
        } else {
            Vec::new()
        };
        BbobInstance { f, xopt, rot }
    }

    /// f(x) − f_opt.
    pub fn eval(&self, x: &[f64]) -> f64 {
        let n = x.len();
        match self.f {
            BbobFunction::Sphere => x
                .iter()
                .zip(&self.xopt)
                .map(|(a, b)| (a - b) * (a - b))
                .sum(),
            BbobFunction::Rosenbrock => {
                let scale = 1f64.max((n as f64).sqrt() / 8.0);
                let z: Vec<f64> = x
                    .iter()
                    .zip(&self.xopt)
                    .map(|(a, b)| scale * (a - b) + 1.0)
                    .collect();
                z.windows(2)
                    .map(|w| 100.0 * (w[0] * w[0] - w[1]).powi(2) + (w[0] - 1.0).powi(2))
                    .sum()
            }
            BbobFunction::Ellipsoid => {
                let d: Vec<f64> = x.iter().zip(&self.xopt).map(|(a, b)| a - b).collect();
                (0..n)
                    .map(|i| {
                        let zi = t_osz(self.rot[i].iter().zip(&d).map(|(r, v)| r * v).sum());
                        let e = if n > 1 {
                            6.0 * i as f64 / (n - 1) as f64
                        } else {
                            0.0
                        };
                        10f64.powf(e) * zi * zi
                    })
                    .sum()
            }
        }
    }

    /// The optimum.
    pub fn xopt(&self) -> &[f64] {
        &self.xopt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_function_is_zero_at_its_optimum_and_positive_elsewhere() {
        for f in [
            BbobFunction::Sphere,
            BbobFunction::Rosenbrock,
            BbobFunction::Ellipsoid,
        ] {
            let inst = BbobInstance::new(f, 10, 3);
            assert!(inst.eval(inst.xopt()).abs() < 1e-12, "{f:?}");
            let mut x = inst.xopt().to_vec();
            x[2] += 0.1;
            assert!(inst.eval(&x) > 0.0);
        }
    }
}
