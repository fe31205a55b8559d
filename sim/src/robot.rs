//! The NAO as a Rapier multibody: URDF loading, the optional arm/head merge, servos,
//! HipYawPitch coupling and the stand pose.
//!
//! The torso is the floating root (the URDF written for this project has no `base_link`).
//! With [`ModelKind::Legs`] the arm and head chains are folded into the torso body at their
//! stand-pose angles: their masses, COMs and inertias are combined exactly (parallel-axis
//! theorem) and their collision shapes move onto the torso, so the whole-body mass and COM at
//! the stand pose are unchanged while the multibody has 12 hinges instead of 24.

use crate::config::{ModelKind, WorldConfig};
use crate::error::{Result, SimError};
use crate::joints::{Joint, JointArray, NUM_JOINTS};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;
use rapier3d_urdf::{urdf_rs, UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};
use std::collections::HashMap;

/// Name of the root link.
pub const TORSO: &str = "torso";
/// Link carrying the left sole.
pub const LEFT_FOOT: &str = "l_ankle";
/// Link carrying the right sole.
pub const RIGHT_FOOT: &str = "r_ankle";

/// Static facts of one URDF joint.
#[derive(Clone, Debug)]
pub struct JointSpec {
    /// Lower position limit, rad.
    pub lower: f64,
    /// Upper position limit, rad.
    pub upper: f64,
    /// URDF velocity limit, rad/s.
    pub velocity: f64,
    /// URDF effort, N·m.
    pub effort: f64,
    /// Joint origin in the parent link frame, m.
    pub origin: Vector3<f64>,
    /// Unit axis in the joint frame.
    pub axis: Vector3<f64>,
    /// Parent link name.
    pub parent: String,
    /// Child link name.
    pub child: String,
}

/// The parsed, checked robot description (before it enters a physics world).
#[derive(Clone, Debug)]
pub struct RobotDescription {
    /// The URDF as parsed (after the optional merge).
    pub urdf: urdf_rs::Robot,
    /// The URDF as parsed, before any merge (all 25 links; for kinematics).
    pub full_urdf: urdf_rs::Robot,
    /// Joint facts for all 24 joints, from the original URDF.
    pub joints: Vec<JointSpec>,
    /// Which joints are hinges in this model.
    pub simulated: [bool; NUM_JOINTS],
    /// Total mass, kg.
    pub total_mass: f64,
    /// Name used in messages.
    pub file: String,
}

fn urdf_err(file: &str, reason: impl Into<String>) -> SimError {
    SimError::Urdf {
        file: file.to_string(),
        reason: reason.into(),
    }
}

fn rpy_rotation(rpy: &[f64; 3]) -> Rotation3<f64> {
    Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2])
}

impl RobotDescription {
    /// Parses and checks a URDF text; merges arms and head into the torso for the legs model.
    pub fn parse(text: &str, file: &str, cfg: &WorldConfig) -> Result<Self> {
        let mut urdf = urdf_rs::read_from_string(text)
            .map_err(|e| urdf_err(file, format!("malformed: {e}")))?;
        let mut joints = Vec::with_capacity(NUM_JOINTS);
        for j in Joint::ALL {
            let uj = urdf
                .joints
                .iter()
                .find(|u| u.name == j.name())
                .ok_or_else(|| urdf_err(file, format!("joint `{}` is missing", j.name())))?;
            if !matches!(uj.joint_type, urdf_rs::JointType::Revolute) {
                return Err(urdf_err(
                    file,
                    format!("joint `{}` must be revolute", j.name()),
                ));
            }
            let axis = Vector3::from(uj.axis.xyz.0);
            let l = &uj.limit;
            let vals = [l.lower, l.upper, l.velocity, l.effort, axis.norm()];
            if vals.iter().any(|v| !v.is_finite())
                || l.lower >= l.upper
                || l.velocity <= 0.0
                || l.effort <= 0.0
            {
                return Err(urdf_err(file, format!("joint `{}`: limits/axis must be finite with lower < upper and positive velocity and effort", j.name())));
            }
            joints.push(JointSpec {
                lower: l.lower,
                upper: l.upper,
                velocity: l.velocity,
                effort: l.effort,
                origin: Vector3::from(uj.origin.xyz.0),
                axis: axis.normalize(),
                parent: uj.parent.link.clone(),
                child: uj.child.link.clone(),
            });
        }
        if !urdf.links.iter().any(|l| l.name == TORSO) {
            return Err(urdf_err(file, "link `torso` is missing"));
        }
        for l in &urdf.links {
            let m = l.inertial.mass.value;
            if !m.is_finite() || m <= 0.0 {
                return Err(urdf_err(
                    file,
                    format!("link `{}`: mass must be positive, got {m}", l.name),
                ));
            }
        }
        for name in [LEFT_FOOT, RIGHT_FOOT] {
            let has_box = urdf.links.iter().find(|l| l.name == name).is_some_and(|l| {
                l.collision
                    .iter()
                    .any(|c| matches!(c.geometry, urdf_rs::Geometry::Box { .. }))
            });
            if !has_box {
                return Err(urdf_err(
                    file,
                    format!("link `{name}` needs a box collision shape (the sole)"),
                ));
            }
        }
        let total_mass = urdf.links.iter().map(|l| l.inertial.mass.value).sum();
        let full_urdf = urdf.clone();
        let mut simulated = [true; NUM_JOINTS];
        if cfg.robot.model == ModelKind::Legs {
            let upper: Vec<Joint> = Joint::ALL.iter().copied().filter(|j| !j.is_leg()).collect();
            merge_into_torso(&mut urdf, &upper, cfg);
            for j in upper {
                simulated[j.index()] = false;
            }
        }
        Ok(RobotDescription {
            urdf,
            full_urdf,
            joints,
            simulated,
            total_mass,
            file: file.to_string(),
        })
    }

    /// Facts of one joint.
    pub fn spec(&self, j: Joint) -> &JointSpec {
        &self.joints[j.index()]
    }

    /// The servo's torque limit on joint `j`, N·m: the config's factor times the URDF effort.
    pub fn torque_limit(&self, cfg: &WorldConfig, j: Joint) -> f64 {
        cfg.gains_for(j).torque_limit_factor * self.spec(j).effort
    }
}

/// Pose of every link of the subtrees under `roots` in the torso frame, at the stand angles.
fn subtree_poses(
    urdf: &urdf_rs::Robot,
    cfg: &WorldConfig,
) -> HashMap<String, nalgebra::Isometry3<f64>> {
    let mut poses = HashMap::new();
    poses.insert(TORSO.to_string(), nalgebra::Isometry3::identity());
    // joints are listed roots first in the project's URDF, but do not rely on it
    let mut changed = true;
    while changed {
        changed = false;
        for j in &urdf.joints {
            if poses.contains_key(&j.child.link) {
                continue;
            }
            let Some(parent) = poses.get(&j.parent.link).copied() else {
                continue;
            };
            let angle = Joint::from_name(&j.name).map_or(0.0, |jj| cfg.stand_angle(jj));
            let axis = nalgebra::Unit::new_normalize(Vector3::from(j.axis.xyz.0));
            let origin = nalgebra::Isometry3::from_parts(
                Translation3::from(Vector3::from(j.origin.xyz.0)),
                UnitQuaternion::from_rotation_matrix(&rpy_rotation(&j.origin.rpy.0)),
            );
            let rot = nalgebra::Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&axis, angle),
            );
            poses.insert(j.child.link.clone(), parent * origin * rot);
            changed = true;
        }
    }
    poses
}

/// Folds the links moved by `upper` joints into the torso (mass, COM, inertia, collisions).
fn merge_into_torso(urdf: &mut urdf_rs::Robot, upper: &[Joint], cfg: &WorldConfig) {
    let poses = subtree_poses(urdf, cfg);
    // every link below an upper joint
    let mut merged: Vec<String> = Vec::new();
    let mut frontier: Vec<String> = urdf
        .joints
        .iter()
        .filter(|j| upper.iter().any(|u| u.name() == j.name) && j.parent.link == TORSO)
        .map(|j| j.child.link.clone())
        .collect();
    while let Some(l) = frontier.pop() {
        frontier.extend(
            urdf.joints
                .iter()
                .filter(|j| j.parent.link == l)
                .map(|j| j.child.link.clone()),
        );
        merged.push(l);
    }
    let mut parts: Vec<(f64, Vector3<f64>, Matrix3<f64>)> = Vec::new();
    let mut collisions = Vec::new();
    for link in urdf
        .links
        .iter()
        .filter(|l| l.name == TORSO || merged.contains(&l.name))
    {
        let pose = poses[&link.name];
        let ine = &link.inertial;
        let r_in = rpy_rotation(&ine.origin.rpy.0);
        let i = &ine.inertia;
        let i_local = Matrix3::new(
            i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
        );
        let rot = pose.rotation.to_rotation_matrix() * r_in;
        let com = pose * nalgebra::Point3::from(Vector3::from(ine.origin.xyz.0));
        parts.push((
            ine.mass.value,
            com.coords,
            rot.matrix() * i_local * rot.matrix().transpose(),
        ));
        if link.name != TORSO {
            for c in &link.collision {
                let local = nalgebra::Isometry3::from_parts(
                    Translation3::from(Vector3::from(c.origin.xyz.0)),
                    UnitQuaternion::from_rotation_matrix(&rpy_rotation(&c.origin.rpy.0)),
                );
                let world = pose * local;
                let (r, p, y) = world.rotation.euler_angles();
                let mut c2 = c.clone();
                c2.origin.xyz = urdf_rs::Vec3(world.translation.vector.into());
                c2.origin.rpy = urdf_rs::Vec3([r, p, y]);
                collisions.push(c2);
            }
        }
    }
    let mass: f64 = parts.iter().map(|p| p.0).sum();
    let com: Vector3<f64> = parts.iter().map(|p| p.1 * p.0).sum::<Vector3<f64>>() / mass;
    let mut inertia = Matrix3::zeros();
    for (m, c, i) in &parts {
        let d = c - com;
        inertia += i + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
    }
    let torso = urdf
        .links
        .iter_mut()
        .find(|l| l.name == TORSO)
        .expect("checked in parse");
    torso.inertial.mass.value = mass;
    torso.inertial.origin.xyz = urdf_rs::Vec3(com.into());
    torso.inertial.origin.rpy = urdf_rs::Vec3([0.0; 3]);
    let ti = &mut torso.inertial.inertia;
    ti.ixx = inertia[(0, 0)];
    ti.iyy = inertia[(1, 1)];
    ti.izz = inertia[(2, 2)];
    ti.ixy = inertia[(0, 1)];
    ti.ixz = inertia[(0, 2)];
    ti.iyz = inertia[(1, 2)];
    torso.collision.extend(collisions);
    urdf.links.retain(|l| !merged.contains(&l.name));
    urdf.joints.retain(|j| !merged.contains(&j.child.link));
}

/// Handles of the robot inside a physics world.
#[derive(Clone, Debug)]
pub struct RobotHandles {
    /// The multibody.
    pub multibody: MultibodyIndex,
    /// Rigid body of each link, by link name.
    pub bodies: HashMap<String, RigidBodyHandle>,
    /// Link of each link's body, in the same order as `link_names`.
    pub link_bodies: Vec<RigidBodyHandle>,
    /// Link names.
    pub link_names: Vec<String>,
    /// Multibody link id of each joint's child, if the joint is simulated.
    pub joint_link: [Option<usize>; NUM_JOINTS],
    /// Assembly (generalized-coordinate) index of each simulated joint with the free root it has
    /// at load time (a suspended, fixed torso shifts these by 6: ask the link then).
    pub joint_dof: [Option<usize>; NUM_JOINTS],
    /// Collider handles of the two soles (left, right).
    pub soles: [ColliderHandle; 2],
    /// Every robot collider with the index of its link in `link_names`.
    pub colliders: HashMap<ColliderHandle, usize>,
    /// Torso body.
    pub torso: RigidBodyHandle,
    /// Foot bodies (left, right).
    pub feet: [RigidBodyHandle; 2],
}

/// Collision groups: robot, ground, ball.
pub const GROUP_ROBOT: Group = Group::GROUP_1;
/// Ground collision group.
pub const GROUP_GROUND: Group = Group::GROUP_2;
/// Ball collision group.
pub const GROUP_BALL: Group = Group::GROUP_3;

/// Inserts the robot into the sets, sets up servos, coupling, damping, armature and the stand
/// pose with the soles `clearance` above z = 0.
pub fn insert_robot(
    desc: &RobotDescription,
    cfg: &WorldConfig,
    bodies: &mut RigidBodySet,
    colliders: &mut ColliderSet,
    multibodies: &mut MultibodyJointSet,
) -> Result<RobotHandles> {
    let options = UrdfLoaderOptions {
        create_colliders_from_collision_shapes: true,
        apply_imported_mass_props: true,
        make_roots_fixed: false,
        collider_blueprint: ColliderBuilder::default()
            .density(0.0)
            .friction(cfg.robot.body_friction as Real)
            .collision_groups(InteractionGroups::new(
                GROUP_ROBOT,
                GROUP_GROUND | GROUP_BALL,
                InteractionTestMode::And,
            )),
        rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
        ..Default::default()
    };
    let loaded = UrdfRobot::from_robot(&desc.urdf, options, std::path::Path::new("."));
    let link_names: Vec<String> = loaded
        .links
        .iter()
        .map(|l| desc.urdf.links[l.urdf_link_index].name.clone())
        .collect();
    let handles = loaded.insert_using_multibody_joints(
        bodies,
        colliders,
        multibodies,
        UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
    );
    let mut by_name = HashMap::new();
    let mut link_bodies = Vec::new();
    let mut robot_colliders = HashMap::new();
    for (i, (name, lh)) in link_names.iter().zip(handles.links.iter()).enumerate() {
        by_name.insert(name.clone(), lh.body);
        link_bodies.push(lh.body);
        for c in &lh.colliders {
            robot_colliders.insert(c.handle, i);
        }
    }
    let torso = by_name[TORSO];
    let mb_index = multibodies
        .rigid_body_link(torso)
        .ok_or_else(|| urdf_err(&desc.file, "the torso is not part of a multibody"))?
        .multibody;
    let mut joint_link = [None; NUM_JOINTS];
    for j in Joint::ALL {
        if !desc.simulated[j.index()] {
            continue;
        }
        let child = by_name.get(&desc.spec(j).child).ok_or_else(|| {
            urdf_err(
                &desc.file,
                format!("link `{}` is missing", desc.spec(j).child),
            )
        })?;
        let link = multibodies.rigid_body_link(*child).ok_or_else(|| {
            urdf_err(
                &desc.file,
                format!("joint `{}` did not become a multibody joint", j.name()),
            )
        })?;
        joint_link[j.index()] = Some(link.id);
    }
    let foot_l = *by_name
        .get(LEFT_FOOT)
        .ok_or_else(|| urdf_err(&desc.file, "no l_ankle"))?;
    let foot_r = *by_name
        .get(RIGHT_FOOT)
        .ok_or_else(|| urdf_err(&desc.file, "no r_ankle"))?;
    let sole_of = |body: RigidBodyHandle| -> Result<ColliderHandle> {
        bodies[body]
            .colliders()
            .iter()
            .copied()
            .find(|c| colliders[*c].shape().as_cuboid().is_some())
            .ok_or_else(|| urdf_err(&desc.file, "foot without box sole"))
    };
    let soles = [sole_of(foot_l)?, sole_of(foot_r)?];
    for s in soles {
        colliders[s].set_friction(cfg.robot.sole_friction as Real);
    }

    let mb = multibodies
        .get_multibody_mut(mb_index)
        .expect("just inserted");
    let mut joint_dof = [None; NUM_JOINTS];
    for j in Joint::ALL {
        if let Some(id) = joint_link[j.index()] {
            joint_dof[j.index()] = Some(mb.link(id).expect("link id").assembly_id());
        }
    }
    // no hidden damping (the loader's 0.1 per DoF, also on the free root); armature on hinges
    mb.damping_mut().fill(0.0);
    mb.armature_mut().fill(0.0);
    for dof in joint_dof.iter().flatten() {
        mb.armature_mut()[*dof] = cfg.physics.armature_kg_m2 as Real;
    }
    // one motor drives both HipYawPitch joints
    if let (Some(l), Some(r)) = (
        joint_link[Joint::LHipYawPitch.index()],
        joint_link[Joint::RHipYawPitch.index()],
    ) {
        mb.add_dof_coupling(MultibodyDofCoupling {
            link1: l,
            dof1: 0,
            axis1: 3,
            link2: r,
            dof2: 0,
            axis2: 3,
            coeff: 1.0,
            offset: 0.0,
        });
    }
    // servos
    for j in Joint::ALL {
        let Some(id) = joint_link[j.index()] else {
            continue;
        };
        let link = mb.link_mut(id).expect("link id");
        if j == Joint::RHipYawPitch {
            continue; // driven through the coupling
        }
        let g = cfg.gains_for(j);
        let limit = desc.torque_limit(cfg, j);
        link.joint
            .data
            .set_motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .set_motor_position(
                JointAxis::AngX,
                cfg.stand_angle(j) as Real,
                g.kp_nm_per_rad as Real,
                g.kd_nms_per_rad as Real,
            )
            .set_motor_max_force(JointAxis::AngX, limit as Real);
    }
    let robot = RobotHandles {
        multibody: mb_index,
        bodies: by_name,
        link_bodies,
        link_names,
        joint_link,
        joint_dof,
        soles,
        colliders: robot_colliders,
        torso,
        feet: [foot_l, foot_r],
    };
    let mut stand = [0.0; NUM_JOINTS];
    for j in Joint::ALL {
        stand[j.index()] = cfg.stand_angle(j);
    }
    place_robot(
        &robot,
        &stand,
        cfg.robot.start_clearance_m,
        bodies,
        colliders,
        multibodies,
    );
    Ok(robot)
}

/// Sets the joint angles and puts the robot upright with its lowest sole corner `clearance` above
/// the ground, at the world origin.
pub fn place_robot(
    robot: &RobotHandles,
    angles: &JointArray,
    clearance: f64,
    bodies: &mut RigidBodySet,
    colliders: &ColliderSet,
    multibodies: &mut MultibodyJointSet,
) {
    let mb = multibodies
        .get_multibody_mut(robot.multibody)
        .expect("robot multibody");
    // zero velocities, then move joints to the angles
    mb.generalized_velocity_mut().fill(0.0);
    let mut disp = vec![0.0; mb.ndofs()];
    for j in Joint::ALL {
        if let (Some(id), Some(dof)) = (robot.joint_link[j.index()], robot.joint_dof[j.index()]) {
            let current = mb.link(id).expect("link").joint().coords()[3];
            let target = if j == Joint::RHipYawPitch {
                angles[Joint::LHipYawPitch.index()]
            } else {
                angles[j.index()]
            };
            disp[dof] = target as Real - current;
        }
    }
    mb.apply_displacements(&disp);
    // root upright at the origin
    bodies[robot.torso].set_position(Pose::IDENTITY, false);
    mb.forward_kinematics(bodies, true);
    let mut lowest = Real::INFINITY;
    for (foot, sole) in robot.feet.iter().zip(robot.soles.iter()) {
        let link_id = multibodies.rigid_body_link(*foot).expect("foot link").id;
        let mb = multibodies
            .get_multibody(robot.multibody)
            .expect("robot multibody");
        let foot_pose = *mb.link(link_id).expect("foot").local_to_world();
        let c = &colliders[*sole];
        let local = c.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
        let half = c.shape().as_cuboid().expect("sole box").half_extents;
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let p =
                        foot_pose * (local * Vector::new(sx * half.x, sy * half.y, sz * half.z));
                    lowest = lowest.min(p.z);
                }
            }
        }
    }
    let mb = multibodies
        .get_multibody_mut(robot.multibody)
        .expect("robot multibody");
    bodies[robot.torso].set_position(
        Pose::from_translation(Vector::new(0.0, 0.0, clearance as Real - lowest)),
        false,
    );
    bodies[robot.torso].set_linvel(Vector::ZERO, false);
    bodies[robot.torso].set_angvel(Vector::ZERO, false);
    mb.forward_kinematics(bodies, true);
    mb.update_rigid_bodies(bodies, true);
    for h in &robot.link_bodies {
        bodies[*h].set_linvel(Vector::ZERO, false);
        bodies[*h].set_angvel(Vector::ZERO, false);
    }
}
