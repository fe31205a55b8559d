//! DMP kick trajectories: imitation of B-Human's 2015 demonstration, the behaviours the paper
//! promises, and the Bézier reference kick.

use nao_kick_sim::motion::bezier::{BezierKick, Continuity};
use nao_kick_sim::motion::demo_io::{parse_demo_csv, read_demo_csv};
use nao_kick_sim::motion::{Demonstration, DerivativeSource, Dmp, DmpSettings, Integrator};
use std::path::PathBuf;

fn kicks() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/kicks")
}

fn judy() -> Demonstration {
    read_demo_csv(&kicks().join("judy_kick_demo_2015.csv")).unwrap()
}

fn rms(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

/// Rollout sampled at the demo's times: (positions per dim, final position, final velocity).
fn rollout(dmp: &Dmp) -> (Vec<Vec<f64>>, Vec<f64>, Vec<f64>) {
    let mut e = dmp.start();
    let r = dmp.rollout(&mut e, dmp.tau);
    let cols = (0..3).map(|k| r.iter().map(|s| s.1[k]).collect()).collect();
    let last = r.last().unwrap();
    (cols, last.1.clone(), last.2.clone())
}

#[test]
fn imitating_the_2015_demo_with_bhuman_settings_reproduces_it() {
    let demo = judy();
    let dmp = Dmp::imitate(&demo, &DmpSettings::bhuman_2015()).unwrap();
    assert_eq!(dmp.flat_weights().len(), 105);
    let (cols, end, _) = rollout(&dmp);
    assert_reproduces_demo(&demo, &cols, &end);
}

/// The bounds on a reproduction of the 2015 demo (data in mm): 2.5 mm RMS in x and z,
/// the end within 5 mm of (46.2, 0, 37.0).
fn assert_reproduces_demo(demo: &Demonstration, cols: &[Vec<f64>], end: &[f64]) {
    let x: Vec<f64> = demo.y.iter().map(|r| r[0]).collect();
    let z: Vec<f64> = demo.y.iter().map(|r| r[2]).collect();
    let (rx, rz) = (rms(&cols[0], &x), rms(&cols[2], &z));
    assert!(rx <= 2.5 && rz <= 2.5, "RMS x {rx:.2} mm, z {rz:.2} mm");
    let d = ((end[0] - 46.2).powi(2) + end[1].powi(2) + (end[2] - 37.0).powi(2)).sqrt();
    assert!(d <= 5.0, "end {end:?} is {d:.2} mm from (46.2, 0, 37.0)");
}

/// With the refined integrator and the ridge fit, the final velocity is the demonstrated one
/// when the accelerations are taken from the demo's velocity column. The demo's own acceleration
/// column ends with an exact 0 (the moving target's end condition) while its velocity column still
/// rises by 200 mm/s in z over the last 10 ms (20 m/s²); imitating that acceleration column ends
/// at ≈ −420 mm/s, the accelerations of the velocity column end at the printed −297 mm/s.
#[test]
fn with_a_refined_integrator_the_final_velocity_is_the_demonstrated_one() {
    let settings = DmpSettings {
        integrator: Integrator::Rk4,
        substeps: 20,
        ridge: Some(1e-6),
        ..DmpSettings::bhuman_2015()
    };
    let demo = judy().with_derivatives(DerivativeSource::FromVelocity);
    let dmp = Dmp::imitate(&demo, &settings).unwrap();
    let (cols, end, v) = rollout(&dmp);
    // issue bound: 3 % of the demonstrated (1993, −297) mm/s
    assert!((v[0] - 1993.0).abs() <= 0.03 * 1993.0, "vx {}", v[0]);
    assert!((v[2] + 297.0).abs() <= 0.03 * 297.0, "vz {}", v[2]);
    // and the fit still reproduces the path
    assert_reproduces_demo(&demo, &cols, &end);

    // the acceleration column as given ends well short of −297 in z: the disagreement above
    let dmp = Dmp::imitate(&judy(), &settings).unwrap();
    let (_, _, v) = rollout(&dmp);
    assert!(v[2] < -380.0, "vz with the given accelerations {}", v[2]);
}

fn paper_dmp() -> Dmp {
    let settings = DmpSettings {
        integrator: Integrator::Rk4,
        substeps: 10,
        ridge: Some(1e-6),
        ..DmpSettings::bhuman_2015()
    };
    Dmp::imitate(&judy(), &settings).unwrap()
}

#[test]
fn the_goal_velocity_is_reached_for_several_values() {
    let dmp = paper_dmp();
    for gx in [500.0, 1000.0, 1993.0, 3000.0] {
        let mut e = dmp.start();
        e.set_goal_velocity(&[gx, 0.0, -297.0]).unwrap();
        let r = dmp.rollout(&mut e, dmp.tau);
        let v = &r.last().unwrap().2;
        // issue bound: 2 %
        assert!((v[0] - gx).abs() <= 0.02 * gx, "ġ = {gx}: reached {}", v[0]);
    }
}

#[test]
fn temporal_scaling_keeps_the_shape_of_the_path() {
    let dmp = paper_dmp();
    let mut e = dmp.start();
    let base = dmp.rollout(&mut e, dmp.tau);
    for k in [0.5, 2.0] {
        let mut e = dmp.scaled_start(k).unwrap();
        let cycles = (k * dmp.tau / dmp.settings.dt_s).round() as usize;
        let mut scaled = vec![e.y.clone()];
        for _ in 0..cycles {
            e.step();
            scaled.push(e.y.clone());
        }
        // compare at shared instants t' = k·t; 0.5 mm covers the integration error at 10 ms cycles
        let mut worst: f64 = 0.0;
        for (i, b) in base.iter().enumerate() {
            let j = (i as f64 * k).round() as usize;
            if (i as f64 * k - j as f64).abs() > 1e-9 || j >= scaled.len() {
                continue;
            }
            for d in 0..3 {
                worst = worst.max((scaled[j][d] - b.1[d]).abs());
            }
        }
        assert!(worst < 0.5, "τ×{k}: path differs by {worst} mm");
    }
}

#[test]
fn moving_the_goal_mid_execution_gives_no_jump() {
    let dmp = paper_dmp();
    let mut e = dmp.start();
    let mut prev = (e.y.clone(), e.velocity());
    let mut worst_dy: f64 = 0.0;
    let mut worst_dv: f64 = 0.0;
    let mut worst_dy_changed: f64 = 0.0;
    let mut worst_dv_changed: f64 = 0.0;
    for i in 0..96 {
        let changed = i == 40 || i == 70;
        if i == 40 {
            e.set_goal(&[80.0, 20.0, 30.0]).unwrap();
        }
        if i == 70 {
            e.set_duration(1.2).unwrap();
        }
        e.step();
        let now = (e.y.clone(), e.velocity());
        for d in 0..3 {
            let dy = (now.0[d] - prev.0[d]).abs();
            let dv = (now.1[d] - prev.1[d]).abs();
            if changed {
                worst_dy_changed = worst_dy_changed.max(dy);
                worst_dv_changed = worst_dv_changed.max(dv);
            } else {
                worst_dy = worst_dy.max(dy);
                worst_dv = worst_dv.max(dv);
            }
        }
        prev = now;
    }
    // a change moves position and velocity by no more than an ordinary 10 ms step does
    assert!(worst_dy_changed <= worst_dy && worst_dv_changed <= worst_dv,
        "at the change: Δy {worst_dy_changed}, Δv {worst_dv_changed}; elsewhere {worst_dy}, {worst_dv}");
}

fn wind_up(dmp: &Dmp, gx: f64, use_a: bool) -> f64 {
    let mut e = dmp.start();
    e.set_goal_velocity(&[gx, 0.0, dmp.goal_velocity[2]])
        .unwrap();
    if !use_a {
        e.set_a_scale(&[1.0, 1.0, 1.0]).unwrap();
    }
    let r = dmp.rollout(&mut e, dmp.tau);
    // the wind-up: how far the foot swings back behind its start before the strike
    r.iter().map(|s| -(s.1[0] - dmp.y0[0])).fold(0.0, f64::max)
}

#[test]
fn with_a_a_faster_goal_velocity_winds_up_longer_and_zero_removes_the_wind_up() {
    let dmp = paper_dmp();
    let demo = wind_up(&dmp, dmp.goal_velocity[0], true);
    let faster = wind_up(&dmp, 1.5 * dmp.goal_velocity[0], true);
    let zero = wind_up(&dmp, 0.0, true);
    assert!(demo > 5.0, "the demo winds up ({demo} mm)");
    assert!(faster > 1.2 * demo, "faster {faster} vs {demo}");
    assert!(zero < 0.1 * demo, "ġ = 0 still winds up {zero} mm");
}

#[test]
fn ridge_regression_also_reproduces_the_demo() {
    let demo = judy();
    let settings = DmpSettings {
        ridge: Some(1e-6),
        integrator: Integrator::Rk4,
        ..DmpSettings::bhuman_2015()
    };
    let dmp = Dmp::imitate(&demo, &settings).unwrap();
    let (cols, _, _) = rollout(&dmp);
    let x: Vec<f64> = demo.y.iter().map(|r| r[0]).collect();
    assert!(rms(&cols[0], &x) < 2.5);
}

#[test]
fn imitation_without_derivatives_uses_differences_and_still_fits() {
    let mut demo = judy();
    demo.yd = None;
    demo.ydd = None;
    let dmp = Dmp::imitate(
        &demo,
        &DmpSettings {
            integrator: Integrator::Rk4,
            ..DmpSettings::bhuman_2015()
        },
    )
    .unwrap();
    let (cols, _, _) = rollout(&dmp);
    let x: Vec<f64> = demo.y.iter().map(|r| r[0]).collect();
    // finite differences of a 10 ms sampled demo smooth the ends; 4 mm
    assert!(rms(&cols[0], &x) < 4.0, "{}", rms(&cols[0], &x));
}

#[test]
fn bad_dmp_input_is_an_error() {
    let demo = judy();
    let mut short = demo.clone();
    short.t.truncate(3);
    short.y.truncate(3);
    short.yd = None;
    short.ydd = None;
    assert!(Dmp::imitate(&short, &DmpSettings::default()).is_err());
    let mut nan = demo.clone();
    nan.y[5][0] = f64::NAN;
    assert!(Dmp::imitate(&nan, &DmpSettings::default())
        .unwrap_err()
        .to_string()
        .contains("not finite"));
    let mut mismatched = demo.clone();
    mismatched.y.pop();
    assert!(Dmp::imitate(&mismatched, &DmpSettings::default()).is_err());
    let dmp = Dmp::imitate(&demo, &DmpSettings::default()).unwrap();
    let mut e = dmp.start();
    assert!(e.set_duration(0.0).is_err());
    assert!(e.set_duration(-1.0).is_err());
    assert!(e.set_goal(&[1.0, f64::NAN, 0.0]).is_err());
    assert!(e.set_goal(&[1.0, 0.0]).is_err());
    assert!(Dmp::imitate(
        &demo,
        &DmpSettings {
            n_weights: 1,
            ..Default::default()
        }
    )
    .is_err());
    assert!(parse_demo_csv("t,x,y,z\n0,0,0,0\n", "x.csv").is_err());
}

#[test]
fn the_bezier_kick_in_bhuman_mode_matches_the_sampled_reference_and_hits_every_via_point() {
    let mut spec = BezierKick::default_forward().spec;
    spec.continuity = Continuity::Bhuman;
    let k = BezierKick::from_spec(spec, "test").unwrap();
    let text =
        std::fs::read_to_string(kicks().join("kickForwardFast_rightfoot_100Hz.csv")).unwrap();
    let mut n = 0;
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let (p, vel) = k.sample(v[0]);
        for d in 0..3 {
            // the reference is printed with 6 significant digits: 1e-3 mm, 1e-2 mm/s
            assert!(
                (p[d] * 1e3 - v[1 + d]).abs() < 2e-3,
                "t {} dim {d}: {} vs {}",
                v[0],
                p[d] * 1e3,
                v[1 + d]
            );
            assert!(
                (vel[d] * 1e3 - v[4 + d]).abs() < 2e-2,
                "t {} dim {d}: v {} vs {}",
                v[0],
                vel[d] * 1e3,
                v[4 + d]
            );
        }
        n += 1;
    }
    assert_eq!(n, 181);
    for ((_, end), ph) in k.phase_times().iter().zip(&k.spec.phase) {
        let (p, _) = k.sample(*end);
        for d in 0..3 {
            assert!((p[d] * 1e3 - ph.tra2_mm[d]).abs() < 1e-9);
        }
    }
}

#[test]
fn the_bezier_kick_is_c1_even_when_via_points_have_their_own_tangents() {
    let k = BezierKick::default_forward();
    assert_c1(&k);
    let mut spec = k.spec.clone();
    for (i, ph) in spec.phase.iter_mut().enumerate() {
        ph.tra1_mm[0] += 10.0 * (i as f64 + 1.0); // tra1 ≠ tra2: the foot passes via points moving
    }
    assert_c1(&BezierKick::from_spec(spec, "test").unwrap());
    // and the C¹ curve hits every via point at its time too
    for ((_, end), ph) in k.phase_times().iter().zip(&k.spec.phase) {
        let (p, _) = k.sample(*end);
        assert!((p * 1e3 - nalgebra::Vector3::from(ph.tra2_mm)).norm() < 1e-9);
    }
}

fn assert_c1(k: &BezierKick) {
    for (start, _) in k.phase_times().iter().skip(1) {
        let (p0, v0) = k.sample(start - 1e-9);
        let (p1, v1) = k.sample(start + 1e-9);
        assert!((p1 - p0).norm() < 1e-7);
        assert!(
            (v1 - v0).norm() < 1e-5,
            "velocity jumps at {start}: {v0:?} vs {v1:?}"
        );
    }
}
