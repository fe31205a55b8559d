//! The simulated world: one NAO multibody on turf in front of a ball, stepped at a fine physics
//! step under a 100 Hz controller.
//!
//! [`World::control_step`] is one controller cycle: the commands go into each joint's
//! [`JointActuator`] (dead time, velocity limit, …), then the physics runs
//! `control_dt / dt` steps with the servo targets updated at each step, the turf acts on the
//! ball, and the sensors are read at the end of the cycle (quantised angles, IMU).

use crate::config::WorldConfig;
use crate::effects::JointActuator;
use crate::error::{Result, SimError};
use crate::joints::{Joint, JointArray, NUM_JOINTS};
use crate::robot::{
    insert_robot, RobotDescription, RobotHandles, GROUP_BALL, GROUP_GROUND, GROUP_ROBOT,
};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rapier3d::prelude::*;

/// Distance under which two shapes count as touching, m (Rapier reports contacts up to its
/// prediction distance, 2 cm, away).
pub const TOUCH_DISTANCE: f64 = 1e-3;
/// Linear speed that no body of this world reaches in a sane simulation, m/s.
pub const ABSURD_SPEED: f64 = 50.0;
/// Below this speed the ball counts as lying still for the strike step, m/s.
const BALL_AT_REST_M_S: f64 = 0.05;
/// Angular speed that no body of this world reaches in a sane simulation, rad/s.
pub const ABSURD_SPIN: f64 = 2000.0;

/// All Rapier state that a reset restores.
#[derive(Clone)]
struct Sets {
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibodies: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
}

/// One robot link's motion state, world frame (see [`World::link_momenta`]).
#[derive(Clone, Copy, Debug)]
pub struct LinkMomentum {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass, m.
    pub com: Vector3<f64>,
    /// Velocity of the centre of mass, m/s.
    pub velocity: Vector3<f64>,
    /// Angular momentum about its own centre of mass, kg·m²/s.
    pub angular_momentum: Vector3<f64>,
}

/// What the robot's own sensors report at the end of a control cycle.
#[derive(Clone, Debug, Default)]
pub struct Sensors {
    /// Time of the reading, s.
    pub time_s: f64,
    /// Measured joint angles (after the sensor effects), rad.
    pub joint_angles: JointArray,
    /// Torso orientation as (roll, pitch, yaw), rad.
    pub torso_rpy: Vector3<f64>,
    /// Gyro: angular velocity in the torso frame, rad/s.
    pub gyro: Vector3<f64>,
    /// Accelerometer: specific force at the torso origin in the torso frame, m/s²
    /// (reads +g upward when still).
    pub accel: Vector3<f64>,
    /// Linear acceleration of the torso origin in the world frame, m/s² (gravity removed).
    pub torso_accel_world: Vector3<f64>,
}

/// Why the robot counts as fallen.
#[derive(Clone, Debug, PartialEq)]
pub enum Fall {
    /// The torso tilted past the threshold (degrees).
    Tilt(f64),
    /// A body other than the soles touched the ground (link name).
    Touch(String),
}

impl std::fmt::Display for Fall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fall::Tilt(d) => write!(f, "torso tilt {d:.1}°"),
            Fall::Touch(l) => write!(f, "{l} touched the ground"),
        }
    }
}

/// How much stiffer than its servo a joint with friction through the servo is held while it
/// sticks (its damping scales with the square root, keeping the damping ratio): static friction
/// holds the joint where it stopped, with only a twentieth of the servo's sag under a load.
const STICTION_STIFFNESS: f64 = 20.0;

/// Sets the friction of the ball's contacts with the robot (`ball.robot_friction`): the NAO's
/// plastic foot on the ball's shell, apart from the ball on the turf.
#[derive(Clone, Copy)]
struct BallContactHook {
    ball: ColliderHandle,
    ground: ColliderHandle,
    robot_friction: Real,
}

impl PhysicsHooks for BallContactHook {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let (a, b) = (context.collider1, context.collider2);
        let other = if a == self.ball { b } else { a };
        if (a == self.ball || b == self.ball) && other != self.ground {
            if let Some(m) = context.rigid_mut() {
                *m.friction = self.robot_friction;
            }
        }
    }
}

/// The world.
pub struct World {
    cfg: WorldConfig,
    desc: RobotDescription,
    params: IntegrationParameters,
    gravity: Vector,
    pipeline: PhysicsPipeline,
    sets: Sets,
    initial: Sets,
    robot: RobotHandles,
    ground: ColliderHandle,
    ball: RigidBodyHandle,
    ball_hook: BallContactHook,
    ball_start: Vector3<f64>,
    actuators: Vec<JointActuator>,
    /// Friction through the servo: the direction a joint slips in (0 = sticking) …
    slip: JointArray,
    /// … and where a sticking joint is held.
    stick_at: JointArray,
    /// Whether any joint has friction through the servo (read once, not per step).
    has_stiction: bool,
    /// Play after the motor: the motor's own angle and speed …
    motor_angle: JointArray,
    motor_speed: JointArray,
    /// … and which side of the play it bears on (+1, −1; 0 = free inside the play).
    play_side: JointArray,
    /// Whether any joint has play after the motor.
    has_play_after: bool,
    /// Whether any joint has a velocity limit in the servo.
    has_servo_limit: bool,
    stand: JointArray,
    targets: JointArray,
    commands: JointArray,
    servos_on: bool,
    servo_scale: JointArray,
    suspended: bool,
    step_index: u64,
    /// Of those, steps taken at `physics.strike_dt_s`.
    fine_steps: u64,
    /// Time since the reset, µs (the actuators' clock).
    clock_us: u64,
    /// The step of the current control cycle, s.
    step_dt: f64,
    rng: ChaCha8Rng,
    sensors: Sensors,
    prev_origin_vel: Vector3<f64>,
    ball_still_s: f64,
    ball_rest: Option<(Vector3<f64>, f64)>,
    ball_on_ground: bool,
}

fn v3(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn iso(p: &Pose) -> Isometry3<f64> {
    let q = p.rotation;
    Isometry3::from_parts(
        Translation3::new(
            p.translation.x as f64,
            p.translation.y as f64,
            p.translation.z as f64,
        ),
        UnitQuaternion::from_quaternion(Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

impl World {
    /// Builds the world from a config: loads the URDF, builds robot, ground and ball, and puts the
    /// robot in its stand pose.
    pub fn new(cfg: &WorldConfig) -> Result<World> {
        cfg.validate()?;
        let (text, file) = cfg.urdf_text()?;
        let desc = RobotDescription::parse(&text, &file, cfg)?;
        let params = IntegrationParameters {
            dt: cfg.physics.dt_s as Real,
            num_solver_iterations: cfg.physics.substeps,
            num_internal_stabilization_iterations: cfg.physics.stabilization_iterations,
            ..IntegrationParameters::default()
        };
        let mut sets = Sets {
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibodies: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::default(),
            ccd: CCDSolver::new(),
        };
        let robot = insert_robot(
            &desc,
            cfg,
            &mut sets.bodies,
            &mut sets.colliders,
            &mut sets.multibodies,
        )?;
        // ground: a large box whose top face is z = 0
        let ground_body = sets
            .bodies
            .insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.5)));
        let ground = sets.colliders.insert_with_parent(
            ColliderBuilder::cuboid(50.0, 50.0, 0.5)
                .friction(cfg.turf.friction as Real)
                .restitution(cfg.turf.restitution as Real)
                .collision_groups(InteractionGroups::new(
                    GROUP_GROUND,
                    GROUP_ROBOT | GROUP_BALL,
                    InteractionTestMode::And,
                )),
            ground_body,
            &mut sets.bodies,
        );
        // ball: thin shell, 2/3·m·r²
        let r = 0.5 * cfg.ball.diameter_m;
        let m = cfg.ball.mass_kg;
        let i = (2.0 / 3.0 * m * r * r) as Real;
        let ball_start = Self::ball_start_position(&robot, &sets, cfg);
        let ball = sets.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(
                    ball_start.x as Real,
                    ball_start.y as Real,
                    ball_start.z as Real,
                ))
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    m as Real,
                    Vector::splat(i),
                ))
                .ccd_enabled(true)
                .can_sleep(false),
        );
        sets.bodies[ball].set_allow_fast_rotation(true);
        let ball_collider = sets.colliders.insert_with_parent(
            ColliderBuilder::ball(r as Real)
                .density(0.0)
                .friction(cfg.ball.friction as Real)
                .restitution(cfg.ball.restitution as Real)
                .active_hooks(if cfg.ball.robot_friction.is_some() {
                    ActiveHooks::MODIFY_SOLVER_CONTACTS
                } else {
                    ActiveHooks::empty()
                })
                .collision_groups(InteractionGroups::new(
                    GROUP_BALL,
                    GROUP_ROBOT | GROUP_GROUND,
                    InteractionTestMode::And,
                )),
            ball,
            &mut sets.bodies,
        );
        // mass properties are otherwise only computed at the first step
        for h in robot.link_bodies.iter().chain(std::iter::once(&ball)) {
            let cols = sets.colliders.clone();
            sets.bodies[*h].recompute_mass_properties_from_colliders(&cols);
        }
        let dt = cfg.physics.dt_s;
        let actuators: Vec<JointActuator> = Joint::ALL
            .iter()
            .map(|j| {
                let mut effects = cfg.effects_for(*j);
                if effects.velocity_limit.is_none() && cfg.actuator.velocity_limit_from_urdf {
                    let v = desc.spec(*j).velocity;
                    effects.velocity_limit = Some(crate::effects::VelocityLimit {
                        enabled: true,
                        v_pos_rad_s: v,
                        v_neg_rad_s: v,
                        in_servo: false,
                    });
                }
                JointActuator::new(&effects, dt, cfg.physics.control_dt_s)
            })
            .collect();
        let mut stand = [0.0; NUM_JOINTS];
        for j in Joint::ALL {
            stand[j.index()] = cfg.stand_angle(j);
        }
        stand[Joint::RHipYawPitch.index()] = stand[Joint::LHipYawPitch.index()];
        let has_stiction = actuators.iter().any(|a| a.stiction_rad > 0.0);
        let has_play_after = actuators.iter().any(|a| a.play_after_half_rad > 0.0);
        let has_servo_limit = actuators
            .iter()
            .any(|a| a.servo_v_pos.is_finite() || a.servo_v_neg.is_finite());
        let mut world = World {
            cfg: cfg.clone(),
            desc,
            params,
            gravity: Vector::new(0.0, 0.0, -cfg.physics.gravity_m_s2 as Real),
            pipeline: PhysicsPipeline::new(),
            initial: sets.clone(),
            sets,
            robot,
            ground,
            ball,
            ball_hook: BallContactHook {
                ball: ball_collider,
                ground,
                robot_friction: cfg.ball.robot_friction.unwrap_or(0.0) as Real,
            },
            ball_start,
            actuators,
            slip: [0.0; NUM_JOINTS],
            stick_at: stand,
            has_stiction,
            motor_angle: stand,
            motor_speed: [0.0; NUM_JOINTS],
            play_side: [0.0; NUM_JOINTS],
            has_play_after,
            has_servo_limit,
            stand,
            targets: stand,
            commands: stand,
            servos_on: true,
            servo_scale: [1.0; NUM_JOINTS],
            suspended: false,
            step_index: 0,
            fine_steps: 0,
            clock_us: 0,
            step_dt: cfg.physics.dt_s,
            rng: ChaCha8Rng::seed_from_u64(0),
            sensors: Sensors::default(),
            prev_origin_vel: Vector3::zeros(),
            ball_still_s: 0.0,
            ball_rest: None,
            ball_on_ground: true,
        };
        world.reset(0);
        Ok(world)
    }

    fn ball_start_position(robot: &RobotHandles, sets: &Sets, cfg: &WorldConfig) -> Vector3<f64> {
        let sole = &sets.colliders[robot.soles[1]];
        let foot = iso(sets.bodies[robot.feet[1]].position());
        let local = iso(sole.position_wrt_parent().unwrap_or(&Pose::IDENTITY));
        let half = sole.shape().as_cuboid().expect("sole box").half_extents;
        let centre = foot * local * nalgebra::Point3::origin();
        let toe = foot * local * nalgebra::Point3::new(half.x as f64, 0.0, 0.0);
        let r = 0.5 * cfg.ball.diameter_m;
        Vector3::new(
            toe.x + cfg.ball.gap_to_toe_m + r,
            centre.y + cfg.ball.lateral_offset_m,
            r,
        )
    }

    /// Back to the initial state (stand pose, ball at its start, empty delay lines); `seed` seeds
    /// the sensor noise.
    pub fn reset(&mut self, seed: u64) {
        self.sets.clone_from(&self.initial);
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        for (a, q) in self.actuators.iter_mut().zip(self.stand.iter()) {
            a.reset(*q);
        }
        self.targets = self.stand;
        self.commands = self.stand;
        self.slip = [0.0; NUM_JOINTS];
        self.stick_at = self.stand;
        self.motor_angle = self.stand;
        self.motor_speed = [0.0; NUM_JOINTS];
        self.play_side = [0.0; NUM_JOINTS];
        self.servos_on = true;
        self.suspended = false;
        self.step_index = 0;
        self.fine_steps = 0;
        self.clock_us = 0;
        self.step_dt = self.cfg.physics.dt_s;
        self.params.dt = self.step_dt as Real;
        self.prev_origin_vel = Vector3::zeros();
        self.ball_still_s = 0.0;
        self.ball_rest = None;
        self.ball_on_ground = true;
        self.apply_friction_effects();
        self.sensors = Sensors::default();
        self.read_sensors(self.cfg.physics.control_dt_s);
        self.sensors.accel = Vector3::new(0.0, 0.0, self.cfg.physics.gravity_m_s2);
        self.sensors.torso_accel_world = Vector3::zeros();
    }

    fn apply_friction_effects(&mut self) {
        let mb = self
            .sets
            .multibodies
            .get_multibody_mut(self.robot.multibody)
            .expect("robot");
        for j in Joint::ALL {
            if let Some(id) = self.robot.joint_link[j.index()] {
                let dof = mb.link(id).expect("link").assembly_id();
                mb.frictions_mut()[dof] = self.actuators[j.index()].friction_torque as Real;
            }
        }
    }

    /// Hangs the robot up, as on a stand for motor identification: the torso is lifted 10 cm, so
    /// the feet swing free, and held fixed. `false` lets it go again (where it is).
    pub fn set_suspended(&mut self, on: bool) {
        let ty = if on {
            RigidBodyType::Fixed
        } else {
            RigidBodyType::Dynamic
        };
        let s = &mut self.sets;
        if on && !self.suspended {
            let mut pose = *s.bodies[self.robot.torso].position();
            pose.translation.z += 0.1;
            s.bodies[self.robot.torso].set_position(pose, true);
        }
        s.bodies[self.robot.torso].set_body_type(ty, true);
        if !on {
            s.bodies[self.robot.torso].set_linvel(Vector::ZERO, true);
            s.bodies[self.robot.torso].set_angvel(Vector::ZERO, true);
        }
        let mb = s
            .multibodies
            .get_multibody_mut(self.robot.multibody)
            .expect("robot");
        mb.forward_kinematics(&s.bodies, true);
        mb.update_rigid_bodies(&mut s.bodies, true);
        self.suspended = on;
    }

    /// Whether the torso is held fixed.
    pub fn is_suspended(&self) -> bool {
        self.suspended
    }

    /// Makes RHipYawPitch equal LHipYawPitch exactly (position and velocity, both to their
    /// mean). Rapier enforces the coupling at velocity level only, so under large loads the two
    /// drift apart by up to a few 0.01 rad; one motor drives both on the real robot.
    fn project_hip_coupling(&mut self) {
        let (Some(l), Some(r)) = (
            self.robot.joint_link[Joint::LHipYawPitch.index()],
            self.robot.joint_link[Joint::RHipYawPitch.index()],
        ) else {
            return;
        };
        let s = &mut self.sets;
        let mb = s
            .multibodies
            .get_multibody_mut(self.robot.multibody)
            .expect("robot");
        let (ql, dl) = {
            let k = mb.link(l).expect("link");
            (k.joint().coords()[3], k.assembly_id())
        };
        let (qr, dr) = {
            let k = mb.link(r).expect("link");
            (k.joint().coords()[3], k.assembly_id())
        };
        if ql == qr {
            return;
        }
        let mean = 0.5 * (ql + qr);
        let mut disp = vec![0.0; mb.ndofs()];
        disp[dl] = mean - ql;
        disp[dr] = mean - qr;
        mb.apply_displacements(&disp);
        let mut v = mb.generalized_velocity_mut();
        let vm = 0.5 * (v[dl] + v[dr]);
        v[dl] = vm;
        v[dr] = vm;
        mb.forward_kinematics(&s.bodies, false);
        mb.update_rigid_bodies(&mut s.bodies, false);
    }

    /// The config this world was built from.
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }

    /// The robot description (joint limits, masses).
    pub fn description(&self) -> &RobotDescription {
        &self.desc
    }

    /// The stand pose, rad.
    pub fn stand_pose(&self) -> &JointArray {
        &self.stand
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.clock_us as f64 / 1e6
    }

    /// Physics steps taken at the strike's finer step since the last reset.
    pub fn fine_physics_steps(&self) -> u64 {
        self.fine_steps
    }

    /// Whether the coming control cycle is a strike (`physics.strike_dt_s`): a sole faster than
    /// the strike speed near the ball and closing in on it, or the ball touching the robot.
    fn striking(&self) -> bool {
        let p = &self.cfg.physics;
        if p.strike_dt_s.is_none() {
            return false;
        }
        let ball = self.ball_position();
        let ball_v = self.ball_velocity();
        let soles = self.sole_poses();
        let near_fast = (0..2).any(|i| {
            let body = &self.sets.bodies[self.robot.feet[i]];
            let at = soles[i].translation.vector;
            let v =
                v3(body.velocity_at_point(Vector::new(at.x as Real, at.y as Real, at.z as Real)));
            // a ball at rest, or a sole closing in on it: once the ball has left the foot
            // faster than the foot follows, the coarse step carries on
            let approaching =
                ball_v.norm() < BALL_AT_REST_M_S || (v - ball_v).dot(&(ball - at)) > 0.0;
            (at - ball).norm() <= p.strike_distance_m
                && v.norm() >= p.strike_sole_speed_m_s
                && approaching
        });
        near_fast
            || self
                .sets
                .narrow_phase
                .contact_pairs_with(self.ball_hook.ball)
                .any(|pair| {
                    let other = if pair.collider1 == self.ball_hook.ball {
                        pair.collider2
                    } else {
                        pair.collider1
                    };
                    other != self.ground && self.touching(pair)
                })
    }

    /// Physics steps taken since the last reset.
    pub fn physics_steps(&self) -> u64 {
        self.step_index
    }

    /// Switches all servos on or off (off: no torque at all).
    pub fn set_servos_enabled(&mut self, on: bool) {
        self.servos_on = on;
    }

    /// Scales each servo's stiffness and damping (kp, kd) by a factor, e.g. for motor-parameter
    /// spread in domain randomisation; kept across resets until set again. 1 = the config's gains.
    pub fn set_servo_scale(&mut self, scale: &JointArray) -> Result<()> {
        if let Some(i) = scale.iter().position(|k| !(k.is_finite() && *k > 0.0)) {
            return Err(SimError::InvalidInput(format!(
                "servo scale of {} must be positive, got {}",
                Joint::ALL[i].name(),
                scale[i]
            )));
        }
        self.servo_scale = *scale;
        Ok(())
    }

    /// Sets the turf's rolling-resistance coefficient (domain randomisation); kept across resets.
    pub fn set_rolling_resistance(&mut self, c_rr: f64) -> Result<()> {
        if !(c_rr.is_finite() && c_rr >= 0.0) {
            return Err(SimError::InvalidInput(format!(
                "rolling resistance must be ≥ 0, got {c_rr}"
            )));
        }
        self.cfg.turf.rolling_resistance = c_rr;
        Ok(())
    }

    /// The latest sensor reading.
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }

    /// The last commands given, rad.
    pub fn commands(&self) -> &JointArray {
        &self.commands
    }

    /// The servo targets after the command effects, rad.
    pub fn servo_targets(&self) -> &JointArray {
        &self.targets
    }

    /// Whether the joint is a hinge of this model (arms and head are merged in the legs model).
    pub fn is_simulated(&self, j: Joint) -> bool {
        self.desc.simulated[j.index()]
    }

    /// One controller cycle: send `command` (rad per joint; entries of joints that are not
    /// simulated, and RHipYawPitch, are ignored), run the physics for one cycle, read sensors.
    pub fn control_step(&mut self, command: &JointArray) -> Result<()> {
        if let Some(i) = command.iter().position(|c| !c.is_finite()) {
            return Err(SimError::InvalidInput(format!(
                "command for {} is {}",
                Joint::ALL[i].name(),
                command[i]
            )));
        }
        let mut cmd = *command;
        cmd[Joint::RHipYawPitch.index()] = cmd[Joint::LHipYawPitch.index()];
        for j in Joint::ALL {
            let spec = self.desc.spec(j);
            cmd[j.index()] = cmd[j.index()].clamp(spec.lower, spec.upper);
        }
        self.commands = cmd;
        for (a, u) in self.actuators.iter_mut().zip(cmd.iter()) {
            a.command(self.clock_us, *u);
        }
        let p = &self.cfg.physics;
        let (dt, fine) = match p.strike_dt_s {
            Some(f) if self.striking() => (f, true),
            _ => (p.dt_s, false),
        };
        if dt != self.step_dt {
            self.step_dt = dt;
            self.params.dt = dt as Real;
        }
        let n = (p.control_dt_s / dt).round() as usize;
        for _ in 0..n {
            self.physics_step(dt)?;
            if fine {
                self.fine_steps += 1;
            }
        }
        self.read_sensors(self.cfg.physics.control_dt_s);
        Ok(())
    }

    fn physics_step(&mut self, dt: f64) -> Result<()> {
        let (q_now, v_now) = if self.has_stiction || self.has_play_after || self.has_servo_limit {
            (self.true_joint_angles(), self.joint_velocities())
        } else {
            ([0.0; NUM_JOINTS], [0.0; NUM_JOINTS])
        };
        let mb = self
            .sets
            .multibodies
            .get_multibody_mut(self.robot.multibody)
            .expect("robot");
        let mut held = [false; NUM_JOINTS];
        for j in Joint::ALL {
            let mut target = self.actuators[j.index()].servo_target(self.clock_us, dt);
            self.targets[j.index()] = target;
            let th = self.actuators[j.index()].stiction_rad;
            if th > 0.0 {
                // Karnopp stick–slip through the servo: a slipping joint's target lags the
                // threshold behind its motion (friction torque kp·th); once its velocity stops
                // or reverses it sticks where it is, held there, until the servo error exceeds
                // the threshold. Static friction holds the joint, not the servo: the hold is
                // stiff (a servo holding the angle as its target would let a loaded joint sink
                // by its sag at every stop)
                let i = j.index();
                let (q, v) = (q_now[i], v_now[i]);
                if self.slip[i] != 0.0 && v * self.slip[i] <= 0.0 {
                    self.slip[i] = 0.0;
                    self.stick_at[i] = q;
                }
                if self.slip[i] == 0.0 {
                    let e = target - self.stick_at[i];
                    if e.abs() <= th {
                        target = self.stick_at[i];
                        held[i] = true;
                    } else {
                        self.slip[i] = e.signum();
                        target -= th * self.slip[i];
                    }
                } else {
                    target -= th * self.slip[i];
                }
            }
            let Some(id) = self.robot.joint_link[j.index()] else {
                continue;
            };
            if j == Joint::RHipYawPitch {
                continue;
            }
            let g = self.cfg.gains_for(j);
            let k = self.servo_scale[j.index()];
            let (mut kp, kd) = if !self.servos_on {
                (0.0, 0.0)
            } else if held[j.index()] {
                (
                    STICTION_STIFFNESS * k * g.kp_nm_per_rad,
                    STICTION_STIFFNESS.sqrt() * k * g.kd_nms_per_rad,
                )
            } else {
                (k * g.kp_nm_per_rad, k * g.kd_nms_per_rad)
            };
            let h = self.actuators[j.index()].play_after_half_rad;
            if h > 0.0 && self.servos_on {
                let i = j.index();
                let play = PlayAfterMotor {
                    half_rad: h,
                    kp,
                    kd,
                    limit_nm: self.desc.torque_limit(&self.cfg, j),
                    rotor_kg_m2: self.cfg.physics.armature_kg_m2.max(1e-5),
                };
                let (side, m, mv) = play.step(
                    self.play_side[i],
                    self.motor_angle[i],
                    self.motor_speed[i],
                    target,
                    q_now[i],
                    v_now[i],
                    dt,
                );
                (self.play_side[i], self.motor_angle[i], self.motor_speed[i]) = (side, m, mv);
                if side == 0.0 {
                    // the link is free inside the play, slowed only by the drag of its bearing
                    // and gears (taken as the servo's damping): unloaded it stays where the
                    // motor left it, loaded it sinks onto the motor
                    kp = 0.0;
                } else {
                    // the servo drives the link through the motor bearing on it
                    target -= side * h;
                }
            }
            let link = mb.link_mut(id).expect("link");
            let a = &self.actuators[j.index()];
            if self.has_servo_limit && kp > 0.0 && kd > 0.0 && !held[j.index()] {
                // a speed limit in the servo: the PD is a cascade kd·(v_ref − q̇) with
                // v_ref = (kp/kd)·(target − q); past the limit v_ref is clamped, and the servo
                // holds the joint to that speed with its damping alone (`q_now` is read only
                // when some joint has such a limit)
                let v_ref = kp / kd * (target - q_now[j.index()]);
                if v_ref > a.servo_v_pos || v_ref < -a.servo_v_neg {
                    link.joint.data.set_motor(
                        JointAxis::AngX,
                        q_now[j.index()] as Real,
                        v_ref.clamp(-a.servo_v_neg, a.servo_v_pos) as Real,
                        0.0,
                        kd as Real,
                    );
                    continue;
                }
            }
            link.joint.data.set_motor_position(
                JointAxis::AngX,
                target as Real,
                kp as Real,
                kd as Real,
            );
        }
        let s = &mut self.sets;
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut s.islands,
            &mut s.broad_phase,
            &mut s.narrow_phase,
            &mut s.bodies,
            &mut s.colliders,
            &mut s.impulse_joints,
            &mut s.multibodies,
            &mut s.soft_bodies,
            &mut s.ccd,
            &self.ball_hook,
            &(),
        );
        self.step_index += 1;
        self.clock_us += (dt * 1e6).round() as u64;
        self.project_hip_coupling();
        self.turf_on_ball(dt);
        self.check_blow_up()
    }

    /// Rolling resistance and viscous drag of the turf, applied as a velocity change to a ball
    /// that touches the ground: the rolling state (v and ω = ẑ×v/r together) slows by
    /// c_rr·g·dt, then by the factor exp(−c_v·dt). A ball slower than one step's deceleration
    /// stops.
    fn turf_on_ball(&mut self, dt: f64) {
        let r = 0.5 * self.cfg.ball.diameter_m;
        let g = self.cfg.physics.gravity_m_s2;
        let ball = &mut self.sets.bodies[self.ball];
        let p = v3(ball.translation());
        let v = v3(ball.linvel());
        let w = v3(ball.angvel());
        self.ball_on_ground = p.z - r < TOUCH_DISTANCE;
        if self.ball_on_ground {
            let vh = Vector3::new(v.x, v.y, 0.0);
            let speed = vh.norm();
            let decel = self.cfg.turf.rolling_resistance * g * dt;
            let (new_vh, new_w) = if speed <= decel {
                (Vector3::zeros(), Vector3::zeros())
            } else {
                let factor =
                    (speed - decel) / speed * (-self.cfg.turf.viscous_drag_per_s * dt).exp();
                let dv = vh * (factor - 1.0);
                let dw = Vector3::z().cross(&dv) / r;
                (vh + dv, w + dw)
            };
            ball.set_linvel(
                Vector::new(new_vh.x as Real, new_vh.y as Real, v.z as Real),
                false,
            );
            ball.set_angvel(
                Vector::new(new_w.x as Real, new_w.y as Real, new_w.z as Real),
                false,
            );
        }
        let speed = v3(ball.linvel()).norm();
        if speed < self.cfg.ball.rest_speed_m_s && self.ball_on_ground {
            self.ball_still_s += dt;
            if self.ball_still_s >= self.cfg.ball.rest_time_s && self.ball_rest.is_none() {
                self.ball_rest = Some((p, self.time()));
            }
        } else {
            self.ball_still_s = 0.0;
            self.ball_rest = None;
        }
    }

    fn check_blow_up(&self) -> Result<()> {
        let t = self.time();
        let check = |h: RigidBodyHandle, name: &str| -> Result<()> {
            let b = &self.sets.bodies[h];
            let v = v3(b.linvel());
            let w = v3(b.angvel());
            let p = v3(b.translation());
            if !(v
                .iter()
                .chain(w.iter())
                .chain(p.iter())
                .all(|x| x.is_finite()))
            {
                return Err(SimError::BlowUp {
                    time_s: t,
                    what: format!("{name} has a non-finite state"),
                });
            }
            if v.norm() > ABSURD_SPEED || w.norm() > ABSURD_SPIN || p.norm() > 1e3 {
                return Err(SimError::BlowUp {
                    time_s: t,
                    what: format!(
                        "{name} moves absurdly: |v| = {:.1} m/s, |ω| = {:.1} rad/s",
                        v.norm(),
                        w.norm()
                    ),
                });
            }
            Ok(())
        };
        for (h, name) in self
            .robot
            .link_bodies
            .iter()
            .zip(self.robot.link_names.iter())
        {
            check(*h, name)?;
        }
        check(self.ball, "ball")
    }

    fn read_sensors(&mut self, dt: f64) {
        let q = self.true_joint_angles();
        for j in Joint::ALL {
            let a = &mut self.actuators[j.index()];
            let gauss: f64 = if a.has_noise() {
                StandardNormal.sample(&mut self.rng)
            } else {
                0.0
            };
            self.sensors.joint_angles[j.index()] = a.sample(q[j.index()], gauss);
        }
        let torso = &self.sets.bodies[self.robot.torso];
        let pose = iso(torso.position());
        let w_world = v3(torso.angvel());
        let origin = pose.translation.vector;
        let v_origin = v3(torso.linvel()) + w_world.cross(&(origin - v3(torso.center_of_mass())));
        let a_world = (v_origin - self.prev_origin_vel) / dt;
        self.prev_origin_vel = v_origin;
        let rot_inv = pose.rotation.inverse();
        let gz = Vector3::new(0.0, 0.0, self.cfg.physics.gravity_m_s2);
        let imu = &self.cfg.imu;
        let mut noise = |s: f64| -> Vector3<f64> {
            if s > 0.0 {
                Vector3::from_fn(|_, _| {
                    let g: f64 = StandardNormal.sample(&mut self.rng);
                    s * g
                })
            } else {
                Vector3::zeros()
            }
        };
        let (gyro_n, accel_n, angle_n) = (
            noise(imu.gyro_noise_rad_s),
            noise(imu.accel_noise_m_s2),
            noise(imu.angle_noise_rad),
        );
        let (r, p, y) = pose.rotation.euler_angles();
        self.sensors.time_s = self.time();
        self.sensors.torso_rpy = Vector3::new(r, p, y) + angle_n;
        self.sensors.gyro = rot_inv * w_world + gyro_n;
        self.sensors.accel = rot_inv * (a_world + gz) + accel_n;
        self.sensors.torso_accel_world = a_world;
    }

    /// True joint angles, rad (joints that are not simulated report their fixed stand angle).
    pub fn true_joint_angles(&self) -> JointArray {
        let mb = self
            .sets
            .multibodies
            .get_multibody(self.robot.multibody)
            .expect("robot");
        let mut q = self.stand;
        for j in Joint::ALL {
            if let Some(id) = self.robot.joint_link[j.index()] {
                q[j.index()] = mb.link(id).expect("link").joint().coords()[3] as f64;
            }
        }
        q
    }

    /// True joint velocities, rad/s.
    pub fn joint_velocities(&self) -> JointArray {
        let mb = self
            .sets
            .multibodies
            .get_multibody(self.robot.multibody)
            .expect("robot");
        let v = mb.generalized_velocity();
        let mut out = [0.0; NUM_JOINTS];
        for j in Joint::ALL {
            if let Some(id) = self.robot.joint_link[j.index()] {
                out[j.index()] = v[mb.link(id).expect("link").assembly_id()] as f64;
            }
        }
        out
    }

    /// The servo torques of the last step, N·m: kp·(target − q) − kd·q̇, clipped to the limit
    /// (Rapier does not report multibody motor torques, so this is the servo law's own value).
    pub fn servo_torques(&self) -> JointArray {
        let q = self.true_joint_angles();
        let qd = self.joint_velocities();
        let mut tau = [0.0; NUM_JOINTS];
        if !self.servos_on {
            return tau;
        }
        for j in Joint::ALL {
            if !self.is_simulated(j) || j == Joint::RHipYawPitch {
                continue;
            }
            let g = self.cfg.gains_for(j);
            let limit = self.desc.torque_limit(&self.cfg, j);
            let i = j.index();
            let k = self.servo_scale[i];
            // with play after the motor the servo acts through the side the motor bears on,
            // and a link free inside the play feels only the drag
            let h = self.actuators[i].play_after_half_rad;
            let (kp, target) = if h > 0.0 && self.play_side[i] == 0.0 {
                (0.0, 0.0)
            } else {
                (k * g.kp_nm_per_rad, self.targets[i] - self.play_side[i] * h)
            };
            tau[i] = (kp * (target - q[i]) - k * g.kd_nms_per_rad * qd[i]).clamp(-limit, limit);
        }
        tau
    }

    /// Whole-robot centre of mass in the world frame, m.
    pub fn com(&self) -> Vector3<f64> {
        let mut sum = Vector3::zeros();
        let mut mass = 0.0;
        for h in &self.robot.link_bodies {
            let b = &self.sets.bodies[*h];
            let m = b.mass() as f64;
            sum += v3(b.center_of_mass()) * m;
            mass += m;
        }
        if mass > 0.0 {
            sum / mass
        } else {
            sum
        }
    }

    /// Every robot link's mass, centre of mass, velocity and angular momentum: what a whole-body
    /// momentum balance (the multibody ZMP) needs.
    pub fn link_momenta(&self) -> Vec<LinkMomentum> {
        self.robot
            .link_bodies
            .iter()
            .map(|h| {
                let b = &self.sets.bodies[*h];
                let inertia = b.mass_properties().effective_angular_inertia();
                LinkMomentum {
                    mass_kg: b.mass() as f64,
                    com: v3(b.center_of_mass()),
                    velocity: v3(b.linvel()),
                    angular_momentum: v3(inertia * b.angvel()),
                }
            })
            .collect()
    }

    /// Total robot mass as simulated, kg.
    pub fn robot_mass(&self) -> f64 {
        self.robot
            .link_bodies
            .iter()
            .map(|h| self.sets.bodies[*h].mass() as f64)
            .sum()
    }

    /// Pose of the torso frame in the world.
    pub fn torso_pose(&self) -> Isometry3<f64> {
        iso(self.sets.bodies[self.robot.torso].position())
    }

    /// Pose of a link frame in the world, by link name.
    pub fn link_pose(&self, name: &str) -> Option<Isometry3<f64>> {
        self.robot
            .bodies
            .get(name)
            .map(|h| iso(self.sets.bodies[*h].position()))
    }

    /// Pose of each sole's box centre in the world (left, right).
    pub fn sole_poses(&self) -> [Isometry3<f64>; 2] {
        // from the body pose: collider poses are only refreshed by a physics step
        [0, 1].map(|i| {
            let c = &self.sets.colliders[self.robot.soles[i]];
            iso(self.sets.bodies[self.robot.feet[i]].position())
                * iso(c.position_wrt_parent().unwrap_or(&Pose::IDENTITY))
        })
    }

    /// Angle between the torso's z axis and the vertical, rad.
    pub fn torso_tilt(&self) -> f64 {
        let z = self.torso_pose().rotation * Vector3::z();
        z.z.clamp(-1.0, 1.0).acos()
    }

    fn touching(&self, pair: &ContactPair) -> bool {
        pair.manifolds()
            .iter()
            .any(|m| m.points.iter().any(|p| (p.dist as f64) < TOUCH_DISTANCE))
    }

    /// Whether each sole (left, right) touches the ground.
    pub fn foot_contacts(&self) -> [bool; 2] {
        [0, 1].map(|i| {
            self.sets
                .narrow_phase
                .contact_pair(self.robot.soles[i], self.ground)
                .is_some_and(|p| self.touching(p))
        })
    }

    /// The first robot link other than the soles that touches the ground, if any.
    pub fn non_sole_ground_contact(&self) -> Option<String> {
        for pair in self.sets.narrow_phase.contact_pairs_with(self.ground) {
            let other = if pair.collider1 == self.ground {
                pair.collider2
            } else {
                pair.collider1
            };
            if self.robot.soles.contains(&other) {
                continue;
            }
            if let Some(link) = self.robot.colliders.get(&other) {
                if self.touching(pair) {
                    return Some(self.robot.link_names[*link].clone());
                }
            }
        }
        None
    }

    /// Ground contact points and normal forces under each sole (left, right) over the last step:
    /// (point in that sole's own frame, N). The sole frame is the one of [`Self::sole_poses`];
    /// points are taken in it directly (the collider's world pose is refreshed only by the next
    /// physics step, so mapping through it would mix two instants).
    pub fn sole_contact_forces(&self) -> [Vec<(Vector3<f64>, f64)>; 2] {
        let dt = self.step_dt;
        [0, 1].map(|i| {
            let sole = self.robot.soles[i];
            let mut out = Vec::new();
            let Some(pair) = self.sets.narrow_phase.contact_pair(sole, self.ground) else {
                return out;
            };
            let sole_first = pair.collider1 == sole;
            for m in pair.manifolds() {
                for pt in &m.points {
                    let local = if sole_first { pt.local_p1 } else { pt.local_p2 };
                    let p = v3(local);
                    let f = pt.data.impulse as f64 / dt;
                    if f > 0.0 {
                        out.push((p, f));
                    }
                }
            }
            out
        })
    }

    /// Whether the robot has fallen, and why.
    pub fn fallen(&self) -> Option<Fall> {
        let tilt = self.torso_tilt().to_degrees();
        if tilt > self.cfg.robot.fall_tilt_deg {
            return Some(Fall::Tilt(tilt));
        }
        self.non_sole_ground_contact().map(Fall::Touch)
    }

    /// Ball centre, m.
    pub fn ball_position(&self) -> Vector3<f64> {
        v3(self.sets.bodies[self.ball].translation())
    }

    /// Ball velocity, m/s.
    pub fn ball_velocity(&self) -> Vector3<f64> {
        v3(self.sets.bodies[self.ball].linvel())
    }

    /// Ball angular velocity, world frame, rad/s.
    pub fn ball_angular_velocity(&self) -> Vector3<f64> {
        v3(self.sets.bodies[self.ball].angvel())
    }

    /// Where the ball starts after a reset (in front of the right foot).
    pub fn ball_start(&self) -> Vector3<f64> {
        self.ball_start
    }

    /// The ball's start in front of the given kick foot (the robot is symmetric: y mirrored).
    pub fn ball_start_for(&self, side: crate::kinematics::Side) -> Vector3<f64> {
        let mut p = self.ball_start;
        if side == crate::kinematics::Side::Left {
            p.y = -p.y;
        }
        p
    }

    /// Puts the ball at `position` with linear velocity `velocity`, rolling without slip
    /// (ω = ẑ×v/r) when `rolling` is set, else without spin.
    pub fn set_ball(
        &mut self,
        position: Vector3<f64>,
        velocity: Vector3<f64>,
        rolling: bool,
    ) -> Result<()> {
        if !(position
            .iter()
            .chain(velocity.iter())
            .all(|x| x.is_finite()))
        {
            return Err(SimError::InvalidInput(
                "ball position and velocity must be finite".into(),
            ));
        }
        let r = 0.5 * self.cfg.ball.diameter_m;
        let w = if rolling {
            Vector3::z().cross(&velocity) / r
        } else {
            Vector3::zeros()
        };
        let b = &mut self.sets.bodies[self.ball];
        b.set_translation(
            Vector::new(position.x as Real, position.y as Real, position.z as Real),
            true,
        );
        b.set_linvel(
            Vector::new(velocity.x as Real, velocity.y as Real, velocity.z as Real),
            true,
        );
        b.set_angvel(Vector::new(w.x as Real, w.y as Real, w.z as Real), true);
        self.ball_still_s = 0.0;
        self.ball_rest = None;
        Ok(())
    }

    /// Where and when the ball came to rest (speed below the rest speed for the rest time).
    pub fn ball_rest(&self) -> Option<(Vector3<f64>, f64)> {
        self.ball_rest
    }

    /// Moves the robot far from the ball's path (for ball-only runs): removes nothing, just keeps
    /// the servos on; the ball is placed by the caller.
    pub fn robot_foot_positions(&self) -> [Vector3<f64>; 2] {
        self.sole_poses().map(|p| p.translation.vector)
    }
}

/// Play between a position servo's motor and its link (a `backlash` with `after_motor`): the motor
/// is a rotor of its own, driven by the servo; it drives the link only while bearing on one side
/// of the play, and the link moves freely (under its own load) while the motor crosses the play.
#[derive(Clone, Copy, Debug)]
struct PlayAfterMotor {
    half_rad: f64,
    kp: f64,
    kd: f64,
    limit_nm: f64,
    rotor_kg_m2: f64,
}

impl PlayAfterMotor {
    /// One physics step of `dt`: from the side the motor bears on (+1, −1, 0 = free), its angle
    /// and speed, the servo target and the link's angle and speed, returns the new side, motor
    /// angle and speed. While bearing, the motor moves with the link; it lets go when the servo
    /// pulls it off the link, then turns on its own (semi-implicit substeps) until it meets
    /// either side of the play again.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        side: f64,
        motor: f64,
        speed: f64,
        target: f64,
        q: f64,
        v: f64,
        dt: f64,
    ) -> (f64, f64, f64) {
        let torque = |m: f64, w: f64| {
            (self.kp * (target - m) - self.kd * w).clamp(-self.limit_nm, self.limit_nm)
        };
        if side != 0.0 {
            let m = q + side * self.half_rad;
            if torque(m, v) * side >= 0.0 {
                return (side, m, v);
            }
        }
        let (mut m, mut w) = if side != 0.0 {
            (q + side * self.half_rad, v)
        } else {
            (motor, speed)
        };
        let n = (dt / 2.5e-4).ceil().max(1.0) as usize;
        let hs = dt / n as f64;
        for _ in 0..n {
            w += hs * torque(m, w) / self.rotor_kg_m2;
            m += hs * w;
        }
        // the link's angle at the end of the step, as far as this step can tell
        let q_next = q + v * dt;
        if m - q_next >= self.half_rad {
            (1.0, q_next + self.half_rad, v)
        } else if q_next - m >= self.half_rad {
            (-1.0, q_next - self.half_rad, v)
        } else {
            (0.0, m, w)
        }
    }
}
