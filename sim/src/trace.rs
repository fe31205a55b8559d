//! Per-cycle traces of a world run, written as `trace.csv`.

use crate::joints::{Joint, JointArray};
use crate::world::World;
use std::fmt::Write;

/// One row per control cycle: time, per-joint command/measured/true angle, COM, torso pose,
/// ball position. Angles in rad, positions in m.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    text: String,
    rows: usize,
}

impl Trace {
    /// An empty trace with its header.
    pub fn new() -> Self {
        let mut text = String::from("time_s");
        for j in Joint::ALL {
            let n = j.name();
            let _ = write!(text, ",{n}_cmd,{n}_meas,{n}_true");
        }
        text.push_str(",com_x,com_y,com_z,torso_x,torso_y,torso_z,torso_roll,torso_pitch,torso_yaw,ball_x,ball_y,ball_z\n");
        Trace { text, rows: 0 }
    }

    /// Appends the world's current state.
    pub fn record(&mut self, w: &World) {
        let q: JointArray = w.true_joint_angles();
        let m = &w.sensors().joint_angles;
        let c = w.commands();
        let _ = write!(self.text, "{:.4}", w.time());
        for j in Joint::ALL {
            let i = j.index();
            let _ = write!(self.text, ",{:.6},{:.6},{:.6}", c[i], m[i], q[i]);
        }
        let com = w.com();
        let tp = w.torso_pose();
        let (r, p, y) = tp.rotation.euler_angles();
        let b = w.ball_position();
        let t = tp.translation.vector;
        let _ = writeln!(
            self.text,
            ",{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            com.x, com.y, com.z, t.x, t.y, t.z, r, p, y, b.x, b.y, b.z
        );
        self.rows += 1;
    }

    /// Number of rows recorded.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The CSV text.
    pub fn as_str(&self) -> &str {
        &self.text
    }
}
