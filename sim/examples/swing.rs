use nao_kick_sim::{World, WorldConfig};
use nao_kick_sim::scenarios::swing_command;
fn main() {
    let cfg = WorldConfig::embedded();
    let mut w = World::new(&cfg).unwrap();
    let stand = *w.stand_pose();
    let b0 = w.ball_position();
    for k in 0..300 {
        let t = w.time();
        w.control_step(&swing_command(&stand, t)).unwrap();
        if k % 25 == 0 { println!("t {:.2} tilt {:.1} contacts {:?} ball {:?} rfoot {:?} fall {:?}", w.time(), w.torso_tilt().to_degrees(), w.foot_contacts(), (w.ball_position()-b0).transpose(), w.robot_foot_positions()[1].transpose(), w.fallen()); }
    }
}
