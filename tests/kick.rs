//! The kick engine on the simulated robot: standing on one leg, the balanced Bézier and DMP
//! kicks on both legs, the open-loop comparison, the foot–ball contact and the strike step.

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
        let o = run_kick(
            &mut w,
            &kin,
            &Lift,
            side,
            KickSettings::default(),
            0.5,
            None,
        )
        .unwrap();
        assert!(o.fell.is_none(), "{side:?}: {:?}", o.fell);
        // 10° bounds the sway of the compliant (kp = 80 N·m/rad) support leg; measured ≈ 5°
        assert!(
            o.max_torso_tilt_deg < 10.0,
            "{side:?}: tilt {}",
            o.max_torso_tilt_deg
        );
        // the contact-force ZMP stays inside the support polygon (1 µm: float rounding)
        assert!(
            o.max_zmp_outside_m < 1e-6,
            "{side:?}: ZMP outside by {}",
            o.max_zmp_outside_m
        );
    }
}

#[test]
fn a_bad_kick_request_is_an_error_before_anything_moves() {
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let bad = KickSettings {
        shift_s: -1.0,
        ..Default::default()
    };
    let t0 = w.time();
    assert!(run_kick(&mut w, &kin, &Lift, Side::Right, bad, 0.5, None).is_err());
    assert_eq!(w.time(), t0);
}

/// Tolerance on the ZMP leaving the polygon: 1 µm, float rounding only. The contact ZMP is the
/// centre of pressure of the sole contact points, all taken in the support sole's frame, and the
/// polygon is the hull of the loaded soles, so a centre of pressure outside it would be a bug.
const ZMP_TOLERANCE_M: f64 = 1e-6;

/// The DMP imitation of the forward kick, as `nao-kick kick --dmp` makes it.
fn imitated_dmp() -> nao_kick_sim::motion::dmp_kick::DmpKick {
    nao_kick_sim::motion::dmp_kick::DmpKick::imitate(
        &forward_kick(),
        &nao_kick_sim::motion::DmpSettings {
            n_weights: 30,
            final_phase: 0.1,
            ..Default::default()
        },
    )
    .unwrap()
}

/// The robot stayed up, hit the ball, and the contact ZMP never left the support polygon.
fn assert_up_and_hit(o: &nao_kick_sim::motion::kick_run::KickOutcome, side: Side, dx: f64) {
    assert!(
        o.fell.is_none() && o.hit,
        "{side:?}, ball offset {dx}: {o:?}"
    );
    assert!(
        o.max_zmp_outside_m < ZMP_TOLERANCE_M,
        "{side:?}, ball offset {dx}: ZMP outside by {}",
        o.max_zmp_outside_m
    );
}

/// Resets the world (seed `seed`) and moves the ball by `dx` forward and outward from its place
/// in front of the kick foot.
fn place_ball(w: &mut World, side: Side, seed: u64, dx: f64) {
    w.reset(seed);
    let sign = if side == Side::Right { -1.0 } else { 1.0 };
    let p = w.ball_start_for(side) + Vector3::new(dx, sign * dx, 0.0);
    w.set_ball(p, Vector3::zeros(), false).unwrap();
}

fn forward_kick() -> nao_kick_sim::motion::bezier::BezierKick {
    nao_kick_sim::motion::bezier::BezierKick::from_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/kicks/sim_forward.toml"
    )))
    .unwrap()
}

#[test]
fn kicks_on_either_leg_hit_the_ball_and_stay_up_with_the_balancer_and_fall_without_it() {
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let bezier = forward_kick();
    let dmp = imitated_dmp();
    // the open-loop failures are pooled over both kicks and legs, as the issue asks for "at
    // least one of those kicks"; measured with 30 random offsets each (`nao-kick kick
    // --no-balance [--dmp] --leg L --trials 30`): the DMP imitation on the right leg falls 30/30,
    // the other three stay up and inside the polygon
    let mut open_loop_failures = 0;
    let kicks: [&dyn KickTrajectory; 2] = [&bezier, &dmp];
    for (kick, side) in kicks
        .iter()
        .flat_map(|k| [(*k, Side::Right), (*k, Side::Left)])
    {
        for (i, dx) in [-0.01, -0.005, 0.0, 0.005, 0.01].iter().enumerate() {
            for balance in [true, false] {
                place_ball(&mut w, side, i as u64, *dx);
                let s = KickSettings {
                    balance,
                    ..Default::default()
                };
                let o = run_kick(&mut w, &kin, kick, side, s, 3.0, None).unwrap();
                if balance {
                    assert_up_and_hit(&o, side, *dx);
                    assert!(
                        o.distance_m > 0.2,
                        "{side:?}, ball offset {dx}: only {} m",
                        o.distance_m
                    );
                } else if o.fell.is_some() || o.max_zmp_outside_m > ZMP_TOLERANCE_M {
                    open_loop_failures += 1;
                }
            }
        }
    }
    assert!(
        open_loop_failures >= 1,
        "the open-loop kick never failed: the balancer shows nothing"
    );
}

/// The paper balances with the motor-model ZMP estimate (`[estimator] balance_with_motor_model`):
/// the DMP kick, the harder of the two for the balancer, stays up and hits on both legs with it.
#[test]
fn balancing_with_the_motor_model_estimate_keeps_the_robot_up() {
    let mut cfg = WorldConfig::embedded();
    cfg.estimator.balance_with_motor_model = true;
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let settings = KickSettings::for_world(&cfg);
    assert_eq!(
        settings.motors.len(),
        12,
        "the shipped leg motors drive the estimate"
    );
    let dmp = imitated_dmp();
    for side in [Side::Right, Side::Left] {
        for (i, dx) in [-0.01, 0.01].iter().enumerate() {
            place_ball(&mut w, side, i as u64, *dx);
            let o = run_kick(&mut w, &kin, &dmp, side, settings.clone(), 3.0, None).unwrap();
            assert_up_and_hit(&o, side, *dx);
        }
    }
}

/// The kick must not owe its success to one physics step size: at half the step (2.5 ms) the
/// balanced kick still stands and hits on both legs.
#[test]
fn the_balanced_kick_also_stands_at_half_the_physics_step() {
    let mut cfg = WorldConfig::embedded();
    cfg.physics.dt_s = 0.0025;
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let kick = forward_kick();
    for side in [Side::Right, Side::Left] {
        w.reset(0);
        w.set_ball(w.ball_start_for(side), Vector3::zeros(), false)
            .unwrap();
        let o = run_kick(
            &mut w,
            &kin,
            &kick,
            side,
            KickSettings::default(),
            3.0,
            None,
        )
        .unwrap();
        assert!(o.fell.is_none() && o.hit, "{side:?}: {o:?}");
        assert!(
            o.max_zmp_outside_m < ZMP_TOLERANCE_M,
            "{side:?}: ZMP outside by {}",
            o.max_zmp_outside_m
        );
    }
}

/// The DMP imitation hits the ball and stays up on both legs for ball offsets of ±1 cm.
#[test]
fn the_dmp_imitation_of_the_kick_stays_up_and_hits_the_ball_on_either_leg() {
    use nao_kick_sim::motion::dmp_kick::DmpKick;
    use nao_kick_sim::motion::DmpSettings;
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let kick = DmpKick::imitate(
        &forward_kick(),
        &DmpSettings {
            n_weights: 60,
            final_phase: 0.1,
            ..DmpSettings::default()
        },
    )
    .unwrap();
    for side in [Side::Right, Side::Left] {
        for (i, dx) in [-0.01, 0.0, 0.01].iter().enumerate() {
            place_ball(&mut w, side, i as u64, *dx);
            let o = run_kick(
                &mut w,
                &kin,
                &kick,
                side,
                KickSettings::default(),
                3.0,
                None,
            )
            .unwrap();
            assert_up_and_hit(&o, side, *dx);
        }
    }
}

/// The largest |value| of one trace column.
fn trace_max_abs(trace: &str, column: &str) -> f64 {
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let k = header.iter().position(|h| *h == column).unwrap();
    lines
        .map(|l| l.split(',').nth(k).unwrap().parse::<f64>().unwrap().abs())
        .fold(0.0, f64::max)
}

/// `ball.robot_friction` is the friction of the foot on the ball. A frictionless foot pushes
/// along the contact normal, through the ball's centre, and the turf's contact point lies below
/// the centre: neither can spin the ball about the vertical. With the combined coefficients
/// (the default) the sweeping foot does. Tolerance: 0.05 rad/s against the several rad/s seen.
#[test]
fn the_foot_ball_friction_setting_decides_whether_the_foot_spins_the_ball() {
    let kick = forward_kick();
    for (friction, spins) in [(Some(0.0), false), (None, true)] {
        let mut cfg = WorldConfig::embedded();
        cfg.ball.robot_friction = friction;
        let mut w = World::new(&cfg).unwrap();
        let kin = Kinematics::new(w.description()).unwrap();
        w.reset(0);
        let mut trace = String::new();
        let o = run_kick(
            &mut w,
            &kin,
            &kick,
            Side::Right,
            KickSettings::default(),
            3.0,
            Some(&mut trace),
        )
        .unwrap();
        assert!(o.hit && o.fell.is_none(), "{friction:?}: {o:?}");
        let wz = trace_max_abs(&trace, "ball_wz");
        assert_eq!(wz > 0.05, spins, "{friction:?}: max |ω_z| {wz} rad/s");
    }
}

/// With `physics.strike_dt_s` the world takes the finer step only for the cycles around the
/// strike (a fast sole near the ball, or the ball on the robot), and its clock stays on the
/// 10 ms control grid.
#[test]
fn a_strike_step_refines_only_the_strike_and_keeps_the_control_clock() {
    let mut cfg = WorldConfig::embedded();
    cfg.physics.strike_dt_s = Some(0.0005);
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    w.reset(0);
    let o = run_kick(
        &mut w,
        &kin,
        &forward_kick(),
        Side::Right,
        KickSettings::default(),
        3.0,
        None,
    )
    .unwrap();
    assert!(o.hit && o.fell.is_none(), "{o:?}");
    let (fine, all) = (w.fine_physics_steps(), w.physics_steps());
    let cycles = w.time() / 0.01;
    // fine cycles take 20 steps, coarse ones 2: a handful of strike cycles among ~400
    let fine_cycles = fine / 20;
    assert!(
        fine_cycles >= 3 && (fine_cycles as f64) < 0.25 * cycles,
        "{fine} fine of {all} steps"
    );
    assert_eq!(all - fine, 2 * (cycles.round() as u64 - fine_cycles));
    assert!(
        (cycles - cycles.round()).abs() < 1e-9,
        "time {} s",
        w.time()
    );
}

/// Once the kicked ball has left the foot and moves away faster than the foot follows, the
/// world goes back to the coarse step: the follow-through near the ball is not a strike.
#[test]
fn the_strike_step_ends_when_the_kicked_ball_moves_away_from_the_foot() {
    use nao_kick_sim::motion::kick_engine::KickEngine;
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    w.reset(0);
    let traj = forward_kick();
    let stand = *w.stand_pose();
    let q0 = w.sensors().joint_angles;
    let mut engine = KickEngine::new(
        &kin,
        &traj,
        Side::Right,
        &stand,
        &q0,
        KickSettings::default(),
    )
    .unwrap();
    let ball0 = w.ball_position();
    let mut cmd = stand;
    // (fine steps this cycle, ball moving, ball–sole distance growing)
    let mut cycles: Vec<(u64, bool, bool)> = Vec::new();
    let mut last_gap = f64::INFINITY;
    while !engine.done() {
        let s = w.sensors().clone();
        cmd = engine
            .step(
                &cmd,
                &s.joint_angles,
                (s.torso_rpy.x, s.torso_rpy.y),
                &s.torso_accel_world,
            )
            .unwrap();
        let fine0 = w.fine_physics_steps();
        w.control_step(&cmd).unwrap();
        let gap = (w.ball_position() - w.sole_poses()[1].translation.vector).norm();
        let moving = (w.ball_position() - ball0).norm() > 0.01;
        cycles.push((w.fine_physics_steps() - fine0, moving, gap > last_gap));
        last_gap = gap;
    }
    let before: u64 = cycles.iter().filter(|c| !c.1).map(|c| c.0).sum();
    // from the first cycle in which the moving ball is further from the sole than before
    let leaving = cycles
        .iter()
        .position(|c| c.1 && c.2)
        .expect("the ball is kicked away");
    let after: u64 = cycles[leaving + 1..].iter().map(|c| c.0).sum();
    assert!(
        before >= 3 * 20,
        "only {before} fine steps before the contact"
    );
    assert!(
        after <= 2 * 20,
        "{after} fine steps after the ball left the foot (cycle {leaving} of {})",
        cycles.len()
    );
}

#[test]
fn whole_body_shadow_estimates_track_the_contact_zmp_closer_than_the_cart_table_ones() {
    // the cart-table model leaves out the legs' momentum about the COM, which the swing and the
    // strike change fast; over 30 kicks per leg the whole-body estimate is 26–38 % closer
    // (README). One kick per leg, a 15 % margin each: the bound fails if the whole-body shadows
    // are no better, and leaves room for one kick's spread
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let kin = Kinematics::new(w.description()).unwrap();
    let settings = KickSettings {
        compare_estimators: true,
        ..KickSettings::for_world(&cfg)
    };
    for side in [Side::Right, Side::Left] {
        place_ball(&mut w, side, 0, 0.0);
        let o = run_kick(
            &mut w,
            &kin,
            &forward_kick(),
            side,
            settings.clone(),
            3.0,
            None,
        )
        .unwrap();
        assert_up_and_hit(&o, side, 0.0);
        let cart = [o.zmp_estimate_rms_model_m, o.zmp_estimate_rms_measured_m];
        for (who, (wb, ct)) in ["motor model", "measured"]
            .iter()
            .zip(o.zmp_estimate_rms_whole_body_m.iter().zip(cart))
        {
            assert!(
                wb.is_finite() && ct.is_finite(),
                "{side:?} {who}: {wb} / {ct}"
            );
            assert!(
                *wb < 0.85 * ct,
                "{side:?} {who}: whole-body {wb} m, cart-table {ct} m"
            );
        }
    }
}
