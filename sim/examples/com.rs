use nao_kick_sim::{World, WorldConfig};
fn main() {
    let mut cfg = WorldConfig::embedded();
    cfg.robot.model = nao_kick_sim::config::ModelKind::Full;
    cfg.robot.stand_pose_rad.clear();
    let w = World::new(&cfg).unwrap();
    let c = w.torso_pose().inverse() * nalgebra::Point3::from(w.com());
    println!("mass {:.6} com_in_torso_mm {:.3} {:.3} {:.3}", w.robot_mass(), c.x*1e3, c.y*1e3, c.z*1e3);
    println!("torso z {:.5}", w.torso_pose().translation.z);
}
