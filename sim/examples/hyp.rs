use nao_kick_sim::{World, WorldConfig, Joint};
fn main() {
    let cfg = WorldConfig::embedded();
    for step in [0.1, -0.1, 0.2, 0.3] {
        let mut w = World::new(&cfg).unwrap();
        let stand = *w.stand_pose();
        for _ in 0..100 { w.control_step(&stand).unwrap(); }
        let j = Joint::LHipYawPitch;
        let q0 = w.true_joint_angles()[j.index()];
        let mut cmd = stand; cmd[j.index()] += step;
        let mut s = String::new();
        for _ in 0..6 { w.control_step(&cmd).unwrap(); s += &format!(" {:.5}", (w.true_joint_angles()[j.index()]-q0).to_degrees()); }
        println!("step {step}: {s}");
    }
}
