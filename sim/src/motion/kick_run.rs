//! Running a kick on the simulated robot and measuring it.

use super::kick_engine::{KickEngine, KickSettings, KickTrajectory};
use crate::balance::zmp::{
    centre_of_pressure, convex_hull, distance_outside_polygon, margin_inside_polygon, ZmpEstimator,
    ZmpEstimatorConfig,
};
use crate::error::Result;
use crate::joints::JointArray;
use crate::kinematics::{Kinematics, Side};
use crate::world::World;
use nalgebra::{Vector2, Vector3};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// The per-cycle costs of a kick (what PI² needs), one per 10 ms cycle of the motion.
#[derive(Clone, Debug, Serialize)]
pub struct CycleCost {
    /// Time since the motion started, s.
    pub time_s: f64,
    /// Time along the kick trajectory (negative before it starts), s.
    pub trajectory_time_s: f64,
    /// Distance of the contact ZMP outside the support polygon this cycle, m (0 inside; 0 without
    /// ground contact).
    pub zmp_outside_m: f64,
    /// Joint effort: the sum over the leg servos of τ², N²·m².
    pub effort: f64,
}

/// What one kick did.
#[derive(Clone, Debug, Serialize)]
pub struct KickOutcome {
    /// Whether the robot fell (and why).
    pub fell: Option<String>,
    /// Ball position before the kick, world, m.
    pub ball_start: [f64; 3],
    /// Ball rest position, world, m.
    pub ball_rest: [f64; 3],
    /// Distance the ball travelled, m.
    pub distance_m: f64,
    /// Direction of travel, degrees from +x (the kick direction).
    pub direction_deg: f64,
    /// Largest distance of the contact-force ZMP outside the support polygon, m (0 = inside).
    pub max_zmp_outside_m: f64,
    /// Smallest distance of the contact ZMP from the support sole's edge while on one foot, m
    /// (0: it reached the edge, i.e. the foot tipped; NaN without single support).
    pub min_zmp_margin_m: f64,
    /// Largest torso tilt, degrees.
    pub max_torso_tilt_deg: f64,
    /// Largest speed of the ball while the foot touches it, m/s.
    pub ball_speed_m_s: f64,
    /// Speed of the kick sole over the cycle in which the foot met the ball, m/s (0 without a
    /// hit).
    pub foot_contact_speed_m_s: f64,
    /// Whether the foot touched the ball.
    pub hit: bool,
    /// RMS difference of estimated and true ZMP while the robot is on one foot, m: the
    /// estimate the engine balances with (motor-model angles when the settings have motor
    /// parameters, as in the paper).
    pub zmp_estimate_rms_m: f64,
    /// The same for a shadow estimator fed with the motor model's angles, m (NaN unless the
    /// settings ask to compare estimators; so are the next two).
    pub zmp_estimate_rms_model_m: f64,
    /// The same for a shadow estimator fed with the measured (delayed) angles, m.
    pub zmp_estimate_rms_measured_m: f64,
    /// RMS horizontal error of the shadow estimators' COM against the simulated COM while on
    /// one foot (model, measured), m.
    pub com_estimate_rms_m: [f64; 2],
    /// The same ZMP errors for a second pair of shadows with the whole-body model
    /// (`ZmpEstimatorConfig::whole_body`; model, measured), m: a comparison in which neither
    /// shadow closes the balance loop whatever the engine balances with.
    pub zmp_estimate_rms_whole_body_m: [f64; 2],
    /// RMS difference of the shadow motor model's leg angles from the true angles while on one
    /// foot, by joint name, rad (empty unless the settings ask to compare estimators): where the
    /// model departs from the simulated motors.
    pub model_angle_rms_rad: BTreeMap<String, f64>,
    /// Simulated seconds.
    pub sim_seconds: f64,
    /// Per-cycle costs while the motion runs.
    pub cycles: Vec<CycleCost>,
}

const SOLE_HALF: (f64, f64) = (0.075, 0.0444);
/// Half the sole box's thickness: its bottom face, where the ground contacts lie, m.
const SOLE_HALF_Z: f64 = 0.015;
/// A sole carrying less than this normal force does not count as support, N.
const LOAD_THRESHOLD_N: f64 = 1.0;

fn sole_corners() -> [Vector2<f64>; 4] {
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .map(|(x, y)| Vector2::new(x * SOLE_HALF.0, y * SOLE_HALF.1))
}

fn in_sole_frame(world: &World, side: Side, p: &Vector3<f64>) -> Vector2<f64> {
    let i = if side == Side::Left { 0 } else { 1 };
    let pose = world.sole_poses()[i];
    let local = pose.inverse() * nalgebra::Point3::from(*p);
    Vector2::new(local.x, local.y)
}

/// A point of the support ankle frame (where the estimates live) in the support sole's frame (where
/// the contact ZMP is taken): the sole box centre sits 25 mm ahead of the ankle and 5.6 mm outward.
pub fn ankle_to_sole(v: Vector2<f64>, support: Side) -> Vector2<f64> {
    let outward = if support == Side::Left {
        0.0056
    } else {
        -0.0056
    };
    Vector2::new(v.x - 0.025, v.y - outward)
}

/// The contact ZMP at the end of a cycle, and (for the shadow estimators) the simulated COM and the
/// true joint angles then.
type Truth = (Vector2<f64>, Option<(Vector2<f64>, JointArray)>);

/// Runs the kick, then lets the ball roll to rest (at most `max_roll_s`). `trace` gets one CSV row
/// per cycle when given.
pub fn run_kick(
    world: &mut World,
    kin: &Kinematics,
    traj: &dyn KickTrajectory,
    kick: Side,
    settings: KickSettings,
    max_roll_s: f64,
    mut trace: Option<&mut String>,
) -> Result<KickOutcome> {
    let stand = *world.stand_pose();
    let ball0 = world.ball_position();
    let q0 = world.sensors().joint_angles;
    // shadow estimators for the motor-model vs measured-angles comparison (they do not steer)
    let mut shadows = settings.compare_estimators.then(|| {
        let motors = if !settings.compare_motors.is_empty() {
            settings.compare_motors.clone()
        } else if settings.motors.is_empty() {
            crate::motor::model::default_motor_params()
        } else {
            settings.motors.clone()
        };
        let with = |model: bool, whole_body: bool| {
            let mut c = ZmpEstimatorConfig {
                use_motor_model: model,
                ..settings.estimator.clone()
            };
            if whole_body {
                c.whole_body = true;
                c.com_accel_from_kinematics = false;
                c.com_accel_imu_plus_relative = false;
            }
            c
        };
        [
            ZmpEstimator::new(with(true, false), motors.clone(), &q0),
            ZmpEstimator::new(with(false, false), BTreeMap::new(), &q0),
            ZmpEstimator::new(with(true, true), motors, &q0),
            ZmpEstimator::new(with(false, true), BTreeMap::new(), &q0),
        ]
    });
    let (mut sq_shadow, mut sq_com) = ([0.0f64; 4], [0.0f64; 4]);
    let mut engine = KickEngine::new(kin, traj, kick, &stand, &q0, settings)?;
    let mut cycles: Vec<CycleCost> = Vec::new();
    let mut min_margin = f64::INFINITY;
    let t_start = world.time();
    let support = engine.support();
    // the kick sole's index in the world's (left, right) arrays
    let ki = if kick == Side::Left { 0 } else { 1 };
    let mut cmd = stand;
    let (mut max_out, mut max_tilt, mut ball_speed) = (0.0f64, 0.0f64, 0.0f64);
    let mut fell = None;
    let mut hit = false;
    let mut foot_speed = 0.0f64;
    let (mut sq, mut nsq) = (0.0, 0usize);
    // true ZMP and COM (support sole frame) at the end of the last cycle, while on one foot
    let mut truth_now: Option<Truth> = None;
    let mut sq_angle = [0.0f64; crate::NUM_JOINTS];
    let to_sole = |v: Vector2<f64>| ankle_to_sole(v, support);
    if let Some(t) = trace.as_deref_mut() {
        t.push_str("time_s,zmp_ref_x,zmp_ref_y,zmp_est_x,zmp_est_y,zmp_true_x,zmp_true_y,com_target_x,com_target_y,kick_foot_x,kick_foot_y,kick_foot_z,ball_x,ball_y,ball_z,torso_tilt_deg,single_support,kick_sole_x,kick_sole_y,kick_sole_z,torso_roll_deg,torso_pitch_deg,zmp_outside_m,ball_vx,ball_vy,ball_vz,ball_wx,ball_wy,ball_wz");
        for j in crate::joints::Joint::ALL {
            let _ = write!(t, ",{0}_cmd,{0}_meas", j.name());
        }
        t.push('\n');
    }
    let t_end = engine.duration() + max_roll_s;
    while world.time() < t_end {
        let kicking = !engine.done();
        if kicking {
            let s = world.sensors().clone();
            let last = cmd;
            cmd = engine.step(
                &cmd,
                &s.joint_angles,
                (s.torso_rpy.x, s.torso_rpy.y),
                &s.torso_accel_world,
            )?;
            for e in shadows.iter_mut().flatten() {
                e.update(
                    kin,
                    support,
                    &last,
                    &s.joint_angles,
                    (s.torso_rpy.x, s.torso_rpy.y),
                    (0.0, 0.0),
                    &s.torso_accel_world,
                );
            }
            // the estimates just made describe the instant of the readings they used: the end
            // of the last control step, where the true ZMP and COM were taken
            if let Some((p, com_true)) = truth_now.take() {
                sq += (to_sole(engine.estimated_zmp()) - p).norm_squared();
                if let (Some(sh), Some((com_true, q_true))) = (&shadows, com_true) {
                    for (i, e) in sh.iter().enumerate() {
                        sq_shadow[i] += (to_sole(e.zmp) - p).norm_squared();
                        sq_com[i] += (to_sole(e.com.xy()) - com_true).norm_squared();
                    }
                    for j in crate::joints::Joint::LEGS {
                        sq_angle[j.index()] +=
                            (sh[0].angles()[j.index()] - q_true[j.index()]).powi(2);
                    }
                }
                nsq += 1;
            }
        } else {
            cmd = stand;
        }
        truth_now = None;
        let b_before = world.ball_position();
        let foot_before = world.sole_poses()[ki].translation.vector;
        world.control_step(&cmd)?;
        let bv = world.ball_velocity().norm();
        if (world.ball_position() - b_before).norm() > 1e-4 && !hit {
            hit = true;
            // the kick sole's speed over the cycle in which the ball started to move
            let foot_after = world.sole_poses()[ki].translation.vector;
            foot_speed = (foot_after - foot_before).norm() / world.config().physics.control_dt_s;
        }
        if kicking && hit {
            ball_speed = ball_speed.max(bv);
        }
        max_tilt = max_tilt.max(world.torso_tilt().to_degrees());
        if fell.is_none() {
            fell = world.fallen().map(|f| f.to_string());
        }
        if !kicking && trace.is_none() {
            // the ball rolls out: nothing below is recorded once the motion is over
            if world.ball_rest().is_some() || fell.is_some() {
                break;
            }
            continue;
        }
        // true ZMP: centre of pressure of the sole contacts, in the support sole's frame; the
        // support polygon is the hull of the soles that carry load
        let forces = world.sole_contact_forces();
        let kick_load: f64 = forces[ki].iter().map(|f| f.1).sum();
        let single = kick_load <= LOAD_THRESHOLD_N;
        // every contact point in the support sole's frame
        let rel = world.sole_poses()[1 - ki].inverse() * world.sole_poses()[ki];
        let all: Vec<_> = forces[1 - ki]
            .iter()
            .copied()
            // a sole below the load threshold is not support: its light touch stays out of the
            // centre of pressure as it stays out of the polygon
            .chain(
                forces[ki]
                    .iter()
                    .filter(|_| !single)
                    .map(|(p, f)| ((rel * nalgebra::Point3::from(*p)).coords, *f)),
            )
            .collect();
        let cop = centre_of_pressure(&all);
        let est = engine.estimated_zmp();
        let mut true_zmp = Vector2::new(f64::NAN, f64::NAN);
        let mut row_out = f64::NAN;
        let effort: f64 = if kicking {
            let tau = world.servo_torques();
            crate::joints::Joint::LEGS
                .iter()
                .map(|j| tau[j.index()] * tau[j.index()])
                .sum()
        } else {
            0.0
        };
        if let Some(c) = cop {
            let p = c.xy();
            true_zmp = p;
            let mut corners: Vec<Vector2<f64>> = sole_corners().to_vec();
            if !single {
                corners.extend(sole_corners().iter().map(|q| {
                    (rel * nalgebra::Point3::new(q.x, q.y, -SOLE_HALF_Z))
                        .xy()
                        .coords
                }));
            }
            let hull = convex_hull(&corners);
            let out = distance_outside_polygon(&p, &hull);
            row_out = out;
            if kicking && single {
                min_margin = min_margin.min(margin_inside_polygon(&p, &hull));
            }
            if kicking {
                max_out = max_out.max(out);
            }
            if kicking && single {
                // the truth at the instant of the next readings, for the estimates made from them
                truth_now = Some((
                    p,
                    shadows.as_ref().map(|_| {
                        (
                            in_sole_frame(world, support, &world.com()),
                            world.true_joint_angles(),
                        )
                    }),
                ));
            }
        }
        if kicking {
            let t = world.time() - t_start;
            cycles.push(CycleCost {
                time_s: t,
                trajectory_time_s: t - engine.trajectory_start_s(),
                zmp_outside_m: if row_out.is_finite() { row_out } else { 0.0 },
                effort,
            });
        }
        if let Some(t) = trace.as_deref_mut() {
            let b = world.ball_position();
            let r = engine.last_reference;
            let ct = engine.last_com_target;
            let kf = engine.last_kick_foot;
            let ks = world.sole_poses()[ki].translation.vector;
            let _ = write!(
                t,
                "{:.2},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.3},{},{:.4},{:.4},{:.4},{:.3},{:.3},{:.5}",
                world.time(), r.x, r.y, est.x, est.y, true_zmp.x, true_zmp.y, ct.x, ct.y, kf.x, kf.y, kf.z, b.x, b.y, b.z,
                world.torso_tilt().to_degrees(), single as u8, ks.x, ks.y, ks.z,
                world.sensors().torso_rpy.x.to_degrees(), world.sensors().torso_rpy.y.to_degrees(), row_out
            );
            let (bv, bw) = (world.ball_velocity(), world.ball_angular_velocity());
            let _ = write!(
                t,
                ",{:.4},{:.4},{:.4},{:.3},{:.3},{:.3}",
                bv.x, bv.y, bv.z, bw.x, bw.y, bw.z
            );
            // the command sent this cycle and the reading after it
            let meas = world.sensors().joint_angles;
            for j in crate::joints::Joint::ALL {
                let _ = write!(t, ",{:.5},{:.5}", cmd[j.index()], meas[j.index()]);
            }
            t.push('\n');
        }
        if !kicking && world.ball_rest().is_some() {
            break;
        }
        if fell.is_some() && !kicking {
            break;
        }
    }
    let rms = |s: f64| {
        if nsq > 0 {
            (s / nsq as f64).sqrt()
        } else {
            f64::NAN
        }
    };
    let shadow_rms = |s: f64| if shadows.is_some() { rms(s) } else { f64::NAN };
    let rest = world.ball_rest().map_or(world.ball_position(), |r| r.0);
    let d = rest - ball0;
    Ok(KickOutcome {
        fell,
        ball_start: [ball0.x, ball0.y, ball0.z],
        ball_rest: [rest.x, rest.y, rest.z],
        distance_m: d.xy().norm(),
        direction_deg: d.y.atan2(d.x).to_degrees(),
        max_zmp_outside_m: max_out,
        min_zmp_margin_m: if min_margin.is_finite() {
            min_margin
        } else {
            f64::NAN
        },
        max_torso_tilt_deg: max_tilt,
        ball_speed_m_s: ball_speed,
        foot_contact_speed_m_s: foot_speed,
        hit,
        zmp_estimate_rms_m: rms(sq),
        zmp_estimate_rms_model_m: shadow_rms(sq_shadow[0]),
        zmp_estimate_rms_measured_m: shadow_rms(sq_shadow[1]),
        com_estimate_rms_m: [shadow_rms(sq_com[0]), shadow_rms(sq_com[1])],
        zmp_estimate_rms_whole_body_m: [shadow_rms(sq_shadow[2]), shadow_rms(sq_shadow[3])],
        model_angle_rms_rad: if shadows.is_some() && nsq > 0 {
            crate::joints::Joint::LEGS
                .iter()
                .map(|j| (j.name().to_string(), rms(sq_angle[j.index()])))
                .collect()
        } else {
            BTreeMap::new()
        },
        sim_seconds: world.time(),
        cycles,
    })
}
