//! Normality statistics as R computes them: Shapiro–Wilk (Royston's AS R94, R's `swilk.c`, also
//! scipy's `shapiro`), Shapiro–Francia (nortest's `sf.test`), and Royston's H test for
//! multivariate normality as the MVN package computes it (Shapiro–Wilk per variable, switching to
//! Shapiro–Francia where the kurtosis n·Σd⁴/(Σd²)² exceeds 3; Royston 1983/1992 transformation;
//! the correlation-adjusted equivalent degrees of freedom e; H ~ χ²_e).

use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};
use thiserror::Error;

/// Why a test cannot be computed.
#[derive(Debug, Error, PartialEq)]
pub enum StatsError {
    /// Too few or too many observations for the approximation.
    #[error("{test} needs {min}–{max} observations, got {n}")]
    SampleSize {
        test: &'static str,
        n: usize,
        min: usize,
        max: usize,
    },
    /// All values of a variable are equal.
    #[error("variable {0} has zero range")]
    ZeroRange(usize),
    /// A value is NaN or infinite.
    #[error("variable {var} has a non-finite value at row {row}")]
    NonFinite { var: usize, row: usize },
    /// Rows of unequal length.
    #[error("row {0} has {1} values, expected {2}")]
    Ragged(usize, usize, usize),
}

fn std_normal() -> Normal {
    Normal::new(0.0, 1.0).expect("standard normal")
}

fn qnorm(p: f64) -> f64 {
    std_normal().inverse_cdf(p)
}

fn pnorm(x: f64) -> f64 {
    std_normal().cdf(x)
}

/// c₀ + c₁x + c₂x² + …
fn poly(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, ci| acc * x + ci)
}

/// Shapiro–Wilk W and its p-value (AS R94; 3 ≤ n ≤ 5000).
pub fn shapiro_wilk(data: &[f64]) -> Result<(f64, f64), StatsError> {
    let n = data.len();
    if !(3..=5000).contains(&n) {
        return Err(StatsError::SampleSize {
            test: "Shapiro–Wilk",
            n,
            min: 3,
            max: 5000,
        });
    }
    if let Some(row) = data.iter().position(|v| !v.is_finite()) {
        return Err(StatsError::NonFinite { var: 0, row });
    }
    let mut x = data.to_vec();
    x.sort_by(f64::total_cmp);
    let an = n as f64;
    let nn2 = n / 2;
    // a[1..=nn2], 1-based as in AS R94
    let mut a = vec![0.0; nn2 + 1];
    const C1: [f64; 6] = [0.0, 0.221157, -0.147981, -2.07119, 4.434685, -2.706056];
    const C2: [f64; 6] = [0.0, 0.042981, -0.293762, -1.752461, 5.682633, -3.582633];
    if n == 3 {
        a[1] = 0.5f64.sqrt();
    } else {
        let an25 = an + 0.25;
        let mut summ2 = 0.0;
        // a(i) = Φ⁻¹((i − 3/8)/(n + 1/4)), negative for the lower half, as in AS R94
        for (i, ai) in a.iter_mut().enumerate().skip(1) {
            let m = qnorm((i as f64 - 0.375) / an25);
            *ai = m;
            summ2 += m * m;
        }
        summ2 *= 2.0;
        let ssumm2 = summ2.sqrt();
        let rsn = 1.0 / an.sqrt();
        let a1 = poly(&C1, rsn) - a[1] / ssumm2;
        let (i1, fac) = if n > 5 {
            let a2 = -a[2] / ssumm2 + poly(&C2, rsn);
            let fac = ((summ2 - 2.0 * a[1] * a[1] - 2.0 * a[2] * a[2])
                / (1.0 - 2.0 * a1 * a1 - 2.0 * a2 * a2))
                .sqrt();
            a[2] = a2;
            (3, fac)
        } else {
            (
                2,
                ((summ2 - 2.0 * a[1] * a[1]) / (1.0 - 2.0 * a1 * a1)).sqrt(),
            )
        };
        a[1] = a1;
        for ai in a.iter_mut().skip(i1) {
            *ai = -*ai / fac;
        }
    }
    let range = x[n - 1] - x[0];
    if range < 1e-19 {
        return Err(StatsError::ZeroRange(0));
    }
    // W as the squared correlation of the data with the coefficients (antisymmetric a)
    let coef = |i: usize| -> f64 {
        let j = n - 1 - i;
        match i.cmp(&j) {
            std::cmp::Ordering::Less => -a[1 + i],
            std::cmp::Ordering::Greater => a[1 + j],
            std::cmp::Ordering::Equal => 0.0,
        }
    };
    let sa = (0..n).map(coef).sum::<f64>() / an;
    let sx = x.iter().map(|v| v / range).sum::<f64>() / an;
    let (mut ssa, mut ssx, mut sax) = (0.0, 0.0, 0.0);
    for (i, xi) in x.iter().enumerate() {
        let asa = coef(i) - sa;
        let xsx = xi / range - sx;
        ssa += asa * asa;
        ssx += xsx * xsx;
        sax += asa * xsx;
    }
    let ssassx = (ssa * ssx).sqrt();
    let w1 = (ssassx - sax) * (ssassx + sax) / (ssa * ssx);
    let w = 1.0 - w1;
    if n == 3 {
        let pi6 = 6.0 / std::f64::consts::PI;
        let stqr = std::f64::consts::PI / 3.0;
        return Ok((w, (pi6 * (w.sqrt().asin() - stqr)).max(0.0)));
    }
    let y = w1.ln();
    let p = if n <= 11 {
        let gamma = poly(&[-2.273, 0.459], an);
        if y >= gamma {
            1e-99
        } else {
            let y = -(gamma - y).ln();
            let m = poly(&[0.544, -0.39978, 0.025054, -6.714e-4], an);
            let s = poly(&[1.3822, -0.77857, 0.062767, -0.0020322], an).exp();
            1.0 - pnorm((y - m) / s)
        }
    } else {
        let xx = an.ln();
        let m = poly(&[-1.5861, -0.31082, -0.083751, 0.0038915], xx);
        let s = poly(&[-0.4803, -0.082676, 0.0030302], xx).exp();
        1.0 - pnorm((y - m) / s)
    };
    Ok((w, p))
}

/// Shapiro–Francia W' and its p-value (nortest's `sf.test`; 5 ≤ n ≤ 5000).
pub fn shapiro_francia(data: &[f64]) -> Result<(f64, f64), StatsError> {
    let n = data.len();
    if !(5..=5000).contains(&n) {
        return Err(StatsError::SampleSize {
            test: "Shapiro–Francia",
            n,
            min: 5,
            max: 5000,
        });
    }
    let mut x = data.to_vec();
    x.sort_by(f64::total_cmp);
    let an = n as f64;
    let y: Vec<f64> = (1..=n)
        .map(|i| qnorm((i as f64 - 0.375) / (an + 0.25)))
        .collect();
    let w = correlation(&x, &y).powi(2);
    let u = an.ln();
    let v = u.ln();
    let mu = -1.2725 + 1.0521 * (v - u);
    let sig = 1.0308 - 0.26758 * (v + 2.0 / u);
    let z = ((1.0 - w).ln() - mu) / sig;
    Ok((w, 1.0 - pnorm(z)))
}

fn correlation(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    sxy / (sxx * syy).sqrt()
}

/// Non-excess kurtosis n·Σd⁴/(Σd²)² (the `moments` package's, as MVN uses).
pub fn kurtosis(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let s2: f64 = x.iter().map(|v| (v - m).powi(2)).sum();
    let s4: f64 = x.iter().map(|v| (v - m).powi(4)).sum();
    n * s4 / (s2 * s2)
}

/// Result of Royston's test.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Royston {
    /// H statistic.
    #[serde(rename = "H")]
    pub h: f64,
    /// Equivalent degrees of freedom.
    pub e: f64,
    /// p-value, 1 − χ²_e(H).
    pub p: f64,
    /// p > α (α = 0.05 unless said otherwise).
    pub normal: bool,
    /// The univariate W per variable, and whether Shapiro–Francia was used for it.
    pub w: Vec<(f64, bool)>,
}

/// Royston's H test of multivariate normality (`rows`: observations × variables), as MVN does
/// it. `francia_switch` uses Shapiro–Francia for variables with kurtosis > 3 (MVN's behaviour);
/// off, Shapiro–Wilk is used throughout.
pub fn royston(rows: &[Vec<f64>], alpha: f64, francia_switch: bool) -> Result<Royston, StatsError> {
    let n = rows.len();
    if !(4..=2000).contains(&n) {
        return Err(StatsError::SampleSize {
            test: "Royston's H",
            n,
            min: 4,
            max: 2000,
        });
    }
    let p = rows[0].len();
    for (i, r) in rows.iter().enumerate() {
        if r.len() != p {
            return Err(StatsError::Ragged(i, r.len(), p));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(StatsError::NonFinite { var: j, row: i });
        }
    }
    let cols: Vec<Vec<f64>> = (0..p)
        .map(|j| rows.iter().map(|r| r[j]).collect())
        .collect();
    let an = n as f64;
    let mut z = Vec::with_capacity(p);
    let mut ws = Vec::with_capacity(p);
    for (j, c) in cols.iter().enumerate() {
        let range = c.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - c.iter().cloned().fold(f64::INFINITY, f64::min);
        if range < 1e-19 {
            return Err(StatsError::ZeroRange(j));
        }
        let sf = francia_switch && kurtosis(c) > 3.0;
        let (w, _) = if sf {
            shapiro_francia(c)?
        } else {
            shapiro_wilk(c)?
        };
        ws.push((w, sf));
        let zj = if n <= 11 {
            let g = -2.273 + 0.459 * an;
            let m = 0.5440 - 0.39978 * an + 0.025054 * an.powi(2) - 0.0006714 * an.powi(3);
            let s = (1.3822 - 0.77857 * an + 0.062767 * an.powi(2) - 0.0020322 * an.powi(3)).exp();
            (-(g - (1.0 - w).ln()).ln() - m) / s
        } else {
            let x = an.ln();
            let m = -1.5861 - 0.31082 * x - 0.083751 * x.powi(2) + 0.0038915 * x.powi(3);
            let s = (-0.4803 - 0.082676 * x + 0.0030302 * x.powi(2)).exp();
            ((1.0 - w).ln() - m) / s
        };
        z.push(zj);
    }
    // correlation-adjusted equivalent degrees of freedom
    let l = an.ln();
    let nu = 0.21364 + 0.015124 * l * l - 0.0018034 * l.powi(3);
    let (u, lexp) = (0.715, 5);
    let mut total = 0.0;
    for a in &cols {
        for b in &cols {
            let c = correlation(a, b).clamp(-1.0, 1.0);
            total += c.powi(lexp) * (1.0 - u * (1.0 - c).powf(u) / nu);
        }
    }
    let e = if p > 1 {
        let mc = (total - p as f64) / ((p * p - p) as f64);
        p as f64 / (1.0 + (p as f64 - 1.0) * mc)
    } else {
        1.0
    };
    let sum_r: f64 = z.iter().map(|zj| qnorm(pnorm(-zj) / 2.0).powi(2)).sum();
    let h = e * sum_r / p as f64;
    let chi = ChiSquared::new(e).map_err(|_| StatsError::SampleSize {
        test: "Royston's H (degrees of freedom)",
        n,
        min: 4,
        max: 2000,
    })?;
    let pv = 1.0 - chi.cdf(h);
    Ok(Royston {
        h,
        e,
        p: pv,
        normal: pv > alpha,
        w: ws,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    fn setosa() -> Vec<Vec<f64>> {
        let text = include_str!("../../shared/reference/stats/iris_setosa.csv");
        text.lines()
            .skip(1)
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
            .collect()
    }

    // 5 digits: relative 5e-6 (the reference values are printed to 5–7 significant digits)
    const FIVE: f64 = 5e-6;

    #[test]
    #[allow(clippy::approx_constant)] // 3.14 is a data value of the reference vector
    fn shapiro_wilk_matches_the_reference_vectors_to_five_digits() {
        let x = [
            0.11, 7.87, 4.61, 10.14, 7.95, 3.14, 0.46, 4.43, 0.21, 4.75, 0.71, 1.52, 3.24, 0.93,
            0.42, 4.97, 9.53, 4.55, 0.47, 6.66,
        ];
        let (w, p) = shapiro_wilk(&x).unwrap();
        assert!(
            close(w, 0.9004729, FIVE) && close(p, 0.0420896, FIVE),
            "{w} {p}"
        );
        let (w, p) = shapiro_wilk(&[38.7, 41.5, 43.8, 44.5, 45.5, 46.0, 47.7, 58.0]).unwrap();
        assert!(
            close(w, 0.8729732, FIVE) && close(p, 0.1611316, FIVE),
            "{w} {p}"
        );
        let sl: Vec<f64> = setosa().iter().map(|r| r[0]).collect();
        let (w, p) = shapiro_wilk(&sl).unwrap();
        assert!(
            close(w, 0.9776985, FIVE) && close(p, 0.4595131, FIVE),
            "{w} {p}"
        );
    }

    #[test]
    fn royston_matches_mvn_on_the_setosa_examples_to_five_digits() {
        let all = setosa();
        let r = royston(&all, 0.05, true).unwrap();
        let w: Vec<f64> = r.w.iter().map(|x| x.0).collect();
        let expected_w = [0.97770, 0.96409, 0.94903, 0.79517];
        for (a, b) in w.iter().zip(expected_w) {
            assert!((a - b).abs() < 5e-6, "W {w:?}");
        }
        assert_eq!(
            r.w.iter().map(|x| x.1).collect::<Vec<_>>(),
            [false, true, true, true]
        );
        assert!(
            close(r.h, 31.518027, FIVE)
                && close(r.e, 3.923160, FIVE)
                && close(r.p, 2.187653e-6, FIVE),
            "{r:?}"
        );
        assert!(!r.normal);
        let two: Vec<Vec<f64>> = all.iter().map(|r| r[..2].to_vec()).collect();
        let r = royston(&two, 0.05, true).unwrap();
        assert!(
            close(r.h, 2.698277, FIVE) && close(r.e, 1.915184, FIVE) && close(r.p, 0.2445737, FIVE),
            "{r:?}"
        );
        assert!(r.normal);
        let r = royston(&two, 0.05, false).unwrap();
        assert!(
            close(r.h, 1.68163, FIVE) && close(r.p, 0.41162, 2e-5),
            "{r:?}"
        );
    }

    #[test]
    fn bad_samples_are_errors() {
        assert!(matches!(
            shapiro_wilk(&[1.0, 2.0]),
            Err(StatsError::SampleSize { .. })
        ));
        assert_eq!(shapiro_wilk(&[1.0; 10]), Err(StatsError::ZeroRange(0)));
        assert!(matches!(
            royston(&vec![vec![1.0, f64::NAN]; 20], 0.05, true),
            Err(StatsError::NonFinite { .. })
        ));
        let mut ragged = vec![vec![1.0, 2.0]; 20];
        ragged[3] = vec![1.0];
        assert_eq!(
            royston(&ragged, 0.05, true).unwrap_err(),
            StatsError::Ragged(3, 1, 2)
        );
    }

    #[test]
    fn royston_accepts_bivariate_normal_samples_and_rejects_a_ring() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal, Uniform};
        let (mut normal_ok, mut ring_ok) = (0, 0);
        let reps = 200;
        for seed in 0..reps {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            // correlated bivariate normal, n = 30
            let s: Vec<Vec<f64>> = (0..30)
                .map(|_| {
                    let a: f64 = StandardNormal.sample(&mut rng);
                    let b: f64 = StandardNormal.sample(&mut rng);
                    vec![0.3 + 0.05 * a, -0.1 + 0.03 * (0.6 * a + 0.8 * b)]
                })
                .collect();
            if royston(&s, 0.05, true).unwrap().normal {
                normal_ok += 1;
            }
            // uniform on a ring of radius 1 (angle uniform), n = 30
            let ang = Uniform::new(0.0, std::f64::consts::TAU).unwrap();
            let r: Vec<Vec<f64>> = (0..30)
                .map(|_| {
                    let t = ang.sample(&mut rng);
                    vec![t.cos(), t.sin()]
                })
                .collect();
            if royston(&r, 0.05, true).unwrap().normal {
                ring_ok += 1;
            }
        }
        let (fn_, fr) = (normal_ok as f64 / reps as f64, ring_ok as f64 / reps as f64);
        println!("bivariate normal judged normal: {fn_}; ring judged normal: {fr}");
        assert!(fn_ >= 0.9, "normal judged normal in {fn_}");
        assert!(fr <= 0.2, "ring judged normal in {fr}");
    }
}
