//! ZMP estimation (eq. 3–4 of the paper) and the "true" ZMP from contact forces.
//!
//! Cart-table model: p = c − (c_z / g)·c̈ in the horizontal plane, with
//! - c, the COM in the support-foot frame, from the **motor model's predicted** joint angles and
//!   forward kinematics (initialised from the sensors at the start of the motion, then driven by
//!   the commands only);
//! - a tilt correction added to c: P·(γ − φ), γ the torso orientation the model expects (upright)
//!   and φ the IMU's; P = (30, −30) mm/rad by default for (pitch → x, roll → y), i.e. the COM is
//!   taken 30 mm further forward per radian the torso pitches forward more than expected;
//! - c̈, the IMU's torso acceleration (world frame, gravity removed) instead of the COM's.
//!
//! Options (`configs/world.toml [estimator]`, all off by default): γ from the estimator's own
//! forward kinematics with the support sole flat instead of upright; c̈ from the second difference
//! of the estimated COM instead of the IMU. A motor model with `compliance_rad_per_nm` lets the
//! support leg give way under the ground reaction it estimates (the whole weight plus the measured
//! acceleration, at the ZMP of the uncorrected angles), by that compliance times each joint's
//! load torque ([`Kinematics::leg_load_torques`]).

use crate::joints::{Joint, JointArray};
use crate::kinematics::{Kinematics, Side};
use crate::motor::model::{advance, MotorParams, MotorState};
use nalgebra::{Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Settings of the estimator.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZmpEstimatorConfig {
    /// Tilt-correction gains P (x from pitch, y from roll), m/rad (the paper's (30, −30) in mm/rad).
    pub tilt_gain_m_per_rad: [f64; 2],
    /// Use the motor model's predicted angles (true) or the measured ones (false).
    pub use_motor_model: bool,
    /// Gravity, m/s².
    pub gravity_m_s2: f64,
    /// Take the expected torso orientation γ from the estimator's own joint angles (forward
    /// kinematics with the support sole flat), plus the caller's expected orientation, rather
    /// than the caller's alone.
    #[serde(default)]
    pub expected_from_kinematics: bool,
    /// Take the COM acceleration from the second difference of the estimated COM (forward
    /// kinematics, support sole fixed) instead of the IMU's torso acceleration.
    #[serde(default)]
    pub com_accel_from_kinematics: bool,
    /// Take the COM acceleration as the IMU's torso acceleration plus the COM's acceleration
    /// relative to the torso: the second difference of R·c_T, c_T the COM in the torso frame from
    /// the estimator's angles and R the IMU's torso orientation (roll, pitch). It is the
    /// kinematic identity c = p_torso + R·c_T differentiated twice, so a swinging leg's share of
    /// the COM acceleration, which the torso does not feel, is counted.
    #[serde(default)]
    pub com_accel_imu_plus_relative: bool,
    /// Replace the cart-table model by a whole-body one: every link's COM (forward kinematics of
    /// the estimator's angles, turned by the IMU's roll and pitch about the torso) accelerates with
    /// the IMU's torso acceleration plus its own second difference, and the ZMP is where the moment
    /// of gravity and of these inertial forces about the ground has no horizontal part. The IMU's
    /// orientation enters the geometry, so the tilt term is not added; the links' own spin is left
    /// out.
    #[serde(default)]
    pub whole_body: bool,
}

impl Default for ZmpEstimatorConfig {
    fn default() -> Self {
        let e = crate::config::EstimatorConfig::default();
        ZmpEstimatorConfig {
            tilt_gain_m_per_rad: e.tilt_gain_m_per_rad,
            use_motor_model: true,
            gravity_m_s2: 9.81,
            expected_from_kinematics: e.expected_from_kinematics,
            com_accel_from_kinematics: e.com_accel_from_kinematics,
            com_accel_imu_plus_relative: e.com_accel_imu_plus_relative,
            whole_body: e.whole_body,
        }
    }
}

impl ZmpEstimatorConfig {
    /// The estimator a world config asks for (its `[estimator]` section and gravity), using the
    /// motor model.
    pub fn from_world(cfg: &crate::WorldConfig) -> Self {
        let e = &cfg.estimator;
        ZmpEstimatorConfig {
            tilt_gain_m_per_rad: e.tilt_gain_m_per_rad,
            use_motor_model: true,
            gravity_m_s2: cfg.physics.gravity_m_s2,
            expected_from_kinematics: e.expected_from_kinematics,
            com_accel_from_kinematics: e.com_accel_from_kinematics,
            com_accel_imu_plus_relative: e.com_accel_imu_plus_relative,
            whole_body: e.whole_body,
        }
    }
}

/// The control cycle the estimator is updated at (the robot's 100 Hz), s.
const CYCLE_S: f64 = 0.01;

/// Estimates the ZMP in the support foot's ankle frame projected to the ground.
#[derive(Clone, Debug)]
pub struct ZmpEstimator {
    cfg: ZmpEstimatorConfig,
    params: BTreeMap<Joint, MotorParams>,
    states: BTreeMap<Joint, MotorState>,
    pending: BTreeMap<Joint, std::collections::VecDeque<f64>>,
    angles: JointArray,
    /// Last COM estimate (support frame), m.
    pub com: Vector3<f64>,
    /// Last ZMP estimate (support frame), m.
    pub zmp: Vector2<f64>,
    /// The last two COM estimates before the tilt correction (support frame), newest first.
    history: Vec<Vector3<f64>>,
    /// The last two COM offsets from the torso origin, R·c_T (world-aligned axes), newest first.
    relative_history: Vec<Vector3<f64>>,
    /// The whole-body model's last two sets of link COMs from the torso origin (world-aligned
    /// axes), newest first.
    links_history: Vec<Vec<Vector3<f64>>>,
}

impl ZmpEstimator {
    /// Starts from the measured angles `q0` with per-joint motor parameters.
    pub fn new(
        cfg: ZmpEstimatorConfig,
        params: BTreeMap<Joint, MotorParams>,
        q0: &JointArray,
    ) -> Self {
        // the two HipYawPitch joints are one motor: a file that fits one of them (as `motor fit`
        // does) models both, rather than leaving the other to the sensors
        let mut params = params;
        for (a, b) in [
            (Joint::LHipYawPitch, Joint::RHipYawPitch),
            (Joint::RHipYawPitch, Joint::LHipYawPitch),
        ] {
            if let (Some(p), false) = (params.get(&a).cloned(), params.contains_key(&b)) {
                params.insert(b, p);
            }
        }
        let states = params
            .keys()
            .map(|j| (*j, MotorState::at_rest(q0[j.index()])))
            .collect();
        let pending = params
            .iter()
            .map(|(j, p)| {
                let lag = ((p.delay_s - CYCLE_S).max(0.0) / CYCLE_S).round() as usize;
                (*j, std::iter::repeat_n(q0[j.index()], lag).collect())
            })
            .collect();
        ZmpEstimator {
            cfg,
            params,
            states,
            pending,
            angles: *q0,
            com: Vector3::zeros(),
            zmp: Vector2::zeros(),
            history: Vec::new(),
            relative_history: Vec::new(),
            links_history: Vec::new(),
        }
    }

    /// The angles the estimator currently assumes.
    pub fn angles(&self) -> &JointArray {
        &self.angles
    }

    /// One cycle: the commands just sent, the measured angles, the IMU torso (roll, pitch) and
    /// world acceleration. Returns the ZMP in the support frame.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        kin: &Kinematics,
        support: Side,
        command: &JointArray,
        measured: &JointArray,
        torso_roll_pitch: (f64, f64),
        expected_roll_pitch: (f64, f64),
        torso_accel_world: &Vector3<f64>,
    ) -> Vector2<f64> {
        // joints without motor parameters use the measured angles
        self.angles = *measured;
        if self.cfg.use_motor_model {
            for (j, p) in &self.params {
                let q = self.pending.get_mut(j).expect("same keys");
                q.push_back(command[j.index()]);
                let u = q.pop_front().unwrap_or(command[j.index()]);
                let s = self.states.get_mut(j).expect("same keys");
                advance(p, s, u, CYCLE_S, 0.001);
                self.angles[j.index()] = s.y;
            }
        }
        if self.cfg.whole_body {
            return self.whole_body_zmp(kin, support, torso_roll_pitch, torso_accel_world);
        }
        let g = self.cfg.gravity_m_s2;
        // support frame: the support ankle, assumed flat on the ground
        let com_in_support = |q: &JointArray| {
            let ankle = kin.ankle_pose(q, support);
            (ankle, ankle.inverse() * Point3::from(kin.com(q)))
        };
        let (mut ankle, mut c) = com_in_support(&self.angles);
        if self.gives_way() {
            // the support leg's servos give way under the ground reaction, acting at the ZMP of
            // the uncorrected angles
            let k = (c.z + kin_foot_height()) / g;
            let point = Point3::new(
                c.x - k * torso_accel_world.x,
                c.y - k * torso_accel_world.y,
                -kin_foot_height(),
            );
            self.give_way(kin, support, point, torso_accel_world);
            (ankle, c) = com_in_support(&self.angles);
        }
        // the torso orientation the angles imply with the support sole flat (γ), or upright
        let expected = if self.cfg.expected_from_kinematics {
            let (r, p, _) = ankle.inverse().rotation.euler_angles();
            (r + expected_roll_pitch.0, p + expected_roll_pitch.1)
        } else {
            expected_roll_pitch
        };
        let accel = if self.cfg.com_accel_from_kinematics {
            let a = if self.history.len() == 2 {
                (c.coords - 2.0 * self.history[0] + self.history[1]) / (CYCLE_S * CYCLE_S)
            } else {
                Vector3::zeros()
            };
            self.history.insert(0, c.coords);
            self.history.truncate(2);
            a
        } else if self.cfg.com_accel_imu_plus_relative {
            let r =
                nalgebra::Rotation3::from_euler_angles(torso_roll_pitch.0, torso_roll_pitch.1, 0.0)
                    * kin.com(&self.angles);
            let rel = if self.relative_history.len() == 2 {
                (r - 2.0 * self.relative_history[0] + self.relative_history[1])
                    / (CYCLE_S * CYCLE_S)
            } else {
                Vector3::zeros()
            };
            self.relative_history.insert(0, r);
            self.relative_history.truncate(2);
            torso_accel_world + rel
        } else {
            *torso_accel_world
        };
        c.x += self.cfg.tilt_gain_m_per_rad[0] * (expected.1 - torso_roll_pitch.1);
        c.y += self.cfg.tilt_gain_m_per_rad[1] * (expected.0 - torso_roll_pitch.0);
        self.com = c.coords;
        let h = c.z + kin_foot_height();
        let k = h / g;
        self.zmp = Vector2::new(c.x - k * accel.x, c.y - k * accel.y);
        self.zmp
    }
}

impl ZmpEstimator {
    /// The whole-body ZMP (see [`ZmpEstimatorConfig::whole_body`]) from the angles already in
    /// `self.angles`; sets `com` and `zmp` in the support ankle's frame, turned upright (the sole
    /// assumed flat on the ground, its yaw kept).
    fn whole_body_zmp(
        &mut self,
        kin: &Kinematics,
        support: Side,
        torso_roll_pitch: (f64, f64),
        torso_accel_world: &Vector3<f64>,
    ) -> Vector2<f64> {
        let g = self.cfg.gravity_m_s2;
        let dt = CYCLE_S;
        let turn =
            nalgebra::Rotation3::from_euler_angles(torso_roll_pitch.0, torso_roll_pitch.1, 0.0);
        // link COMs, ankle and the sole's yaw, world-aligned axes from the torso origin
        let place = |q: &JointArray| {
            let links = kin.link_coms(q);
            let positions: Vec<Vector3<f64>> = links.iter().map(|(_, c)| turn * c).collect();
            let ankle_in_torso = kin.ankle_pose(q, support);
            let ankle = turn * ankle_in_torso.translation.vector;
            let (_, _, yaw) = (turn * ankle_in_torso.rotation.to_rotation_matrix()).euler_angles();
            (links, positions, ankle, yaw)
        };
        let (links, positions, ankle, yaw) = place(&self.angles);
        // the accelerations come from the angles before any load compliance, so that the sag
        // they are given does not feed back through its own second difference
        let accels: Vec<Vector3<f64>> = positions
            .iter()
            .enumerate()
            .map(|(i, r)| match self.links_history.as_slice() {
                [h1, h2] => torso_accel_world + (r - 2.0 * h1[i] + h2[i]) / (dt * dt),
                _ => *torso_accel_world,
            })
            .collect();
        self.links_history.insert(0, positions.clone());
        self.links_history.truncate(2);
        // COM and ZMP in the ankle's frame: the horizontal axes turned by the sole's yaw
        let solve = |positions: &[Vector3<f64>], ankle: Vector3<f64>, yaw: f64| {
            let ground_z = ankle.z - kin_foot_height();
            let (mut fz, mut mx, mut my, mut mass) = (0.0, 0.0, 0.0, 0.0);
            let mut com = Vector3::zeros();
            for (((m, _), r), a) in links.iter().zip(positions).zip(&accels) {
                let d = r - ankle;
                let f = m * (g + a.z);
                fz += f;
                mx += d.x * f - m * (r.z - ground_z) * a.x;
                my += d.y * f - m * (r.z - ground_z) * a.y;
                com += d * *m;
                mass += m;
            }
            let unyaw = nalgebra::Rotation2::new(-yaw);
            let com = com / mass;
            let c = unyaw * com.xy();
            let zmp = if fz > 0.0 {
                unyaw * Vector2::new(mx / fz, my / fz)
            } else {
                // in free fall the ZMP is undefined: the COM's ground point stands in
                c
            };
            (Vector3::new(c.x, c.y, com.z), zmp)
        };
        let (mut com, mut zmp) = solve(&positions, ankle, yaw);
        if self.gives_way() {
            // the support leg gives way under the ground reaction at this ZMP
            let point = Point3::new(zmp.x, zmp.y, -kin_foot_height());
            self.give_way(kin, support, point, torso_accel_world);
            let (_, positions, ankle, yaw) = place(&self.angles);
            (com, zmp) = solve(&positions, ankle, yaw);
        }
        self.com = com;
        self.zmp = zmp;
        self.zmp
    }

    /// Whether the motor model's support leg gives way under load (a joint with a compliance).
    fn gives_way(&self) -> bool {
        self.cfg.use_motor_model && self.params.values().any(|p| p.compliance_rad_per_nm != 0.0)
    }

    /// Lets the support leg's motor-model angles give way under the ground reaction: the whole
    /// weight plus the measured acceleration, acting at `point` (support ankle frame), by each
    /// joint's compliance times its load torque.
    fn give_way(
        &mut self,
        kin: &Kinematics,
        support: Side,
        point: Point3<f64>,
        torso_accel_world: &Vector3<f64>,
    ) {
        let g = self.cfg.gravity_m_s2;
        let ankle = kin.ankle_pose(&self.angles, support);
        let m = kin.mass();
        let force = ankle.rotation
            * Vector3::new(
                m * torso_accel_world.x,
                m * torso_accel_world.y,
                m * (g + torso_accel_world.z),
            );
        let gravity = ankle.rotation * Vector3::new(0.0, 0.0, -g);
        let tau = kin.leg_load_torques(&self.angles, support, &(ankle * point), &force, &gravity);
        for (j, t) in support.joints().iter().zip(tau) {
            if let Some(mp) = self.params.get(j) {
                let (lo, hi) = kin.limits(*j);
                let a = &mut self.angles[j.index()];
                *a = (*a + mp.compliance_rad_per_nm * t).clamp(lo, hi);
            }
        }
    }
}

/// The whole-body ZMP of the simulated robot from two snapshots of every link's momentum
/// (`World::link_momenta`) `dt` apart: the point on the plane at height `ground_z` where the
/// moment of gravity and of the links' inertial forces and angular-momentum change has no
/// horizontal part (world frame, m). The exact counterpart of the cart-table estimate, to check
/// it and the contact ZMP against.
pub fn momentum_zmp(
    before: &[crate::world::LinkMomentum],
    after: &[crate::world::LinkMomentum],
    dt: f64,
    gravity: f64,
    ground_z: f64,
) -> Vector2<f64> {
    let (mut fz, mut mx, mut my) = (0.0, 0.0, 0.0);
    for (a, b) in after.iter().zip(before) {
        let f = a.mass_kg * ((a.velocity - b.velocity) / dt + Vector3::new(0.0, 0.0, gravity));
        let l_dot = (a.angular_momentum - b.angular_momentum) / dt;
        fz += f.z;
        mx += a.com.x * f.z - (a.com.z - ground_z) * f.x - l_dot.y;
        my += a.com.y * f.z - (a.com.z - ground_z) * f.y + l_dot.x;
    }
    Vector2::new(mx / fz, my / fz)
}

/// Height of the ankle axes above the sole, m (the COM height above the ground is c_z + this).
pub fn kin_foot_height() -> f64 {
    0.04519
}

/// Centre of pressure of contact points with normal forces (world frame), or None without contact.
pub fn centre_of_pressure(contacts: &[(Vector3<f64>, f64)]) -> Option<Vector3<f64>> {
    let total: f64 = contacts.iter().map(|c| c.1).sum();
    if total <= 1e-9 {
        return None;
    }
    Some(contacts.iter().map(|(p, f)| p * *f).sum::<Vector3<f64>>() / total)
}

/// Signed distance of a point outside an axis-aligned rectangle [x0, x1] × [y0, y1]
/// (0 inside), m.
pub fn distance_outside(p: &Vector2<f64>, x: (f64, f64), y: (f64, f64)) -> f64 {
    let dx = (x.0 - p.x).max(0.0).max(p.x - x.1);
    let dy = (y.0 - p.y).max(0.0).max(p.y - y.1);
    (dx * dx + dy * dy).sqrt()
}

/// Convex hull of points in the plane (Andrew's monotone chain), counter-clockwise, without
/// collinear points.
pub fn convex_hull(points: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let mut p: Vec<Vector2<f64>> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    hull
}

/// Distance of a point outside a convex polygon given counter-clockwise (0 inside or on the
/// boundary), m.
pub fn distance_outside_polygon(p: &Vector2<f64>, hull: &[Vector2<f64>]) -> f64 {
    let n = hull.len();
    if n == 0 {
        return f64::INFINITY;
    }
    if n == 1 {
        return (p - hull[0]).norm();
    }
    let mut inside = n >= 3;
    let mut best = f64::INFINITY;
    for i in 0..n {
        let (a, b) = (hull[i], hull[(i + 1) % n]);
        let e = b - a;
        let cross = e.x * (p.y - a.y) - e.y * (p.x - a.x);
        if cross < 0.0 {
            inside = false;
        }
        let t = ((p - a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
        best = best.min((p - (a + e * t)).norm());
    }
    if inside {
        0.0
    } else {
        best
    }
}

/// Distance of a point inside a convex polygon (counter-clockwise) to its nearest edge, m; 0 on
/// or outside the boundary.
pub fn margin_inside_polygon(p: &Vector2<f64>, hull: &[Vector2<f64>]) -> f64 {
    if hull.len() < 3 || distance_outside_polygon(p, hull) > 0.0 {
        return 0.0;
    }
    let n = hull.len();
    (0..n)
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % n]);
            let e = b - a;
            (e.x * (p.y - a.y) - e.y * (p.x - a.x)) / e.norm()
        })
        .fold(f64::INFINITY, f64::min)
        .max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WorldConfig;
    use crate::motor::model::MotorParams;
    use crate::robot::RobotDescription;

    fn kin() -> Kinematics {
        let cfg = WorldConfig::embedded();
        let (text, file) = cfg.urdf_text().unwrap();
        Kinematics::new(&RobotDescription::parse(&text, &file, &cfg).unwrap()).unwrap()
    }

    fn pose() -> JointArray {
        let mut q = [0.0; crate::NUM_JOINTS];
        for side in ["L", "R"] {
            for (j, v) in [
                ("HipPitch", -0.4),
                ("KneePitch", 0.8),
                ("AnklePitch", -0.35),
            ] {
                q[Joint::from_name(&format!("{side}{j}")).unwrap().index()] = v;
            }
        }
        q
    }

    fn run(
        cfg: ZmpEstimatorConfig,
        params: BTreeMap<Joint, MotorParams>,
        rp: (f64, f64),
    ) -> ZmpEstimator {
        let (k, q) = (kin(), pose());
        let mut e = ZmpEstimator::new(cfg, params, &q);
        for _ in 0..3 {
            e.update(&k, Side::Left, &q, &q, rp, (0.0, 0.0), &Vector3::zeros());
        }
        e
    }

    /// The torso's (roll, pitch) over the flat left sole in the test pose: what an IMU reports
    /// when the robot stands in it.
    fn lean() -> (f64, f64) {
        let (r, p, _) = kin()
            .ankle_pose(&pose(), Side::Left)
            .inverse()
            .rotation
            .euler_angles();
        (r, p)
    }

    /// A still torso (no IMU acceleration, upright) over the left foot while the right hip pitch
    /// accelerates forward (NAO: more negative) at a constant 50 rad/s² for four cycles, with
    /// the measured angles and no tilt term.
    fn swing(cfg: ZmpEstimatorConfig) -> ZmpEstimator {
        let (k, q0) = (kin(), pose());
        let hip = Joint::RHipPitch.index();
        let mut e = ZmpEstimator::new(
            ZmpEstimatorConfig {
                use_motor_model: false,
                tilt_gain_m_per_rad: [0.0, 0.0],
                ..cfg
            },
            BTreeMap::new(),
            &q0,
        );
        for i in 0..4 {
            let t = 0.01 * i as f64;
            let mut q = q0;
            q[hip] -= 0.5 * 50.0 * t * t;
            e.update(
                &k,
                Side::Left,
                &q,
                &q,
                (0.0, 0.0),
                (0.0, 0.0),
                &Vector3::zeros(),
            );
        }
        e
    }

    #[test]
    fn with_the_expected_orientation_from_kinematics_a_tilt_the_angles_explain_moves_nothing() {
        // the pose leans the torso forward over the flat sole (ankle −0.35 ≠ −0.4): an IMU that
        // reports that lean is what the angles predict, so the tilt term must vanish
        let (r, p) = lean();
        assert!(p.abs() > 0.03, "the pose should lean: pitch {p}");
        let measured = |fk: bool, gain: f64| ZmpEstimatorConfig {
            use_motor_model: false,
            expected_from_kinematics: fk,
            tilt_gain_m_per_rad: [gain, -gain],
            ..Default::default()
        };
        let none = run(measured(false, 0.0), BTreeMap::new(), (r, p));
        let fk = run(measured(true, 0.03), BTreeMap::new(), (r, p));
        let upright = run(measured(false, 0.03), BTreeMap::new(), (r, p));
        assert!(
            (fk.com - none.com).norm() < 1e-12,
            "{:?} vs {:?}",
            fk.com,
            none.com
        );
        // against an upright expectation the same reading shifts the COM by P·pitch
        assert!(((upright.com.x - none.com.x) + 0.03 * p).abs() < 1e-12);
    }

    #[test]
    fn the_compliant_motor_model_sags_the_support_knee_under_the_weight() {
        let motors = |c: f64| {
            Joint::LEGS
                .iter()
                .map(|j| {
                    (
                        *j,
                        MotorParams {
                            compliance_rad_per_nm: c,
                            ..MotorParams::bhuman_leg(10.0)
                        },
                    )
                })
                .collect::<BTreeMap<_, _>>()
        };
        let cfg = ZmpEstimatorConfig::default();
        let stiff = run(cfg.clone(), motors(0.0), (0.0, 0.0));
        let soft = run(cfg, motors(1.0 / 80.0), (0.0, 0.0));
        let knee = Joint::LKneePitch.index();
        // the plain model holds the command; the compliant one gives way: the bent support knee
        // bends further under the body weight (≈ 2 N·m / 80 N·m/rad ≈ 1.5°), the COM goes down
        assert!((stiff.angles()[knee] - 0.8).abs() < 1e-9);
        let sag = soft.angles()[knee] - 0.8;
        assert!(sag > 0.005 && sag < 0.08, "knee sag {sag} rad");
        assert!(soft.com.z < stiff.com.z);
        // the kick leg carries no ground reaction: untouched
        let rk = Joint::RKneePitch.index();
        assert!((soft.angles()[rk] - stiff.angles()[rk]).abs() < 1e-12);
    }

    #[test]
    fn the_kinematic_com_acceleration_of_a_still_robot_is_zero() {
        let e = run(
            ZmpEstimatorConfig {
                com_accel_from_kinematics: true,
                tilt_gain_m_per_rad: [0.0, 0.0],
                ..Default::default()
            },
            BTreeMap::new(),
            (0.0, 0.0),
        );
        assert!(
            (e.zmp - e.com.xy()).norm() < 1e-9,
            "{:?} vs {:?}",
            e.zmp,
            e.com
        );
    }

    #[test]
    fn a_kick_leg_swung_forward_faster_and_faster_moves_the_imu_plus_relative_zmp_back() {
        // the COM accelerates forward relative to the torso, so the ZMP lies behind the COM; the
        // IMU-only estimate cannot see it
        let estimate = |plus_relative: bool| {
            swing(ZmpEstimatorConfig {
                com_accel_imu_plus_relative: plus_relative,
                ..Default::default()
            })
        };
        let imu = estimate(false);
        assert!((imu.zmp - imu.com.xy()).norm() < 1e-12);
        let both = estimate(true);
        let shift = both.zmp.x - both.com.x;
        // the leg (≈ 1 kg of 5.3 kg, its COM ≈ 0.1 m below the hip) at 50 rad/s²: a COM
        // acceleration of ≈ 1 m/s², ≈ 2–3 cm of ZMP shift at a 0.25 m COM height; the bounds
        // allow a factor of 4 either way for the leg's real mass distribution
        assert!(shift < -0.006 && shift > -0.1, "ZMP − COM = {shift} m");
    }

    #[test]
    fn whole_body_zmp_of_a_still_robot_lies_under_the_com_of_the_cart_table_model() {
        // an IMU that reports the lean the angles imply over the flat sole: the whole-body
        // geometry is the cart-table's, and with nothing accelerating the ZMP is under the COM
        let (r, p) = lean();
        let cfg = |whole_body: bool| ZmpEstimatorConfig {
            use_motor_model: false,
            tilt_gain_m_per_rad: [0.0, 0.0],
            whole_body,
            ..Default::default()
        };
        let cart = run(cfg(false), BTreeMap::new(), (r, p));
        let whole = run(cfg(true), BTreeMap::new(), (r, p));
        assert!(
            (whole.com - cart.com).norm() < 1e-9,
            "{:?} vs {:?}",
            whole.com,
            cart.com
        );
        assert!(
            (whole.zmp - cart.com.xy()).norm() < 1e-9,
            "{:?} vs {:?}",
            whole.zmp,
            cart.com
        );
    }

    #[test]
    fn a_swinging_leg_below_the_com_moves_the_whole_body_zmp_less_than_the_cart_table_says() {
        // the swing leg's inertial force acts on its own, lower lever arm, not on the COM height
        // the cart-table model gives every mass: same sign, smaller shift
        let estimate = |whole_body: bool| {
            let e = swing(ZmpEstimatorConfig {
                com_accel_imu_plus_relative: !whole_body,
                whole_body,
                ..Default::default()
            });
            e.zmp.x - e.com.x
        };
        let (cart, whole) = (estimate(false), estimate(true));
        assert!(cart < -0.006, "cart-table shift {cart} m");
        assert!(
            whole < 0.0 && whole > cart,
            "whole-body shift {whole} m, cart-table {cart} m"
        );
    }

    #[test]
    fn cop_is_the_force_weighted_mean() {
        let c = centre_of_pressure(&[
            (Vector3::new(0.0, 0.0, 0.0), 1.0),
            (Vector3::new(1.0, 0.0, 0.0), 3.0),
        ])
        .unwrap();
        assert!((c.x - 0.75).abs() < 1e-12);
        assert!(centre_of_pressure(&[]).is_none());
    }

    #[test]
    fn distance_outside_is_zero_inside_and_euclidean_outside() {
        assert_eq!(
            distance_outside(&Vector2::new(0.0, 0.0), (-1.0, 1.0), (-1.0, 1.0)),
            0.0
        );
        assert!(
            (distance_outside(&Vector2::new(4.0, 5.0), (-1.0, 1.0), (-1.0, 1.0)) - 5.0).abs()
                < 1e-12
        );
    }

    #[test]
    fn hull_of_two_offset_squares_spans_both_and_distance_matches_geometry() {
        let sq = |cx: f64, cy: f64| {
            [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .map(|(x, y)| Vector2::new(cx + x, cy + y))
        };
        let mut pts = sq(0.0, 0.0).to_vec();
        pts.extend(sq(3.0, 3.0));
        pts.push(Vector2::new(0.5, 0.5)); // interior point drops out
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 6);
        // the gap between the squares' corners is inside the hull, not inside either square
        assert_eq!(distance_outside_polygon(&Vector2::new(1.5, 1.5), &h), 0.0);
        // beyond the hull's diagonal edge from (1,-1) to (4,2): distance to that line
        let p = Vector2::new(3.0, 0.0);
        let expected = ((p - Vector2::new(1.0f64, -1.0))
            .perp(&Vector2::new(3.0f64, 3.0))
            .abs())
            / (18.0f64).sqrt();
        assert!((distance_outside_polygon(&p, &h) - expected).abs() < 1e-12);
        assert!((distance_outside_polygon(&Vector2::new(-3.0, 0.0), &h) - 2.0).abs() < 1e-12);
        // margin: the centre of the first square is 1 from its left and bottom edges
        assert!((margin_inside_polygon(&Vector2::new(0.0, 0.0), &h) - 1.0).abs() < 1e-12);
        assert_eq!(margin_inside_polygon(&p, &h), 0.0);
    }
}
