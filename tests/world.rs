//! Integration tests of the simulated NAO (issue: robot, delayed actuators, ball, turf, world).

use nalgebra::{Point3, Vector3};
use nao_kick_sim::balance::zmp::momentum_zmp;
use nao_kick_sim::config::{ConfigSource, ModelKind, DEFAULT_WORLD_TOML};
use nao_kick_sim::scenarios::{roll_ball, run_stand, run_swing};
use nao_kick_sim::trace::Trace;
use nao_kick_sim::{Joint, World, WorldConfig};
use std::path::PathBuf;

fn shared() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/reference")
}

#[test]
fn robot_stands_ten_seconds_upright_on_its_soles() {
    let mut w = World::new(&WorldConfig::embedded()).unwrap();
    let s = run_stand(&mut w, 10.0, None, false).unwrap();
    assert!(!s.fell, "{:?}", s.fall_reason);
    // tolerance: the 5° bound; the measured tilt is about 1°
    assert!(s.max_torso_tilt_deg < 5.0, "tilt {}", s.max_torso_tilt_deg);
    assert!(s.only_soles_touched);
    // skating shows as foot slip even when height and tilt look fine; 2 mm is a tenth of what a
    // skating robot shows in 10 s (shared/notes/rapier-nao.md), measured ≈ 0.3 mm
    assert!(s.max_foot_slip_m < 2e-3, "slip {}", s.max_foot_slip_m);
}

#[test]
fn full_model_also_stands() {
    let mut cfg = WorldConfig::embedded();
    cfg.robot.model = ModelKind::Full;
    let mut w = World::new(&cfg).unwrap();
    let s = run_stand(&mut w, 10.0, None, false).unwrap();
    assert!(
        !s.fell && s.max_torso_tilt_deg < 5.0 && s.only_soles_touched,
        "{s:?}"
    );
}

#[test]
fn without_servos_the_robot_falls_within_two_seconds_and_the_fall_is_detected() {
    let mut w = World::new(&WorldConfig::embedded()).unwrap();
    w.set_servos_enabled(false);
    let s = run_stand(&mut w, 3.0, None, true).unwrap();
    assert!(s.fell);
    let t = s.fall_time_s.unwrap();
    assert!(t < 2.0, "fell only at {t} s");
}

#[test]
fn total_mass_and_zero_pose_com_match_the_nao_facts() {
    let mut cfg = WorldConfig::embedded();
    cfg.robot.model = ModelKind::Full;
    cfg.robot.stand_pose_rad.clear();
    let w = World::new(&cfg).unwrap();
    // FACTS.md: 5.30535 kg; 0.1 % relative
    assert!(
        (w.robot_mass() - 5.30535).abs() / 5.30535 < 1e-3,
        "mass {}",
        w.robot_mass()
    );
    let c = w.torso_pose().inverse() * Point3::from(w.com());
    // FACTS.md gives the zero-pose COM in the torso frame as (21.2, 0, −35.6) mm, rounded to
    // 0.1 mm; each component must lie within that rounding (±0.05 mm, ≈ 0.1 % of the 41 mm norm).
    let facts = Vector3::new(21.2e-3, 0.0, -35.6e-3);
    for k in 0..3 {
        assert!(
            (c[k] - facts[k]).abs() <= 0.05e-3 + 1e-7,
            "COM {:?} vs {:?}",
            c,
            facts
        );
    }
}

/// The zero-pose COM computed directly from the public V5 URDF (all joint frames are unrotated
/// there, so it is a sum of translations); the loaded model must agree to 0.1 % of its norm.
#[test]
fn zero_pose_com_matches_the_reference_urdf_computed_independently() {
    let text = std::fs::read_to_string(shared().join("nao/naoV50_nao.urdf")).unwrap();
    let robot = rapier3d_urdf_free_parse(&text);
    let mut cfg = WorldConfig::embedded();
    cfg.robot.model = ModelKind::Full;
    cfg.robot.stand_pose_rad.clear();
    let w = World::new(&cfg).unwrap();
    let c = w.torso_pose().inverse() * Point3::from(w.com());
    assert!(
        (c.coords - robot).norm() < 1e-3 * robot.norm(),
        "{c:?} vs {robot:?}"
    );
}

/// Minimal URDF reading for the check above: link frame = sum of joint origins to the torso.
fn rapier3d_urdf_free_parse(text: &str) -> Vector3<f64> {
    fn attr(tag: &str, name: &str) -> Option<String> {
        let key = format!("{name}=\"");
        let start = tag.find(&key)? + key.len();
        Some(tag[start..].split('"').next()?.to_string())
    }
    fn vec3(s: &str) -> Vector3<f64> {
        let v: Vec<f64> = s.split_whitespace().map(|x| x.parse().unwrap()).collect();
        Vector3::new(v[0], v[1], v[2])
    }
    let mut parent_of = std::collections::HashMap::new();
    for block in text.split("<joint ").skip(1) {
        let block = &block[..block.find("</joint>").unwrap_or(block.len())];
        // `<joint` also names joints inside Gazebo transmission blocks: keep real joints only
        let (Some(pi), Some(ci)) = (block.find("<parent"), block.find("<child")) else {
            continue;
        };
        let parent = attr(&block[pi..], "link").unwrap();
        let child = attr(&block[ci..], "link").unwrap();
        let origin = block
            .find("<origin")
            .map(|i| vec3(&attr(&block[i..], "xyz").unwrap()))
            .unwrap_or_default();
        parent_of.insert(child, (parent, origin));
    }
    let mut sum = Vector3::zeros();
    let mut mass = 0.0;
    for block in text.split("<link ").skip(1) {
        let name = attr(block, "name").unwrap();
        let tag_end = block.find('>').unwrap();
        if block[..tag_end].ends_with('/') {
            continue; // <link name="..."/>: a frame without inertia
        }
        let body = &block[..block.find("</link>").unwrap()];
        let Some(i) = body.find("<inertial>") else {
            continue;
        };
        let ine = &body[i..i + body[i..].find("</inertial>").unwrap()];
        let m: f64 = attr(&ine[ine.find("<mass").unwrap()..], "value")
            .unwrap()
            .parse()
            .unwrap();
        let com = ine
            .find("<origin")
            .map(|k| vec3(&attr(&ine[k..], "xyz").unwrap()))
            .unwrap_or_default();
        let mut p = com;
        let mut l = name.clone();
        while let Some((parent, o)) = parent_of.get(&l) {
            p += o;
            l = parent.clone();
        }
        if l != "base_link" && l != "torso" {
            continue;
        }
        sum += p * m;
        mass += m;
    }
    sum / mass
}

#[test]
fn joint_limits_are_honoured_and_hip_yaw_pitch_joints_stay_equal() {
    let mut w = World::new(&WorldConfig::embedded()).unwrap();
    let mut cmd = *w.stand_pose();
    let mut worst_coupling: f64 = 0.0;
    for k in 0..150 {
        // drive LHipYawPitch and a knee far past their limits, in both directions
        let s = if (k / 50) % 2 == 0 { 1.0 } else { -1.0 };
        cmd[Joint::LHipYawPitch.index()] = 3.0 * s;
        cmd[Joint::RKneePitch.index()] = -3.0 * s;
        w.control_step(&cmd).unwrap();
        let q = w.true_joint_angles();
        worst_coupling = worst_coupling
            .max((q[Joint::LHipYawPitch.index()] - q[Joint::RHipYawPitch.index()]).abs());
        for j in Joint::ALL {
            let spec = w.description().spec(j);
            // commands are clipped to the limits; Rapier enforces joint limits as constraints of
            // the 5 ms step, and a knee driven at its 38.8 rad/s limit travels 0.19 rad per step,
            // so allow 0.03 rad (1.7°) past a limit
            assert!(w.commands()[j.index()] >= spec.lower && w.commands()[j.index()] <= spec.upper);
            assert!(
                q[j.index()] > spec.lower - 0.03 && q[j.index()] < spec.upper + 0.03,
                "{} at {}",
                j.name(),
                q[j.index()]
            );
        }
    }
    assert!(
        worst_coupling < 1e-6,
        "HipYawPitch mismatch {worst_coupling}"
    );
}

/// Ticks from a step command to the first sensor reading that differs from the pre-step reading.
fn measured_dead_ticks(cfg: &WorldConfig, joint: Joint, step: f64, suspended: bool) -> usize {
    let mut w = World::new(cfg).unwrap();
    w.set_suspended(suspended);
    let stand = *w.stand_pose();
    for _ in 0..100 {
        w.control_step(&stand).unwrap();
    }
    let before = w.sensors().joint_angles[joint.index()];
    let mut cmd = stand;
    let spec = w.description().spec(joint);
    let target = stand[joint.index()] + step;
    cmd[joint.index()] = if target < spec.upper {
        target
    } else {
        stand[joint.index()] - step
    };
    for tick in 1..=20 {
        w.control_step(&cmd).unwrap();
        if w.sensors().joint_angles[joint.index()] != before {
            return tick;
        }
    }
    panic!("{} never moved", joint.name());
}

#[test]
fn a_step_command_shows_in_the_sensors_after_the_configured_dead_time() {
    let cfg = WorldConfig::embedded();
    for j in Joint::LEGS {
        if j == Joint::RHipYawPitch {
            continue; // commanded through LHipYawPitch
        }
        // 10 ms ticks: 3 ticks = 30 ms. The robot hangs on a stand, as for motor identification:
        // standing, HipYawPitch twists both planted legs and moves less than half the 0.1°
        // sensor resolution in the first 10 ms, so its first visible change comes a tick later.
        assert_eq!(measured_dead_ticks(&cfg, j, 0.1, true), 3, "{}", j.name());
    }
}

#[test]
fn a_joint_configured_with_40_ms_shows_40_ms_and_others_keep_30() {
    let text = DEFAULT_WORLD_TOML.replacen(
        "\n[actuator.joints.LKneePitch]\n",
        "\n[actuator.joints.LKneePitch]\ndelay = { delay_s = 0.04 }\n",
        1,
    );
    let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
    assert_eq!(measured_dead_ticks(&cfg, Joint::LKneePitch, 0.1, true), 4);
    assert_eq!(measured_dead_ticks(&cfg, Joint::RKneePitch, 0.1, true), 3);
    // standing on the ground, the knees show the same dead time
    assert_eq!(measured_dead_ticks(&cfg, Joint::LKneePitch, 0.1, false), 4);
    assert_eq!(measured_dead_ticks(&cfg, Joint::RKneePitch, 0.1, false), 3);
}

#[test]
fn ball_rolls_to_the_calibrated_distance_and_a_quarter_as_far_at_half_speed() {
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let fast = roll_ball(&mut w, 3.0, 30.0).unwrap();
    assert!(fast.came_to_rest);
    // calibrated to v²/(2·c·g) = 4.5 m; 2 % for the discrete stop and contact effects
    let expected = 9.0 / (2.0 * cfg.turf.rolling_resistance * cfg.physics.gravity_m_s2);
    assert!(
        (fast.rest_distance_m - expected).abs() < 0.02 * expected,
        "{} vs {expected}",
        fast.rest_distance_m
    );
    assert!((4.0..=5.0).contains(&fast.rest_distance_m));
    w.reset(0);
    let slow = roll_ball(&mut w, 1.5, 30.0).unwrap();
    let ratio = slow.rest_distance_m / fast.rest_distance_m;
    // "about a quarter": constant deceleration gives exactly 0.25; allow 0.23–0.27
    assert!((0.23..=0.27).contains(&ratio), "ratio {ratio}");
}

fn stand_trace(cfg: &WorldConfig) -> String {
    let mut w = World::new(cfg).unwrap();
    let mut t = Trace::new();
    run_stand(&mut w, 2.0, Some(&mut t), false).unwrap();
    t.as_str().to_string()
}

#[test]
fn same_config_gives_a_bit_identical_trace_and_reset_equals_a_fresh_world() {
    let mut cfg = WorldConfig::embedded();
    cfg.actuator.default.noise = Some(nao_kick_sim::effects::Noise {
        enabled: true,
        std_rad: 0.001,
    });
    let a = stand_trace(&cfg);
    let b = stand_trace(&cfg);
    assert_eq!(a, b);
    // a world that has run, then reset, replays the same trace
    let mut w = World::new(&cfg).unwrap();
    run_swing(&mut w, 1.5).unwrap();
    w.reset(0);
    let mut t = Trace::new();
    run_stand(&mut w, 2.0, Some(&mut t), false).unwrap();
    assert_eq!(t.as_str(), a);
}

#[test]
fn leg_swing_near_the_ball_touches_it_and_stays_up() {
    let mut w = World::new(&WorldConfig::embedded()).unwrap();
    let (_, _, moved) = run_swing(&mut w, 3.0).unwrap();
    assert!(moved, "the swinging foot should reach the ball");
    assert!(w.fallen().is_none());
}

#[test]
fn bad_world_inputs_get_errors_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    // unknown field
    let p = dir.path().join("w.toml");
    std::fs::write(&p, DEFAULT_WORLD_TOML.replace("[ball]", "[ball]\nspin = 3")).unwrap();
    let e = WorldConfig::from_file(&p).unwrap_err().to_string();
    assert!(e.contains("w.toml") && e.contains("spin"), "{e}");
    // NaN gain
    std::fs::write(
        &p,
        DEFAULT_WORLD_TOML.replace("kd_nms_per_rad = 1.0", "kd_nms_per_rad = nan"),
    )
    .unwrap();
    let e = WorldConfig::from_file(&p).unwrap_err().to_string();
    assert!(
        e.contains("w.toml") && e.contains("servo.leg.kd_nms_per_rad"),
        "{e}"
    );
    // negative delay on one joint
    std::fs::write(
        &p,
        DEFAULT_WORLD_TOML.replacen(
            "\n[actuator.joints.RAnkleRoll]\n",
            "\n[actuator.joints.RAnkleRoll]\ndelay = { delay_s = -0.02 }\n",
            1,
        ),
    )
    .unwrap();
    let e = WorldConfig::from_file(&p).unwrap_err().to_string();
    assert!(
        e.contains("actuator.joints.RAnkleRoll.delay.delay_s"),
        "{e}"
    );
    // missing URDF
    std::fs::write(
        &p,
        DEFAULT_WORLD_TOML.replace("robot/nao_v5.urdf", "robot/none.urdf"),
    )
    .unwrap();
    let cfg = WorldConfig::from_file(&p).unwrap();
    let e = World::new(&cfg).err().unwrap().to_string();
    assert!(e.contains("none.urdf"), "{e}");
    // malformed URDF
    std::fs::create_dir_all(dir.path().join("robot")).unwrap();
    std::fs::write(
        dir.path().join("robot/bad.urdf"),
        "<robot name=\"x\"><link name=\"torso\"",
    )
    .unwrap();
    std::fs::write(
        &p,
        DEFAULT_WORLD_TOML.replace("robot/nao_v5.urdf", "robot/bad.urdf"),
    )
    .unwrap();
    let cfg = WorldConfig::from_file(&p).unwrap();
    let e = World::new(&cfg).err().unwrap().to_string();
    assert!(e.contains("bad.urdf") && e.contains("malformed"), "{e}");
    // a URDF without a required joint
    let urdf = nao_kick_sim::config::DEFAULT_URDF;
    let cut = urdf.replace("name=\"LKneePitch\"", "name=\"LKnee\"");
    std::fs::write(dir.path().join("robot/bad.urdf"), cut).unwrap();
    let e = World::new(&cfg).err().unwrap().to_string();
    assert!(e.contains("LKneePitch") && e.contains("missing"), "{e}");
}

#[test]
fn a_nan_command_is_an_error_not_a_nan_state() {
    let mut w = World::new(&WorldConfig::embedded()).unwrap();
    let mut cmd = *w.stand_pose();
    cmd[Joint::LKneePitch.index()] = f64::NAN;
    let e = w.control_step(&cmd).unwrap_err().to_string();
    assert!(e.contains("LKneePitch"), "{e}");
    // the world is still usable
    w.control_step(w.stand_pose().clone().as_ref().try_into().unwrap())
        .unwrap();
    assert!(w.com().iter().all(|x| x.is_finite()));
}

#[test]
fn absurd_ball_speed_is_reported_as_a_blow_up() {
    let mut w = World::new(&WorldConfig::embedded()).unwrap();
    let p = w.ball_start() + Vector3::new(1.0, 0.0, 0.0);
    w.set_ball(p, Vector3::new(80.0, 0.0, 0.0), false).unwrap();
    let e = w
        .control_step(&w.stand_pose().clone())
        .unwrap_err()
        .to_string();
    assert!(e.contains("blow-up") && e.contains("ball"), "{e}");
}

/// Holds `cmd` for `ticks` control cycles and returns the last readings of two joints.
fn hold(
    w: &mut World,
    cmd: &nao_kick_sim::JointArray,
    ticks: usize,
    a: Joint,
    b: Joint,
) -> (f64, f64) {
    for _ in 0..ticks {
        w.control_step(cmd).unwrap();
    }
    let s = w.sensors();
    (s.joint_angles[a.index()], s.joint_angles[b.index()])
}

#[test]
fn play_after_the_motor_leaves_the_link_where_the_motor_let_go_of_it() {
    // hung up at a thousandth of g (gravity must be positive), so that hardly anything but the
    // motor moves the link; LAnkleRoll has 0.06 rad of play between motor and link, RAnkleRoll
    // none and gets the same commands
    let text = DEFAULT_WORLD_TOML
        .replacen("gravity_m_s2 = 9.81", "gravity_m_s2 = 0.00981", 1)
        .replacen(
            "\n[actuator.joints.LAnkleRoll]\n",
            "\n[actuator.joints.LAnkleRoll]\nbacklash = { width_rad = 0.06, after_motor = true }\n",
            1,
        );
    let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
    let mut w = World::new(&cfg).unwrap();
    w.set_suspended(true);
    let (l, r) = (Joint::LAnkleRoll, Joint::RAnkleRoll);
    let mut cmd = *w.stand_pose();
    let (l0, r0) = (cmd[l.index()], cmd[r.index()]);
    let mut to = |dl: f64, ticks: usize| {
        cmd[l.index()] = l0 + dl;
        cmd[r.index()] = r0 + dl;
        hold(&mut w, &cmd, ticks, l, r)
    };
    // up by 0.1: the motor pushes the link from below and it ends half the play short
    let (a, b) = to(0.1, 60);
    let h = 0.03;
    // tolerance: the 0.1° sensor step plus what the servo leaves (almost no load)
    let tol = 0.004;
    assert!((b - (r0 + 0.1)).abs() < tol, "healthy joint at {b}");
    assert!(
        (a - (l0 + 0.1 - h)).abs() < tol,
        "played joint at {a}, expected {}",
        l0 + 0.1 - h
    );
    // back by 0.03, less than the play: the motor lets go, the link stays
    let (a2, b2) = to(0.07, 60);
    assert!((b2 - (r0 + 0.07)).abs() < tol, "healthy joint at {b2}");
    assert!((a2 - a).abs() < tol, "played joint moved from {a} to {a2}");
    // back past the play: the motor bears on the link's other side and it ends above the command
    let (a3, b3) = to(-0.05, 60);
    assert!((b3 - (r0 - 0.05)).abs() < tol, "healthy joint at {b3}");
    assert!(
        (a3 - (l0 - 0.05 + h)).abs() < tol,
        "played joint at {a3}, expected {}",
        l0 - 0.05 + h
    );
}

#[test]
fn under_load_a_link_with_play_after_the_motor_follows_the_motor_back_through_the_play() {
    // what tells the placement of play apart: LHipRoll, hung up and spread out by 0.25 rad, is
    // pulled back by the leg's weight. Play before the servo would hold the link where the last
    // target put it when the command comes back by less than the play; play after the motor lets
    // the weight keep the link on the motor as it goes back.
    let with = |after: bool| {
        let text = DEFAULT_WORLD_TOML.replacen(
            "\n[actuator.joints.LHipRoll]\n",
            &format!(
                "\n[actuator.joints.LHipRoll]\nbacklash = {{ width_rad = 0.06, after_motor = {after} }}\n"
            ),
            1,
        );
        let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
        let mut w = World::new(&cfg).unwrap();
        w.set_suspended(true);
        let j = Joint::LHipRoll;
        let mut cmd = *w.stand_pose();
        let q0 = cmd[j.index()];
        cmd[j.index()] = q0 + 0.25;
        let (a, _) = hold(&mut w, &cmd, 80, j, j);
        cmd[j.index()] = q0 + 0.22;
        let (b, _) = hold(&mut w, &cmd, 80, j, j);
        (a, b, w.servo_torques()[j.index()])
    };
    let (a, b, tau_after) = with(true);
    // tolerance 0.006 rad: the 0.1° sensor step plus the change of the weight's sag over 0.03 rad
    assert!(
        (a - b - 0.03).abs() < 0.006,
        "play after the motor: {a} → {b}"
    );
    let (a, b, tau_before) = with(false);
    assert!((a - b).abs() < 0.004, "play before the servo: {a} → {b}");
    // either way the servo holds the same leg up, and the torque it reports says so (tolerance
    // 0.1 N·m: the two hold it 0.03 rad apart, where the weight's torque differs by less)
    assert!(
        (tau_after - tau_before).abs() < 0.1,
        "{tau_after} vs {tau_before} N·m"
    );
}

#[test]
fn under_load_a_joint_held_by_dry_friction_stays_where_it_stopped() {
    // LHipRoll, hung up and spread out by 0.25 rad, is pulled back by the leg's weight. With dry
    // friction through the servo it comes to rest short of or past its command and sticks there:
    // static friction holds it, so a change of the weight's pull (the knee bending) must not move
    // it, nor a command that stays within the threshold of where it is.
    let th = 0.02;
    let text = DEFAULT_WORLD_TOML.replacen(
        "\n[actuator.joints.LHipRoll]\n",
        &format!("\n[actuator.joints.LHipRoll]\ncoulomb_friction = {{ threshold_rad = {th} }}\n"),
        1,
    );
    let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
    let mut w = World::new(&cfg).unwrap();
    w.set_suspended(true);
    let (j, knee) = (Joint::LHipRoll, Joint::LKneePitch);
    let mut cmd = *w.stand_pose();
    let q0 = cmd[j.index()];
    cmd[j.index()] = q0 + 0.25;
    let angle = |w: &World| w.true_joint_angles()[j.index()];
    // 1.2 s to get there (the servo's lag is ≈ 15 ms) and come to rest
    let _ = hold(&mut w, &cmd, 120, j, j);
    let rested = angle(&w);
    // within the threshold (and the weight's sag, < 5 mrad) of its command
    assert!(
        (rested - (q0 + 0.25)).abs() < th + 0.005,
        "rests at {rested}"
    );
    // the knee bends by 1 rad: the shank's weight pulls on the hip differently. Tolerance
    // 0.5 mrad: the stiff hold lets a twentieth of the change of sag through (≈ 0.07 mrad); a
    // servo holding the angle as its target lets all of it through (≈ 1.3 mrad)
    let mut bent = cmd;
    bent[knee.index()] += 1.0;
    let _ = hold(&mut w, &bent, 80, j, j);
    let after_knee = angle(&w);
    assert!(
        (after_knee - rested).abs() < 5e-4,
        "the knee moved it from {rested} to {after_knee}"
    );
    // a command back by half the threshold does not move it either (same tolerance)
    bent[j.index()] = rested - 0.5 * th * (q0 + 0.25 - rested).signum();
    let _ = hold(&mut w, &bent, 80, j, j);
    let after_cmd = angle(&w);
    assert!(
        (after_cmd - rested).abs() < 5e-4,
        "the command moved it from {rested} to {after_cmd}"
    );
}

#[test]
fn link_momenta_of_a_squatting_robot_sum_to_its_com_motion_and_balance_at_the_soles_pressure_centre(
) {
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let stand = *w.stand_pose();
    for _ in 0..50 {
        w.control_step(&stand).unwrap();
    }
    let mass = w.robot_mass();
    let dt = cfg.physics.control_dt_s;
    let g = cfg.physics.gravity_m_s2;
    let mut links = vec![w.link_momenta()];
    let mut coms = vec![w.com()];
    let (mut sq_v, mut peak_v, mut sq_zmp, mut n) = (0.0f64, 0.0f64, 0.0, 0);
    for k in 1..=200 {
        // a 1 Hz squat: knees ±0.2 rad, hips and ankles half that the other way (torso upright)
        let d = 0.1 * (2.0 * std::f64::consts::PI * k as f64 * dt).sin();
        let mut q = stand;
        for s in ["L", "R"] {
            for (j, f) in [("KneePitch", 2.0), ("HipPitch", -1.0), ("AnklePitch", -1.0)] {
                q[Joint::from_name(&format!("{s}{j}")).unwrap().index()] += f * d;
            }
        }
        w.control_step(&q).unwrap();
        links.push(w.link_momenta());
        coms.push(w.com());
        if k >= 2 {
            // total linear momentum at the middle snapshot vs the central difference of the COM
            let p: Vector3<f64> = links[k - 1].iter().map(|l| l.velocity * l.mass_kg).sum();
            let v = (coms[k] - coms[k - 2]) / (2.0 * dt);
            sq_v += (p / mass - v).norm_squared();
            peak_v = peak_v.max(v.norm());
        }
        // the soles' centre of pressure (world frame) against the momentum balance
        let poses = w.sole_poses();
        let forces = w.sole_contact_forces();
        let (mut f_sum, mut cop) = (0.0, Vector3::zeros());
        for (pose, fs) in poses.iter().zip(&forces) {
            for (p, f) in fs {
                cop += (pose * Point3::from(*p)).coords * *f;
                f_sum += f;
            }
        }
        assert!(
            f_sum > 0.5 * mass * g,
            "the robot should stand on its soles"
        );
        cop /= f_sum;
        let z = momentum_zmp(&links[k - 1], &links[k], dt, g, cop.z);
        let e = (z - cop.xy()).norm();
        sq_zmp += e * e;
        n += 1;
    }
    let rms_v = (sq_v / (n - 1) as f64).sqrt();
    let rms_zmp = (sq_zmp / n as f64).sqrt();
    assert!(
        peak_v > 0.01,
        "the squat should move the COM: peak {peak_v} m/s"
    );
    // Rapier corrects contact penetration by moving bodies without giving them the velocity
    // (the soles standing still read ≈ 1 mm/s), so velocities and position differences part by
    // ≈ 5 % of the peak speed here (10 % still fails a missing torso, half the mass)
    assert!(
        rms_v < 0.1 * peak_v,
        "momentum/mass vs COM velocity: RMS {rms_v} m/s"
    );
    // contact forces are solved with a soft constraint and sampled at one 5 ms step per cycle,
    // the accelerations are 10 ms differences: 3 mm RMS is ~3 % of the sole length (measured
    // 0.44 mm; leaving one thigh out, 7 % of the mass, gives 4.2 mm). A squat turns the links
    // little: this checks the linear momenta, not the links' own angular momentum
    assert!(
        rms_zmp < 3e-3,
        "ZMP from momenta vs centre of pressure: RMS {rms_zmp} m"
    );
}

#[test]
fn a_speed_limit_in_the_servo_caps_how_fast_the_joint_turns_and_not_where_it_ends() {
    // LAnkleRoll, hung up, steps by 0.3 rad up and back with a limit of 1.5 rad/s upwards (its
    // usual 11.85 rad/s downwards), once in the servo and once on the servo's target. In the
    // servo it never turns faster than the limit upwards, and so takes at least 200 ms; it ends
    // on its command, as the limit clamps the servo's speed, not its target; it gets there
    // before the same limit on the target does, whose servo trails the ramp by its lag; and
    // downwards it is fast.
    let entry = "[actuator.joints.LAnkleRoll]\nvelocity_limit = { v_pos_rad_s = 11.85, v_neg_rad_s = 11.85 }";
    assert!(
        DEFAULT_WORLD_TOML.contains(entry),
        "the LAnkleRoll entry is where the test expects it"
    );
    let with = |placement: &str| {
        DEFAULT_WORLD_TOML.replacen(
            entry,
            &format!(
                "[actuator.joints.LAnkleRoll]\nvelocity_limit = {{ v_pos_rad_s = 1.5, v_neg_rad_s = 11.85{placement} }}"
            ),
            1,
        )
    };
    let run = |text: &str| {
        let cfg = WorldConfig::from_toml_str(text, ConfigSource::default()).unwrap();
        let mut w = World::new(&cfg).unwrap();
        w.set_suspended(true);
        let j = Joint::LAnkleRoll;
        let mut cmd = *w.stand_pose();
        let q0 = cmd[j.index()];
        let _ = hold(&mut w, &cmd, 60, j, j);
        let mut angles = vec![];
        for (target, ticks) in [(q0 + 0.3, 60), (q0, 60)] {
            cmd[j.index()] = target;
            for _ in 0..ticks {
                w.control_step(&cmd).unwrap();
                angles.push(w.true_joint_angles()[j.index()] - q0);
            }
        }
        angles
    };
    let (servo, target) = (run(&with(", in_servo = true")), run(&with("")));
    let speeds = |a: &[f64]| -> Vec<f64> { a.windows(2).map(|w| (w[1] - w[0]) / 0.01).collect() };
    let fastest = |v: &[f64]| v.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // tolerance 5 %: the clamp acts through the servo's damping on the moving link, which the
    // foot's weight and the solver's implicit step let run a little past the set speed
    let up = fastest(&speeds(&servo[..60]));
    assert!(up < 1.5 * 1.05 && up > 1.5 * 0.9, "up at {up} rad/s");
    // still short of the command after 150 ms (the dead time is 30 ms on top)
    assert!(servo[14] < 0.3 - 0.05, "at 150 ms: {}", servo[14]);
    // on the command at the end of the hold (tolerance 5 mrad: the foot's weight sags the servo)
    assert!((servo[59] - 0.3).abs() < 5e-3, "ends at {}", servo[59]);
    let first_within = |a: &[f64]| a[..60].iter().position(|q| (q - 0.3).abs() < 0.01).unwrap();
    assert!(
        first_within(&servo) < first_within(&target),
        "in the servo at tick {}, on the target at tick {}",
        first_within(&servo),
        first_within(&target)
    );
    assert!(fastest(&speeds(&servo[60..])) > 5.0, "downwards it is fast");
}
