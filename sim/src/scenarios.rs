//! Standard runs of the world: standing, a ball rolling alone, and a leg swing near the ball
//! (the physics-cost benchmark, the same open-loop motion as the MuJoCo anchor's scenario C).

use crate::error::Result;
use crate::joints::{Joint, JointArray};
use crate::trace::Trace;
use crate::world::World;
use nalgebra::Vector3;
use serde::Serialize;

/// Outcome of a stand run.
#[derive(Clone, Debug, Serialize)]
pub struct StandSummary {
    /// Whether the robot fell.
    pub fell: bool,
    /// Why, if it fell.
    pub fall_reason: Option<String>,
    /// Time of the fall, s.
    pub fall_time_s: Option<f64>,
    /// Largest torso tilt, degrees.
    pub max_torso_tilt_deg: f64,
    /// Largest horizontal movement of either sole from its start, m.
    pub max_foot_slip_m: f64,
    /// Whether only the soles touched the ground throughout.
    pub only_soles_touched: bool,
    /// Simulated time, s.
    pub sim_seconds: f64,
    /// Wall time, s.
    pub wall_seconds: f64,
    /// Physics steps.
    pub physics_steps: u64,
    /// Real-time factor (simulated / wall time).
    pub real_time_factor: f64,
}

/// Holds the stand pose for `seconds` (the run goes on after a fall, so that the trace shows it,
/// unless `stop_on_fall`).
pub fn run_stand(
    world: &mut World,
    seconds: f64,
    mut trace: Option<&mut Trace>,
    stop_on_fall: bool,
) -> Result<StandSummary> {
    let stand = *world.stand_pose();
    let cycles = (seconds / world.config().physics.control_dt_s).round() as usize;
    let start = world.robot_foot_positions();
    let mut max_tilt: f64 = 0.0;
    let mut max_slip: f64 = 0.0;
    let mut fall = None;
    let mut only_soles = true;
    if let Some(t) = trace.as_deref_mut() {
        t.record(world);
    }
    let t0 = std::time::Instant::now();
    for _ in 0..cycles {
        world.control_step(&stand)?;
        max_tilt = max_tilt.max(world.torso_tilt().to_degrees());
        for (s, p) in start.iter().zip(world.robot_foot_positions().iter()) {
            max_slip = max_slip.max((p - s).xy().norm());
        }
        if world.non_sole_ground_contact().is_some() {
            only_soles = false;
        }
        if fall.is_none() {
            if let Some(f) = world.fallen() {
                fall = Some((f.to_string(), world.time()));
            }
        }
        if let Some(t) = trace.as_deref_mut() {
            t.record(world);
        }
        if stop_on_fall && fall.is_some() {
            break;
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    Ok(StandSummary {
        fell: fall.is_some(),
        fall_reason: fall.as_ref().map(|f| f.0.clone()),
        fall_time_s: fall.as_ref().map(|f| f.1),
        max_torso_tilt_deg: max_tilt,
        max_foot_slip_m: max_slip,
        only_soles_touched: only_soles,
        sim_seconds: world.time(),
        wall_seconds: wall,
        physics_steps: world.physics_steps(),
        real_time_factor: world.time() / wall.max(1e-9),
    })
}

/// Outcome of a ball roll.
#[derive(Clone, Debug, Serialize)]
pub struct BallSummary {
    /// Launch speed, m/s.
    pub speed_m_s: f64,
    /// Distance from the launch point to the rest point, m.
    pub rest_distance_m: f64,
    /// Time to come to rest, s.
    pub rest_time_s: f64,
    /// Rest position, m.
    pub rest_position_m: [f64; 3],
    /// Whether the ball came to rest within the time limit.
    pub came_to_rest: bool,
}

/// Launches the ball from its start position along +x at `speed`, rolling without slip, with the
/// robot standing behind it, and runs until it rests (at most `max_seconds`).
pub fn roll_ball(world: &mut World, speed: f64, max_seconds: f64) -> Result<BallSummary> {
    let start = world.ball_start() + Vector3::new(0.05, 0.0, 0.0);
    world.set_ball(start, Vector3::new(speed, 0.0, 0.0), true)?;
    let stand = *world.stand_pose();
    let t_launch = world.time();
    let cycles = (max_seconds / world.config().physics.control_dt_s).round() as usize;
    for _ in 0..cycles {
        world.control_step(&stand)?;
        if world.ball_rest().is_some() {
            break;
        }
    }
    let (rest, time) = world
        .ball_rest()
        .unwrap_or((world.ball_position(), world.time()));
    Ok(BallSummary {
        speed_m_s: speed,
        rest_distance_m: (rest - start).xy().norm(),
        rest_time_s: time - t_launch,
        rest_position_m: [rest.x, rest.y, rest.z],
        came_to_rest: world.ball_rest().is_some(),
    })
}

fn lerp(a: f64, b: f64, s: f64) -> f64 {
    a + (b - a) * s.clamp(0.0, 1.0)
}

/// The open-loop leg swing of the MuJoCo anchor's scenario C at time `t` (s): shift over the
/// left foot (0–0.8 s), lift the right foot (0.8–1.2 s), then swing the right leg at 1 Hz with
/// the foot kept parallel to the ground. A physics-cost benchmark, not a tuned kick.
pub fn swing_command(stand: &JointArray, t: f64) -> JointArray {
    let mut q = *stand;
    let shift = (t / 0.8).clamp(0.0, 1.0);
    for (hip, ankle) in [
        (Joint::LHipRoll, Joint::LAnkleRoll),
        (Joint::RHipRoll, Joint::RAnkleRoll),
    ] {
        q[hip.index()] = lerp(stand[hip.index()], -0.3, shift);
        q[ankle.index()] = lerp(stand[ankle.index()], 0.3, shift);
    }
    let lift = ((t - 0.8) / 0.4).clamp(0.0, 1.0);
    let mut hip = lerp(stand[Joint::RHipPitch.index()], -0.6, lift);
    let mut knee = lerp(stand[Joint::RKneePitch.index()], 1.3, lift);
    if t > 1.2 {
        let c = 1.0 - (2.0 * std::f64::consts::PI * (t - 1.2)).cos();
        hip = -0.6 - 0.25 * c;
        knee = 1.3 - 0.3 * c;
    }
    q[Joint::RHipPitch.index()] = hip;
    q[Joint::RKneePitch.index()] = knee;
    q[Joint::RAnklePitch.index()] = -(hip + knee);
    q
}

/// Runs the leg swing for `seconds`; returns (simulated s, wall s, whether the right foot touched
/// the ball).
pub fn run_swing(world: &mut World, seconds: f64) -> Result<(f64, f64, bool)> {
    let stand = *world.stand_pose();
    let cycles = (seconds / world.config().physics.control_dt_s).round() as usize;
    let b0 = world.ball_position();
    let t0 = std::time::Instant::now();
    for _ in 0..cycles {
        let t = world.time();
        world.control_step(&swing_command(&stand, t))?;
    }
    let moved = (world.ball_position() - b0).norm() > 1e-3;
    Ok((world.time(), t0.elapsed().as_secs_f64(), moved))
}
