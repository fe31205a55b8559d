//! Forward kinematics, the whole-body COM and an analytic leg inverse kinematics for the NAO.
//!
//! All NAO joint frames are parallel to the torso frame at the zero pose, so a link's pose is the
//! product of its joints' translations and axis rotations. The leg IK works on the ankle frame
//! (the AnkleRoll frame, 45.19 mm above the sole) relative to the torso and respects the single
//! HipYawPitch motor: both legs are solved for one given HipYawPitch angle.

use crate::error::{Result, SimError};
use crate::joints::{Joint, JointArray, NUM_JOINTS};
use crate::robot::RobotDescription;
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::HashMap;

/// Leg side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// Left leg.
    Left,
    /// Right leg.
    Right,
}

impl Side {
    /// The six joints of this leg, hip yaw-pitch to ankle roll.
    pub fn joints(self) -> [Joint; 6] {
        match self {
            Side::Left => Joint::LEFT_LEG,
            Side::Right => Joint::RIGHT_LEG,
        }
    }

    /// The ankle link of this leg.
    pub fn foot_link(self) -> &'static str {
        match self {
            Side::Left => crate::robot::LEFT_FOOT,
            Side::Right => crate::robot::RIGHT_FOOT,
        }
    }
}

#[derive(Clone, Debug)]
struct LinkInfo {
    parent: Option<usize>,
    joint: Option<Joint>,
    origin: Vector3<f64>,
    axis: Unit<Vector3<f64>>,
    mass: f64,
    com: Vector3<f64>,
}

/// The kinematic tree of the full robot (all 25 links), from the URDF.
#[derive(Clone, Debug)]
pub struct Kinematics {
    links: Vec<LinkInfo>,
    index: HashMap<String, usize>,
    mass: f64,
    hip_offset: [Vector3<f64>; 2],
    thigh: f64,
    tibia: f64,
    yaw_axis: [Unit<Vector3<f64>>; 2],
    limits: [(f64, f64); NUM_JOINTS],
}

impl Kinematics {
    /// Builds the tree from a robot description (uses the unmerged URDF).
    pub fn new(desc: &RobotDescription) -> Result<Self> {
        let urdf = &desc.full_urdf;
        let mut links: Vec<LinkInfo> = Vec::new();
        let mut index = HashMap::new();
        // torso first, then children in an order where parents come first
        let root = urdf
            .links
            .iter()
            .find(|l| l.name == crate::robot::TORSO)
            .ok_or_else(|| SimError::Urdf {
                file: desc.file.clone(),
                reason: "no torso".into(),
            })?;
        let ine = |l: &rapier3d_urdf::urdf_rs::Link| {
            (
                l.inertial.mass.value,
                Vector3::from(l.inertial.origin.xyz.0),
            )
        };
        let (m, c) = ine(root);
        links.push(LinkInfo {
            parent: None,
            joint: None,
            origin: Vector3::zeros(),
            axis: Vector3::x_axis(),
            mass: m,
            com: c,
        });
        index.insert(root.name.clone(), 0);
        let mut added = true;
        while added {
            added = false;
            for j in &urdf.joints {
                if index.contains_key(&j.child.link) {
                    continue;
                }
                let Some(&p) = index.get(&j.parent.link) else {
                    continue;
                };
                let child = urdf
                    .links
                    .iter()
                    .find(|l| l.name == j.child.link)
                    .ok_or_else(|| SimError::Urdf {
                        file: desc.file.clone(),
                        reason: format!("link `{}` is missing", j.child.link),
                    })?;
                let (m, c) = ine(child);
                index.insert(child.name.clone(), links.len());
                links.push(LinkInfo {
                    parent: Some(p),
                    joint: Joint::from_name(&j.name),
                    origin: Vector3::from(j.origin.xyz.0),
                    axis: Unit::new_normalize(Vector3::from(j.axis.xyz.0)),
                    mass: m,
                    com: c,
                });
                added = true;
            }
        }
        let mass = links.iter().map(|l| l.mass).sum();
        let spec = |j: Joint| desc.spec(j);
        let hip_offset = [
            spec(Joint::LHipYawPitch).origin,
            spec(Joint::RHipYawPitch).origin,
        ];
        let thigh = -spec(Joint::LKneePitch).origin.z;
        let tibia = -spec(Joint::LAnklePitch).origin.z;
        let yaw_axis = [
            Unit::new_normalize(spec(Joint::LHipYawPitch).axis),
            Unit::new_normalize(spec(Joint::RHipYawPitch).axis),
        ];
        let mut limits = [(0.0, 0.0); NUM_JOINTS];
        for j in Joint::ALL {
            limits[j.index()] = (spec(j).lower, spec(j).upper);
        }
        Ok(Kinematics {
            links,
            index,
            mass,
            hip_offset,
            thigh,
            tibia,
            yaw_axis,
            limits,
        })
    }

    /// Pose of every link in the torso frame at joint angles `q`.
    pub fn link_poses(&self, q: &JointArray) -> Vec<Isometry3<f64>> {
        let mut poses: Vec<Isometry3<f64>> = Vec::with_capacity(self.links.len());
        for l in &self.links {
            let pose = match l.parent {
                None => Isometry3::identity(),
                Some(p) => {
                    let angle = l.joint.map_or(0.0, |j| q[j.index()]);
                    poses[p]
                        * Isometry3::from_parts(
                            Translation3::from(l.origin),
                            UnitQuaternion::identity(),
                        )
                        * Isometry3::from_parts(
                            Translation3::identity(),
                            UnitQuaternion::from_axis_angle(&l.axis, angle),
                        )
                }
            };
            poses.push(pose);
        }
        poses
    }

    /// Pose of one link in the torso frame.
    pub fn link_pose(&self, q: &JointArray, name: &str) -> Option<Isometry3<f64>> {
        let i = *self.index.get(name)?;
        Some(self.link_poses(q)[i])
    }

    /// Every link's mass (kg) and centre of mass in the torso frame (m) at joint angles `q`.
    pub fn link_coms(&self, q: &JointArray) -> Vec<(f64, Vector3<f64>)> {
        self.links
            .iter()
            .zip(self.link_poses(q))
            .map(|(l, p)| (l.mass, (p * Point3::from(l.com)).coords))
            .collect()
    }

    /// Whole-body centre of mass in the torso frame, m.
    pub fn com(&self, q: &JointArray) -> Vector3<f64> {
        let poses = self.link_poses(q);
        let sum: Vector3<f64> = self
            .links
            .iter()
            .zip(&poses)
            .map(|(l, p)| (p * Point3::from(l.com)).coords * l.mass)
            .sum();
        sum / self.mass
    }

    /// Static load torques on the joints of one leg that stands on the ground, in the torso
    /// frame at angles `q`: for each of the leg's six joints (hip yaw-pitch to ankle roll), the
    /// moment about its axis of everything distal to it — the ground reaction `force` acting at
    /// `point` plus the weight of the links below the joint under `gravity` (an acceleration,
    /// pointing down) — N·m. A position servo holding the joint must supply the opposite torque,
    /// so a servo of stiffness k deflects the joint by +torque/k.
    pub fn leg_load_torques(
        &self,
        q: &JointArray,
        side: Side,
        point: &Point3<f64>,
        force: &Vector3<f64>,
        gravity: &Vector3<f64>,
    ) -> [f64; 6] {
        let poses = self.link_poses(q);
        let mut out = [0.0; 6];
        for (k, j) in side.joints().iter().enumerate() {
            let Some(li) = self.links.iter().position(|l| l.joint == Some(*j)) else {
                continue;
            };
            let o = Point3::from(poses[li].translation.vector);
            let axis = poses[li].rotation * self.links[li].axis.into_inner();
            let mut m = (point - o).cross(force);
            for (d, l) in self.links.iter().enumerate() {
                if self.descends_from(d, li) {
                    let c = poses[d] * Point3::from(l.com);
                    m += (c - o).cross(&(gravity * l.mass));
                }
            }
            out[k] = axis.dot(&m);
        }
        out
    }

    /// Whether link `d` is `a` or one of its descendants.
    fn descends_from(&self, mut d: usize, a: usize) -> bool {
        loop {
            if d == a {
                return true;
            }
            match self.links[d].parent {
                Some(p) => d = p,
                None => return false,
            }
        }
    }

    /// The joint limits, rad.
    pub fn limits(&self, j: Joint) -> (f64, f64) {
        self.limits[j.index()]
    }

    /// Total mass, kg.
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// Ankle pose of a leg in the torso frame.
    pub fn ankle_pose(&self, q: &JointArray, side: Side) -> Isometry3<f64> {
        self.link_pose(q, side.foot_link())
            .expect("ankle links exist")
    }

    /// Thigh and tibia lengths, m.
    pub fn leg_lengths(&self) -> (f64, f64) {
        (self.thigh, self.tibia)
    }

    /// Leg joint angles that put the ankle frame of `side` at `target` (torso frame) with the
    /// given HipYawPitch angle. The position is met exactly; of the orientation, roll and pitch
    /// are met and a yaw that the fixed HipYawPitch cannot give is ignored. Errors when the
    /// target is out of reach or an angle leaves its limits.
    pub fn leg_ik(
        &self,
        side: Side,
        target: &Isometry3<f64>,
        hip_yaw_pitch: f64,
    ) -> Result<[f64; 6]> {
        let q = self.solve_leg(side, target, hip_yaw_pitch)?;
        for (j, v) in side.joints().iter().zip(q.iter()) {
            let (lo, hi) = self.limits[j.index()];
            if *v < lo - 1e-9 || *v > hi + 1e-9 {
                return Err(SimError::InvalidInput(format!(
                    "leg IK: {} would be {:.3} rad, outside [{lo:.3}, {hi:.3}]",
                    j.name(),
                    v
                )));
            }
        }
        Ok(q)
    }

    /// The geometric solution of [`Self::leg_ik`], without the joint-limit check.
    fn solve_leg(
        &self,
        side: Side,
        target: &Isometry3<f64>,
        hip_yaw_pitch: f64,
    ) -> Result<[f64; 6]> {
        let si = if side == Side::Left { 0 } else { 1 };
        if !target.translation.vector.iter().all(|v| v.is_finite()) || !hip_yaw_pitch.is_finite() {
            return Err(SimError::InvalidInput("leg IK: non-finite target".into()));
        }
        // target in the frame after the HipYawPitch rotation (origin at the hip)
        let yaw = UnitQuaternion::from_axis_angle(&self.yaw_axis[si], hip_yaw_pitch);
        let hip = Isometry3::from_parts(Translation3::from(self.hip_offset[si]), yaw);
        let t = hip.inverse() * target;
        let p = t.translation.vector;
        let (l1, l2) = (self.thigh, self.tibia);
        let d = p.norm();
        if d > l1 + l2 - 1e-9 || d < (l1 - l2).abs() + 1e-6 {
            return Err(SimError::InvalidInput(format!(
                "leg IK: the {side:?} ankle target is {:.1} mm from the hip; the leg reaches {:.1}–{:.1} mm",
                d * 1e3,
                (l1 - l2).abs() * 1e3,
                (l1 + l2) * 1e3
            )));
        }
        // knee from the hip–ankle distance: d² = l1² + l2² + 2 l1 l2 cos(knee)
        let knee = ((d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2))
            .clamp(-1.0, 1.0)
            .acos();
        // ankle position relative to the hip after roll and pitch: R_x(roll) R_y(pitch) w = p
        let w = Vector3::new(-l2 * knee.sin(), 0.0, -l1 - l2 * knee.cos());
        let roll = p.y.atan2(-p.z);
        let rho = (p.y * p.y + p.z * p.z).sqrt();
        // R_y(pitch) w must be (p.x, 0, −rho): rotate w's (x, z) onto (p.x, −rho)
        let pitch = (-rho).atan2(p.x) - w.z.atan2(w.x);
        let pitch = -pitch; // rotation about +y maps (x, z) by (x c + z s, −x s + z c)
        let upper = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
        // remaining rotation R_y(knee + ankle_pitch) R_x(ankle_roll) = upperᵀ · target rotation
        let m = (upper.inverse() * t.rotation).to_rotation_matrix();
        let m = m.matrix();
        let alpha = (-m[(2, 0)]).atan2(m[(0, 0)]);
        let ankle_roll = (-m[(1, 2)]).atan2(m[(1, 1)]);
        let ankle_pitch = alpha - knee;
        Ok([hip_yaw_pitch, roll, pitch, knee, ankle_pitch, ankle_roll])
    }

    /// Like [`Self::leg_ik`], but a target out of reach is pulled onto the reachable sphere and
    /// angles past a limit are clipped to it; the flag says whether anything was changed.
    pub fn leg_ik_clamped(
        &self,
        side: Side,
        target: &Isometry3<f64>,
        hip_yaw_pitch: f64,
    ) -> Result<([f64; 6], bool)> {
        let si = if side == Side::Left { 0 } else { 1 };
        let yaw = UnitQuaternion::from_axis_angle(&self.yaw_axis[si], hip_yaw_pitch);
        let hip = Isometry3::from_parts(Translation3::from(self.hip_offset[si]), yaw);
        let mut t = *target;
        let rel = hip.inverse() * t;
        let d = rel.translation.vector.norm();
        let reach = self.thigh + self.tibia - 1e-6;
        let mut changed = false;
        if d > reach {
            let scaled = rel.translation.vector * (reach / d);
            t = hip * Isometry3::from_parts(Translation3::from(scaled), rel.rotation);
            changed = true;
        }
        let mut q = self.solve_leg(side, &t, hip_yaw_pitch)?;
        for (j, v) in side.joints().iter().zip(q.iter_mut()) {
            let (lo, hi) = self.limits[j.index()];
            if *v < lo || *v > hi {
                *v = v.clamp(lo, hi);
                changed = true;
            }
        }
        Ok((q, changed))
    }

    /// Writes a leg's IK solution into a full joint array.
    pub fn set_leg(q: &mut JointArray, side: Side, angles: &[f64; 6]) {
        for (j, v) in side.joints().iter().zip(angles) {
            q[j.index()] = *v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ModelKind, WorldConfig};
    use rand::{Rng, SeedableRng};

    fn kin() -> Kinematics {
        let mut cfg = WorldConfig::embedded();
        cfg.robot.model = ModelKind::Full;
        let (text, file) = cfg.urdf_text().unwrap();
        Kinematics::new(&RobotDescription::parse(&text, &file, &cfg).unwrap()).unwrap()
    }

    #[test]
    fn the_leg_load_torques_are_the_virtual_work_of_the_ground_reaction_and_the_weights() {
        // τ_j = F·∂p/∂q_j + Σ m_l g·∂c_l/∂q_j with the torso as the base: checked by central
        // differences of forward kinematics, independently of the cross-product formula
        let k = kin();
        let mut q = [0.0; NUM_JOINTS];
        for (j, v) in [
            (Joint::LHipPitch, -0.45),
            (Joint::LKneePitch, 0.9),
            (Joint::LAnklePitch, -0.42),
            (Joint::LHipRoll, 0.05),
            (Joint::LAnkleRoll, -0.04),
            (Joint::LHipYawPitch, -0.1),
        ] {
            q[j.index()] = v;
        }
        let side = Side::Left;
        let foot = k.ankle_pose(&q, side);
        // a ground point 40 mm ahead and 10 mm inside of the ankle, fixed to the foot
        let local = Point3::new(0.04, -0.01, -0.045);
        let point = foot * local;
        let force = Vector3::new(3.0, -1.5, 52.0);
        let gravity = Vector3::new(0.4, -0.2, -9.8);
        let tau = k.leg_load_torques(&q, side, &point, &force, &gravity);
        let eps = 1e-6;
        for (i, j) in side.joints().iter().enumerate() {
            let at = |d: f64| {
                let mut qq = q;
                qq[j.index()] += d;
                let p = k.ankle_pose(&qq, side) * local;
                force.dot(&p.coords) + k.mass() * gravity.dot(&k.com(&qq))
            };
            let fd = (at(eps) - at(-eps)) / (2.0 * eps);
            // central differences of smooth FK: error O(ε²) plus rounding ~1e-9
            assert!(
                (tau[i] - fd).abs() < 1e-6,
                "{}: {} vs finite difference {}",
                j.name(),
                tau[i],
                fd
            );
        }
        // and the loads are not trivially zero: the ankle pitch carries most of the weight's lever
        assert!(tau[4].abs() > 1.0, "{tau:?}");
    }

    #[test]
    fn zero_pose_geometry_matches_the_nao_dimensions() {
        let k = kin();
        let q = [0.0; NUM_JOINTS];
        let a = k.ankle_pose(&q, Side::Left).translation.vector;
        assert!((a - Vector3::new(0.0, 0.05, -0.085 - 0.1 - 0.1029)).norm() < 1e-12);
        let c = k.com(&q);
        // FACTS.md: (21.2, 0, −35.6) mm, rounded to 0.1 mm
        assert!(
            (c.x - 0.0212).abs() < 0.05e-3 && c.y.abs() < 1e-9 && (c.z + 0.0356).abs() < 0.05e-3,
            "{c:?}"
        );
    }

    #[test]
    fn leg_ik_round_trips_with_fk_over_the_workspace() {
        let k = kin();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut worst: f64 = 0.0;
        let mut checked = 0;
        for _ in 0..2000 {
            let mut q = [0.0; NUM_JOINTS];
            let hyp: f64 = rng.random_range(-0.6..0.5);
            for side in [Side::Left, Side::Right] {
                for (i, j) in side.joints().iter().enumerate() {
                    let (lo, hi) = k.limits[j.index()];
                    q[j.index()] = if i == 0 {
                        hyp
                    } else {
                        rng.random_range(lo + 0.05..hi - 0.05)
                    };
                }
            }
            q[Joint::LKneePitch.index()] = q[Joint::LKneePitch.index()].max(0.05);
            q[Joint::RKneePitch.index()] = q[Joint::RKneePitch.index()].max(0.05);
            for side in [Side::Left, Side::Right] {
                let target = k.ankle_pose(&q, side);
                let sol = k.leg_ik(side, &target, hyp).unwrap();
                let mut q2 = q;
                Kinematics::set_leg(&mut q2, side, &sol);
                let got = k.ankle_pose(&q2, side);
                worst = worst.max((got.translation.vector - target.translation.vector).norm());
                // with the true HipYawPitch the orientation is reachable too
                assert!(got.rotation.angle_to(&target.rotation) < 1e-6);
                checked += 1;
            }
        }
        // issue bound: 1e-6 m
        assert!(
            worst < 1e-6,
            "worst round-trip error {worst} m over {checked} poses"
        );
    }

    #[test]
    fn unreachable_targets_are_reported() {
        let k = kin();
        let far = Isometry3::translation(0.0, 0.05, -0.5);
        assert!(k
            .leg_ik(Side::Left, &far, 0.0)
            .unwrap_err()
            .to_string()
            .contains("reaches"));
        assert!(k
            .leg_ik(Side::Left, &Isometry3::translation(f64::NAN, 0.0, 0.0), 0.0)
            .is_err());
    }
}
