//! Fifth-order polynomials between two (position, velocity, acceleration) states: the DMP's
//! moving target.

/// p(t) = Σ c_k (t − t0)^k for t in [t0, t1]; beyond t1 it continues with constant velocity
/// (p(t1) + ṗ(t1)(t − t1), zero acceleration), before t0 it holds p(t0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quintic {
    c: [f64; 6],
    t0: f64,
    t1: f64,
}

impl Quintic {
    /// The polynomial from (p0, v0, a0) at t0 to (p1, v1, a1) at t1 (t1 > t0).
    pub fn new(
        t0: f64,
        t1: f64,
        (p0, v0, a0): (f64, f64, f64),
        (p1, v1, a1): (f64, f64, f64),
    ) -> Self {
        let t = t1 - t0;
        let (t2, t3, t4, t5) = (t * t, t * t * t, t * t * t * t, t * t * t * t * t);
        // closed form of the boundary-value problem in local time
        let c3 =
            (20.0 * (p1 - p0) - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3);
        let c4 = (30.0 * (p0 - p1) + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2)
            / (2.0 * t4);
        let c5 = (12.0 * (p1 - p0) - 6.0 * (v1 + v0) * t - (a0 - a1) * t2) / (2.0 * t5);
        Quintic {
            c: [p0, v0, 0.5 * a0, c3, c4, c5],
            t0,
            t1,
        }
    }

    /// End time.
    pub fn end(&self) -> f64 {
        self.t1
    }

    fn eval_local(&self, tau: f64) -> (f64, f64, f64) {
        let c = &self.c;
        let p = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))));
        let v =
            c[1] + tau * (2.0 * c[2] + tau * (3.0 * c[3] + tau * (4.0 * c[4] + tau * 5.0 * c[5])));
        let a = 2.0 * c[2] + tau * (6.0 * c[3] + tau * (12.0 * c[4] + tau * 20.0 * c[5]));
        (p, v, a)
    }

    /// (position, velocity, acceleration) at time t.
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        if t <= self.t0 {
            let (p, _, _) = self.eval_local(0.0);
            return (p, self.c[1], 2.0 * self.c[2]);
        }
        if t >= self.t1 {
            let (p, v, _) = self.eval_local(self.t1 - self.t0);
            return (p + v * (t - self.t1), v, 0.0);
        }
        self.eval_local(t - self.t0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_meets_both_boundary_states() {
        let q = Quintic::new(0.3, 1.1, (1.0, -2.0, 3.0), (4.0, 5.0, -6.0));
        let (p, v, a) = q.eval(0.3 + 1e-12);
        assert!((p - 1.0).abs() < 1e-9 && (v + 2.0).abs() < 1e-9 && (a - 3.0).abs() < 1e-6);
        let (p, v, a) = q.eval(1.1 - 1e-12);
        assert!((p - 4.0).abs() < 1e-9 && (v - 5.0).abs() < 1e-8 && (a + 6.0).abs() < 1e-6);
    }
}
