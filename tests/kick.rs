//! The kick engine's balance on the simulated robot (work in progress: the full kick does not
//! yet stay up; see the issue notes). What holds today is tested here.

use nalgebra::Vector3;
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::kick_engine::{KickSettings, KickTrajectory};
use nao_kick_sim::motion::kick_run::run_kick;
use nao_kick_sim::{World, WorldConfig};

/// Lifts the kick foot 2 cm (and 15 mm inward), holds it 2 s, sets it down.
struct Lift;

impl KickTrajectory for Lift {
    fn duration(&self) -> f64 {
        3.0
    }
    fn offset(&self, t: f64) -> Vector3<f64> {
        let s = (t / 0.5).min(1.0) * (1.0 - ((t - 2.5) / 0.5).clamp(0.0, 1.0));
        Vector3::new(0.0, 0.015 * s, 0.02 * s)
    }
}

#[test]
fn the_engine_shifts_onto_one_leg_and_stands_on_it_for_two_seconds() {
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    for side in [Side::Right, Side::Left] {
        w.reset(0);
        let o = run_kick(&mut w, &kin, &Lift, side, KickSettings::default(), 0.5, None).unwrap();
        assert!(o.fell.is_none(), "{side:?}: {:?}", o.fell);
        // 10° bounds the sway of the compliant (kp = 80 N·m/rad) support leg; measured ≈ 5°
        assert!(o.max_torso_tilt_deg < 10.0, "{side:?}: tilt {}", o.max_torso_tilt_deg);
        // the contact-force ZMP stays within 5 mm of the support polygon (measured < 1 mm)
        assert!(o.max_zmp_outside_m < 0.005, "{side:?}: ZMP outside by {}", o.max_zmp_outside_m);
    }
}

#[test]
fn a_bad_kick_request_is_an_error_before_anything_moves() {
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let bad = KickSettings { shift_s: -1.0, ..Default::default() };
    let t0 = w.time();
    assert!(run_kick(&mut w, &kin, &Lift, Side::Right, bad, 0.5, None).is_err());
    assert_eq!(w.time(), t0);
}

#[test]
fn right_kicks_hit_the_ball_and_stay_up_with_the_balancer_and_fall_without_it() {
    use nao_kick_sim::motion::bezier::BezierKick;
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let kick = BezierKick::from_file(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/kicks/sim_forward.toml"))).unwrap();
    let mut open_loop_failures = 0;
    for (i, dx) in [-0.01, -0.005, 0.0, 0.005, 0.01].iter().enumerate() {
        for balance in [true, false] {
            w.reset(i as u64);
            let p = w.ball_start() + Vector3::new(*dx, -dx, 0.0);
            w.set_ball(p, Vector3::zeros(), false).unwrap();
            let s = KickSettings { balance, ..Default::default() };
            let o = run_kick(&mut w, &kin, &kick, Side::Right, s, 3.0, None).unwrap();
            if balance {
                assert!(o.fell.is_none() && o.hit, "ball offset {dx}: {o:?}");
                assert!(o.max_zmp_outside_m < 0.005, "ball offset {dx}: ZMP outside by {}", o.max_zmp_outside_m);
            } else if o.fell.is_some() || o.max_zmp_outside_m > 0.005 {
                open_loop_failures += 1;
            }
        }
    }
    assert!(open_loop_failures >= 1, "the open-loop kick never failed: the balancer shows nothing");
}

/// The DMP imitation stays up for ball offsets of ±1 cm and hits the ball where it lies nominally;
/// its smoothed strike reaches less far than the Bézier kick's and misses a ball 1 cm further away
/// (an open shortfall of the kick engine, see the issue notes).
#[test]
fn the_dmp_imitation_of_the_kick_stays_up_and_hits_the_nominal_ball() {
    use nao_kick_sim::motion::bezier::BezierKick;
    use nao_kick_sim::motion::dmp_kick::DmpKick;
    use nao_kick_sim::motion::DmpSettings;
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let bez = BezierKick::from_file(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/kicks/sim_forward.toml"))).unwrap();
    let kick = DmpKick::imitate(&bez, &DmpSettings { n_weights: 60, final_phase: 0.1, ..DmpSettings::default() }).unwrap();
    for (i, dx) in [-0.01, 0.0, 0.01].iter().enumerate() {
        w.reset(i as u64);
        let p = w.ball_start() + Vector3::new(*dx, *dx, 0.0);
        w.set_ball(p, Vector3::zeros(), false).unwrap();
        let o = run_kick(&mut w, &kin, &kick, Side::Right, KickSettings::default(), 3.0, None).unwrap();
        assert!(o.fell.is_none(), "ball offset {dx}: {o:?}");
        if *dx == 0.0 {
            assert!(o.hit, "the nominal ball is missed: {o:?}");
        }
    }
}
