use nao_kick_sim::{World, WorldConfig, Joint};
fn main() {
    let mut cfg = WorldConfig::embedded();
    if let Some(m) = std::env::args().nth(1) { if m == "full" { cfg.robot.model = nao_kick_sim::config::ModelKind::Full; } }
    let mut w = World::new(&cfg).unwrap();
    println!("mass {:.5} com {:?}", w.robot_mass(), w.com());
    println!("torso {:?}", w.torso_pose().translation.vector);
    println!("ball {:?}", w.ball_position());
    let feet0 = w.robot_foot_positions();
    let stand = *w.stand_pose();
    let t0 = std::time::Instant::now();
    let mut maxtilt: f64 = 0.0;
    for k in 0..1000 {
        w.control_step(&stand).unwrap();
        maxtilt = maxtilt.max(w.torso_tilt());
        if k % 100 == 0 { println!("t {:.2} torso z {:.4} tilt {:.3}deg contacts {:?} fall {:?} knee {:.4} lfoot {:?}", w.time(), w.torso_pose().translation.z, w.torso_tilt().to_degrees(), w.foot_contacts(), w.fallen(), w.true_joint_angles()[Joint::LKneePitch.index()], w.robot_foot_positions()[0]); }
    }
    let el = t0.elapsed().as_secs_f64();
    let feet1 = w.robot_foot_positions();
    println!("rtf {:.1} maxtilt {:.2} slip {:.5} {:.5}", 10.0/el, maxtilt.to_degrees(), (feet1[0]-feet0[0]).norm(), (feet1[1]-feet0[1]).norm());
    w.reset(0);
    w.set_servos_enabled(false);
    for _ in 0..200 { w.control_step(&stand).unwrap(); if let Some(f) = w.fallen() { println!("fell at {:.2}: {}", w.time(), f); break; } }
}
#[allow(dead_code)]
fn swing() {}
