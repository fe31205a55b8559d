//! Where the motor-model ZMP estimate departs from the simulated robot: shadow estimators
//! (measured angles or the shipped motor model, with the estimator options of
//! `configs/world.toml [estimator]` and a load compliance) on seeded Bézier kicks, compared with
//! the contact ZMP and the simulated COM at the instant of the readings, plus how far the COM moves
//! when one true leg angle is replaced by the model's. For scale it also prints how far eq. (3)
//! itself is from the contact ZMP when fed the true COM and its true acceleration, and a
//! whole-body momentum ZMP (every link's linear and angular momentum), overall and by phase
//! (before, around and after the strike).
//!
//! `cargo run --release -p nao-kick-sim --example estimator_diag -- [SENSOR_S] [left|right] [WORLD.toml] [TRIALS]`
//!
//! SENSOR_S moves that much of the 30 ms dead time to the sensor side (readings that old). A motor
//! file named by the `MOTORS` environment variable (e.g. configs/motors_sim.toml) replaces the
//! shipped configs/motors.toml.
use nalgebra::{Point3, Vector2};
use nao_kick_sim::balance::zmp::{
    centre_of_pressure, momentum_zmp, ZmpEstimator, ZmpEstimatorConfig,
};
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::bezier::BezierKick;
use nao_kick_sim::motion::kick_engine::{KickEngine, KickSettings};
use nao_kick_sim::motion::kick_run::ankle_to_sole;
use nao_kick_sim::world::LinkMomentum;
use nao_kick_sim::{Joint, JointArray, World, WorldConfig, NUM_JOINTS};

struct Variant {
    name: String,
    model: bool,
    compliance: f64,
    tilt: f64,
    from_kinematics: bool,
    /// 0: the IMU's torso acceleration, 1: the estimated COM's second difference, 2: the IMU's
    /// plus the COM's relative to the torso, 3: the whole-body ZMP instead of the cart-table
    accel: u8,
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
    // the shipped motors (B-Human's real-NAO fits), or a motor file (`motor fit` writes one)
    // named by the MOTORS environment variable
    let base = match std::env::var("MOTORS") {
        Ok(f) => nao_kick_sim::motor::model::MotorFile::parse(&std::fs::read_to_string(&f)?, &f)?,
        Err(_) => nao_kick_sim::motor::model::default_motor_params(),
    };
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
            for accel in [0u8, 1, 2, 3] {
                if accel == 3 && (tilt != 0.03 || from_kinematics) {
                    // the whole-body ZMP has no tilt term
                    continue;
                }
                let who = if !model {
                    "measured"
                } else if compliance > 0.0 {
                    "model+compliance"
                } else {
                    "model"
                };
                variants.push(Variant {
                    name: format!(
                        "{who:17} P {tilt:+.2} γ-FK {} c̈ {}",
                        from_kinematics as u8,
                        ["IMU", "FK", "IMU+rel", "whole-body"][accel as usize]
                    ),
                    model,
                    compliance,
                    tilt,
                    from_kinematics,
                    accel,
                });
            }
        }
    }
    let mut sq = vec![[0.0f64; 2]; variants.len()];
    let mut sq_angle = [0.0f64; NUM_JOINTS];
    let mut sq_share = [0.0f64; NUM_JOINTS];
    let mut n = 0usize;
    let (mut sq_cart, mut n_cart) = (0.0f64, 0usize);
    let (mut sq_full, mut sq_full_cart) = (0.0f64, 0.0f64);
    let mut sq_wb_true = 0.0f64;
    let mut bins = [(0.0f64, 0.0f64, 0.0f64, 0usize, 0.0f64); 3];
    for trial in 0..trials {
        // as `nao-kick kick` places it: ±1 cm at random (seeded by the trial), mirrored for the
        // left foot
        world.reset(trial);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(trial);
        let (dx, dy): (f64, f64) = (
            rand::Rng::random_range(&mut rng, -0.01..0.01),
            rand::Rng::random_range(&mut rng, -0.01..0.01),
        );
        let mut ball = world.ball_start() + nalgebra::Vector3::new(dx, dy, 0.0);
        if kick == Side::Left {
            ball.y = -ball.y;
        }
        world.set_ball(ball, nalgebra::Vector3::zeros(), false)?;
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
                        com_accel_from_kinematics: v.accel == 1,
                        com_accel_imu_plus_relative: v.accel == 2,
                        whole_body: v.accel == 3,
                        ..Default::default()
                    },
                    if v.model { m } else { Default::default() },
                    &q0,
                )
            })
            .collect();
        let mut wb_true = ZmpEstimator::new(
            ZmpEstimatorConfig {
                use_motor_model: false,
                whole_body: true,
                ..Default::default()
            },
            Default::default(),
            &q0,
        );
        // the paper's form (tilt term, IMU acceleration) from measured and model angles, for the
        // split by phase
        let meas_i = variants
            .iter()
            .position(|v| !v.model && v.tilt == 0.03 && !v.from_kinematics && v.accel == 0)
            .unwrap();
        let model_i = variants
            .iter()
            .position(|v| {
                v.model
                    && v.compliance == 0.0
                    && v.tilt == 0.03
                    && !v.from_kinematics
                    && v.accel == 0
            })
            .unwrap();
        let plain = variants
            .iter()
            .position(|v| v.model && v.compliance == 0.0 && v.tilt == 0.0 && v.accel == 0)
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
        let mut com_hist: Vec<nalgebra::Vector3<f64>> = Vec::new();
        let mut prev_links = None;
        let mut hit_t: Option<f64> = None;
        let mut cycles: Vec<(f64, f64, f64, f64, f64)> = Vec::new();
        while !engine.done() {
            // cart-table ZMP of the true COM and its true acceleration (world frame)
            let cw = world.com();
            let cart = (com_hist.len() == 2).then(|| {
                let a = (cw - 2.0 * com_hist[0] + com_hist[1]) / 1e-4;
                let h = cw.z;
                let p = nalgebra::Vector3::new(cw.x - h / 9.81 * a.x, cw.y - h / 9.81 * a.y, 0.0);
                (world.sole_poses()[si].inverse() * Point3::from(p))
                    .xy()
                    .coords
            });
            com_hist.insert(0, cw);
            com_hist.truncate(2);
            // whole-body ZMP from every link's momentum (angular momentum included): where the
            // moment of gravity and inertia about the support sole's plane has no horizontal part
            let links = world.link_momenta();
            let sole_z = world.sole_poses()[si].translation.z;
            let full = prev_links.as_ref().map(|prev: &Vec<LinkMomentum>| {
                let p = momentum_zmp(prev, &links, 0.01, 9.81, sole_z);
                (world.sole_poses()[si].inverse() * Point3::new(p.x, p.y, sole_z))
                    .xy()
                    .coords
            });
            prev_links = Some(links);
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
            let q_true = world.true_joint_angles();
            wb_true.update(
                &kin,
                support,
                &last,
                &q_true,
                rp,
                (0.0, 0.0),
                &s.torso_accel_world,
            );
            if let Some((zmp, _, _)) = &truth {
                sq_wb_true += (to_sole(wb_true.zmp) - zmp).norm_squared();
            }
            if let (Some((zmp, _, _)), Some(c)) = (&truth, cart) {
                sq_cart += (c - zmp).norm_squared();
                n_cart += 1;
                cycles.push((
                    world.time(),
                    (c - zmp).norm_squared(),
                    (to_sole(ests[meas_i].zmp) - zmp).norm_squared(),
                    (to_sole(ests[model_i].zmp) - zmp).norm_squared(),
                    full.map_or(0.0, |f| (f - zmp).norm_squared()),
                ));
                if let Some(f) = full {
                    sq_full += (f - zmp).norm_squared();
                    sq_full_cart += (f - c).norm_squared();
                }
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
            let b0 = world.ball_position();
            world.control_step(&cmd)?;
            if hit_t.is_none() && (world.ball_position() - b0).norm() > 1e-4 {
                hit_t = Some(world.time());
            }
        }
        let th = hit_t.unwrap_or(f64::INFINITY);
        for c in cycles.drain(..) {
            let b = if c.0 < th - 0.1 {
                0
            } else if c.0 <= th + 0.1 {
                1
            } else {
                2
            };
            bins[b].0 += c.1;
            bins[b].1 += c.2;
            bins[b].2 += c.3;
            bins[b].3 += 1;
            bins[b].4 += c.4;
        }
    }
    for (name, b) in ["before the strike", "strike ±100 ms", "after"]
        .iter()
        .zip(&bins)
    {
        let r = |x: f64| (x / b.3.max(1) as f64).sqrt() * 1e3;
        println!("{name:18} {:4} cycles, from the contact ZMP: whole-body momentum ZMP {:6.2} mm, cart-table of the true COM {:6.2} mm, measured {:6.2} mm, model {:6.2} mm", b.3, r(b.4), r(b.0), r(b.1), r(b.2));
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
        "whole-body estimate from the true angles: {:.2} mm",
        (sq_wb_true / n.max(1) as f64).sqrt() * 1e3
    );
    println!(
        "cart-table ZMP of the true COM and its true acceleration: {:.2} mm",
        (sq_cart / n_cart.max(1) as f64).sqrt() * 1e3
    );
    println!(
        "whole-body momentum ZMP vs contact ZMP: {:.2} mm; vs the cart-table ZMP of the true COM: {:.2} mm",
        (sq_full / n_cart.max(1) as f64).sqrt() * 1e3,
        (sq_full_cart / n_cart.max(1) as f64).sqrt() * 1e3
    );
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
