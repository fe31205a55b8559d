//! Where the motor-model ZMP estimate departs from the simulated robot: shadow estimators
//! (measured angles or the shipped motor model, with the estimator options of
//! `configs/world.toml [estimator]` and a load compliance) on seeded Bézier kicks, compared with
//! the contact ZMP and the simulated COM at the instant of the readings, plus how far the COM moves
//! when one true leg angle is replaced by the model's.
//!
//! `cargo run --release -p nao-kick-sim --example estimator_diag -- [SENSOR_S] [left|right] [WORLD.toml] [TRIALS]`
//!
//! SENSOR_S moves that much of the 30 ms dead time to the sensor side (readings that old).
use nalgebra::{Point3, Vector2};
use nao_kick_sim::balance::zmp::{centre_of_pressure, ZmpEstimator, ZmpEstimatorConfig};
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::bezier::BezierKick;
use nao_kick_sim::motion::kick_engine::{KickEngine, KickSettings};
use nao_kick_sim::motion::kick_run::ankle_to_sole;
use nao_kick_sim::{Joint, JointArray, World, WorldConfig, NUM_JOINTS};

struct Variant {
    name: String,
    model: bool,
    compliance: f64,
    tilt: f64,
    from_kinematics: bool,
    kinematic_accel: bool,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let sensor_s: f64 = args.get(1).map_or(Ok(0.0), |a| a.parse())?;
    let kick = if args.get(2).map(String::as_str) == Some("left") {
        Side::Left
    } else {
        Side::Right
    };
    let mut cfg = match args.get(3) {
        Some(f) => WorldConfig::from_file(std::path::Path::new(f))?,
        None => WorldConfig::embedded(),
    };
    let trials: u64 = args.get(4).map_or(Ok(3), |a| a.parse())?;
    if let Some(d) = cfg.actuator.default.delay.as_mut() {
        d.sensor_s = sensor_s;
    }
    cfg.validate()?;
    let mut world = World::new(&cfg)?;
    let kin = Kinematics::new(world.description())?;
    let bez = BezierKick::from_toml_str(
        include_str!("../../configs/kicks/sim_forward.toml"),
        "configs/kicks/sim_forward.toml",
    )?;
    let base = nao_kick_sim::motor::model::default_motor_params();
    let mut variants = Vec::new();
    // the paper's sign, no tilt term, and the sign of a rigid tilt about the sole (see README)
    for (tilt, from_kinematics) in [
        (0.03, false),
        (0.0, false),
        (0.03, true),
        (-0.03, true),
        (-0.1, true),
    ] {
        for (model, compliance) in [(false, 0.0), (true, 0.0), (true, 1.0 / 80.0)] {
            for kinematic_accel in [false, true] {
                let who = if !model {
                    "measured"
                } else if compliance > 0.0 {
                    "model+compliance"
                } else {
                    "model"
                };
                variants.push(Variant {
                    name: format!(
                        "{who:17} P {tilt:+.2} γ-FK {} c̈-FK {}",
                        from_kinematics as u8, kinematic_accel as u8
                    ),
                    model,
                    compliance,
                    tilt,
                    from_kinematics,
                    kinematic_accel,
                });
            }
        }
    }
    let mut sq = vec![[0.0f64; 2]; variants.len()];
    let mut sq_angle = [0.0f64; NUM_JOINTS];
    let mut sq_share = [0.0f64; NUM_JOINTS];
    let mut n = 0usize;
    for trial in 0..trials {
        world.reset(trial);
        let stand = *world.stand_pose();
        let q0 = world.sensors().joint_angles;
        let mut ests: Vec<ZmpEstimator> = variants
            .iter()
            .map(|v| {
                let mut m = base.clone();
                m.values_mut()
                    .for_each(|p| p.compliance_rad_per_nm = v.compliance);
                ZmpEstimator::new(
                    ZmpEstimatorConfig {
                        tilt_gain_m_per_rad: [v.tilt, -v.tilt],
                        use_motor_model: v.model,
                        expected_from_kinematics: v.from_kinematics,
                        com_accel_from_kinematics: v.kinematic_accel,
                        ..Default::default()
                    },
                    if v.model { m } else { Default::default() },
                    &q0,
                )
            })
            .collect();
        let plain = variants
            .iter()
            .position(|v| v.model && v.compliance == 0.0 && v.tilt == 0.0 && !v.kinematic_accel)
            .unwrap();
        let mut engine = KickEngine::new(&kin, &bez, kick, &stand, &q0, KickSettings::default())?;
        let support = engine.support();
        let si = if support == Side::Left { 0 } else { 1 };
        let to_sole = |v: Vector2<f64>| ankle_to_sole(v, support);
        let com_in_sole = |q: &JointArray| {
            let c = kin.ankle_pose(q, support).inverse() * Point3::from(kin.com(q));
            to_sole(c.xy().coords)
        };
        let mut cmd = stand;
        while !engine.done() {
            // the truth at the instant of the readings: the end of the last control step
            let forces = world.sole_contact_forces();
            let single = forces[1 - si].iter().map(|f| f.1).sum::<f64>() <= 1.0;
            let truth = centre_of_pressure(&forces[si])
                .filter(|_| single)
                .map(|cop| {
                    let l = world.sole_poses()[si].inverse() * Point3::from(world.com());
                    (cop.xy(), Vector2::new(l.x, l.y), world.true_joint_angles())
                });
            let s = world.sensors().clone();
            let last = cmd;
            let rp = (s.torso_rpy.x, s.torso_rpy.y);
            cmd = engine.step(&cmd, &s.joint_angles, rp, &s.torso_accel_world)?;
            for e in ests.iter_mut() {
                e.update(
                    &kin,
                    support,
                    &last,
                    &s.joint_angles,
                    rp,
                    (0.0, 0.0),
                    &s.torso_accel_world,
                );
            }
            if let Some((zmp, com, q)) = truth {
                for (i, e) in ests.iter().enumerate() {
                    sq[i][0] += (to_sole(e.zmp) - zmp).norm_squared();
                    sq[i][1] += (to_sole(e.com.xy()) - com).norm_squared();
                }
                let qm = ests[plain].angles();
                let c_true = com_in_sole(&q);
                for j in Joint::LEGS {
                    let k = j.index();
                    sq_angle[k] += (qm[k] - q[k]).powi(2);
                    let mut qq = q;
                    qq[k] = qm[k];
                    sq_share[k] += (com_in_sole(&qq) - c_true).norm_squared();
                }
                n += 1;
            }
            world.control_step(&cmd)?;
        }
    }
    let rms = |s: f64| (s / n as f64).sqrt();
    println!(
        "{kick:?} kick, {trials} trials, readings {:.0} ms old, {n} single-support cycles",
        sensor_s * 1e3
    );
    println!("{:50} {:>8} {:>8}", "estimator", "ZMP mm", "COM mm");
    for (v, s) in variants.iter().zip(&sq) {
        println!(
            "{:50} {:8.2} {:8.2}",
            v.name,
            rms(s[0]) * 1e3,
            rms(s[1]) * 1e3
        );
    }
    println!(
        "\nplain motor model: angle error RMS, and the COM error one joint's model angle causes"
    );
    for j in Joint::LEGS {
        let k = j.index();
        println!(
            "{:14} {:6.2}°  {:6.2} mm",
            j.name(),
            rms(sq_angle[k]).to_degrees(),
            rms(sq_share[k]) * 1e3
        );
    }
    Ok(())
}
