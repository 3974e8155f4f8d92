//! The robot's own model, parsed from the same URDF file the simulator
//! loads: the kinematic tree, the arm chain (base -> `tcp`), forward
//! kinematics, inverse kinematics for a 6-DOF hand pose on a 5-DOF arm,
//! joint limits, and the gripper's geometry (max opening, pad size, palm
//! clearance). Used by both the simulator and planning: one description.
//!
//! Frames: poses returned by FK are `base_from_<link>` (the base frame is
//! the root link's frame: on the floor, x forward, z up), metres, radians.

pub mod ik;
pub mod interface;
pub mod log;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use ik::{IkOptions, IkResult, IkStatus};
pub use rapier3d_urdf::urdf_rs;

use crate::math::{iso_from_xyz_rpy, Iso3, Vec3};

/// Errors that make a URDF unusable as a graspbed robot.
#[derive(Debug, thiserror::Error)]
#[error("robot {path}: {reason}")]
pub struct RobotError {
    /// The URDF file.
    pub path: PathBuf,
    /// What is wrong with it.
    pub reason: String,
}

/// Names of the links and joints graspbed needs in a robot description.
/// The defaults match `assets/robots/yamabico_katana.urdf`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotNames {
    /// Tool centre point link (midway between the pad faces).
    pub tcp_link: String,
    /// Wrist camera optical frame link.
    pub camera_link: String,
    /// Laser range finder scan frame link.
    pub laser_link: String,
    /// The palm link (the gripper body the fingers slide on).
    pub palm_link: String,
    /// The two finger joints (prismatic): left (+y of tcp), right.
    pub finger_joints: [String; 2],
    /// The two pad joints (prismatic, compliant pads): left, right.
    pub pad_joints: [String; 2],
    /// The two pad links (their first collision box gives the pad size).
    pub pad_links: [String; 2],
}

impl Default for RobotNames {
    fn default() -> Self {
        Self {
            tcp_link: "tcp".into(),
            camera_link: "wrist_camera".into(),
            laser_link: "laser".into(),
            palm_link: "palm".into(),
            finger_joints: ["finger_left_joint".into(), "finger_right_joint".into()],
            pad_joints: ["pad_left_joint".into(), "pad_right_joint".into()],
            pad_links: ["pad_left".into(), "pad_right".into()],
        }
    }
}

/// One joint on a kinematic path.
#[derive(Clone, Debug)]
pub struct PathJoint {
    /// URDF joint name.
    pub name: String,
    /// The link this joint moves.
    pub child: String,
    /// `parent_from_joint` at zero joint position.
    pub origin: Iso3,
    /// Unit axis in the joint frame (for moving joints).
    pub axis: Vec3,
    /// Index into the arm's joint vector, if this is an arm joint.
    pub arm_index: Option<usize>,
    /// True for prismatic joints (translation along `axis`).
    pub prismatic: bool,
}

/// Limits of one arm joint, radians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower bound, rad.
    pub lower: f64,
    /// Upper bound, rad.
    pub upper: f64,
    /// Speed limit, rad/s.
    pub velocity: f64,
    /// Torque limit, N m (URDF `limit effort`; infinite where the URDF
    /// gives none or 0). The simulator caps the joint's servo at it.
    pub effort: f64,
}

/// The gripper's geometry as planning sees it (tcp frame, metres).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct GripperGeometry {
    /// Largest face-to-face opening, m.
    pub max_opening_m: f64,
    /// Pad extent along the tcp x axis (across the finger), m.
    pub pad_width_m: f64,
    /// Pad extent along the tcp z axis (along the approach), m.
    pub pad_length_m: f64,
    /// Pad compliance travel, m.
    pub pad_travel_m: f64,
    /// Pad thickness along the closing axis (foam and backing), m.
    pub pad_thickness_m: f64,
    /// Distance from the tcp back to the palm's face (along -z), m.
    pub palm_clearance_m: f64,
    /// How far finger bodies reach beyond the tcp along +z, m.
    pub finger_tip_m: f64,
}

/// The robot's kinematic model.
#[derive(Clone, Debug)]
pub struct RobotModel {
    /// The URDF file it came from.
    pub path: PathBuf,
    /// The parsed URDF (the simulator builds its bodies from this).
    pub urdf: urdf_rs::Robot,
    /// The names used to find links and joints.
    pub names: RobotNames,
    /// Root (base) link name.
    pub root_link: String,
    /// Arm joint names, base to tip.
    pub arm_joints: Vec<String>,
    /// Arm joint limits, same order.
    pub limits: Vec<JointLimits>,
    /// The path of joints from the root to the tcp.
    pub tcp_path: Vec<PathJoint>,
    /// Gripper geometry.
    pub gripper: GripperGeometry,
    /// Base footprint half extents (x, y) from the root link's collision box, m.
    pub base_half_extents: [f64; 2],
    /// `base_from_laser` (fixed).
    pub base_from_laser: Iso3,
    paths: BTreeMap<String, Vec<PathJoint>>,
}

fn urdf_origin(p: &urdf_rs::Pose) -> Iso3 {
    iso_from_xyz_rpy(p.xyz.0, p.rpy.0)
}

fn joint_transform(j: &PathJoint, q: f64) -> Iso3 {
    if j.prismatic {
        j.origin * Iso3::translation(j.axis.x * q, j.axis.y * q, j.axis.z * q)
    } else {
        j.origin * Iso3::rotation(j.axis * q)
    }
}

impl RobotModel {
    /// Loads and checks a URDF file.
    pub fn load(path: &Path, names: &RobotNames) -> Result<RobotModel, RobotError> {
        let err = |reason: String| RobotError {
            path: path.to_path_buf(),
            reason,
        };
        if !path.is_file() {
            return Err(err("file not found".into()));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let urdf =
            urdf_rs::read_from_string(&text).map_err(|e| err(format!("not valid URDF: {e}")))?;
        Self::from_urdf(path, urdf, names)
    }

    /// Builds the model from a parsed URDF.
    pub fn from_urdf(
        path: &Path,
        urdf: urdf_rs::Robot,
        names: &RobotNames,
    ) -> Result<RobotModel, RobotError> {
        let err = |reason: String| RobotError {
            path: path.to_path_buf(),
            reason,
        };
        let child_of: BTreeMap<&str, &urdf_rs::Joint> = urdf
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();
        let roots: Vec<&str> = urdf
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !child_of.contains_key(n))
            .collect();
        if roots.len() != 1 {
            return Err(err(format!(
                "expected exactly one root link, found {}: {:?}",
                roots.len(),
                roots
            )));
        }
        let root = roots[0].to_string();
        let raw_path = |link: &str| -> Result<Vec<&urdf_rs::Joint>, RobotError> {
            if !urdf.links.iter().any(|l| l.name == link) {
                return Err(err(format!("has no link named '{link}'")));
            }
            let mut out = Vec::new();
            let mut cur = link;
            while let Some(j) = child_of.get(cur) {
                out.push(*j);
                cur = j.parent.link.as_str();
                if out.len() > urdf.joints.len() {
                    return Err(err("the joint graph has a cycle".into()));
                }
            }
            out.reverse();
            Ok(out)
        };
        let tcp_raw = raw_path(&names.tcp_link)?;
        let (arm_joints, limits) = arm_chain(&tcp_raw, &err)?;
        if arm_joints.len() < 3 {
            return Err(err(format!(
                "the chain from '{root}' to '{}' has {} moving joints; an arm needs at least 3",
                names.tcp_link,
                arm_joints.len()
            )));
        }
        let to_path = |raw: &[&urdf_rs::Joint]| -> Vec<PathJoint> {
            raw.iter()
                .map(|j| {
                    let axis = Vec3::from(j.axis.xyz.0);
                    let axis = axis.try_normalize(1e-12).unwrap_or_else(Vec3::x);
                    PathJoint {
                        name: j.name.clone(),
                        child: j.child.link.clone(),
                        origin: urdf_origin(&j.origin),
                        axis: if matches!(j.joint_type, urdf_rs::JointType::Fixed) {
                            Vec3::zeros()
                        } else {
                            axis
                        },
                        arm_index: arm_joints.iter().position(|n| *n == j.name),
                        prismatic: matches!(j.joint_type, urdf_rs::JointType::Prismatic),
                    }
                })
                .collect()
        };
        let mut paths = BTreeMap::new();
        for l in &urdf.links {
            paths.insert(l.name.clone(), to_path(&raw_path(&l.name)?));
        }
        let tcp_path = paths[&names.tcp_link].clone();
        for link in [&names.camera_link, &names.laser_link, &names.palm_link] {
            raw_path(link)?;
        }
        let (max_open, pad_travel, pad_box) = gripper_joints(&urdf, names, &err)?;
        let base_box = base_half_extents(&urdf, &root);
        let mut model = RobotModel {
            path: path.to_path_buf(),
            names: names.clone(),
            root_link: root,
            limits,
            tcp_path,
            gripper: GripperGeometry {
                max_opening_m: max_open,
                pad_width_m: pad_box[0],
                pad_length_m: pad_box[2],
                pad_travel_m: pad_travel,
                pad_thickness_m: pad_box[1],
                palm_clearance_m: 0.0,
                finger_tip_m: pad_box[2] / 2.0,
            },
            base_half_extents: base_box,
            base_from_laser: Iso3::identity(),
            paths,
            arm_joints,
            urdf,
        };
        let zero = vec![0.0; model.arm_joints.len()];
        model.base_from_laser = model.fk_link(&zero, &names.laser_link).unwrap_or_default();
        let clearance = palm_clearance(&model).ok_or_else(|| {
            err(format!(
                "palm link '{}' needs a box collision behind the tcp",
                names.palm_link
            ))
        })?;
        model.gripper.palm_clearance_m = clearance;
        model.gripper.finger_tip_m = finger_reach(&model, model.gripper.pad_length_m);
        if model.gripper.max_opening_m < 0.01 {
            return Err(err(format!(
                "gripper opens only {:.1} mm",
                model.gripper.max_opening_m * 1e3
            )));
        }
        Ok(model)
    }

    /// Number of arm joints.
    pub fn dof(&self) -> usize {
        self.arm_joints.len()
    }

    /// `base_from_tcp` for arm joint positions `q` (rad).
    pub fn fk(&self, q: &[f64]) -> Iso3 {
        let mut t = Iso3::identity();
        for j in &self.tcp_path {
            let qi = j.arm_index.map(|i| q[i]).unwrap_or(0.0);
            t *= joint_transform(j, qi);
        }
        t
    }

    /// `base_from_<link>` for arm joint positions `q`; joints that are not
    /// arm joints (fingers, pads) are taken at 0.
    pub fn fk_link(&self, q: &[f64], link: &str) -> Option<Iso3> {
        let path = self.paths.get(link)?;
        let mut t = Iso3::identity();
        for j in path {
            let qi = j.arm_index.map(|i| q[i]).unwrap_or(0.0);
            t *= joint_transform(j, qi);
        }
        Some(t)
    }

    /// `base_from_tcp` and the 6 x n geometric Jacobian (rows: linear
    /// velocity of the tcp, angular velocity; base frame).
    pub fn fk_jacobian(&self, q: &[f64]) -> (Iso3, nalgebra::DMatrix<f64>) {
        let n = self.dof();
        let mut axes = Vec::with_capacity(n);
        let mut t = Iso3::identity();
        for j in &self.tcp_path {
            let qi = j.arm_index.map(|i| q[i]).unwrap_or(0.0);
            let frame = t * j.origin;
            if let Some(i) = j.arm_index {
                axes.push((i, frame.rotation * j.axis, frame.translation.vector));
            }
            t *= joint_transform(j, qi);
        }
        let p = t.translation.vector;
        let mut jac = nalgebra::DMatrix::zeros(6, n);
        for (i, a, o) in axes {
            let lin = a.cross(&(p - o));
            for k in 0..3 {
                jac[(k, i)] = lin[k];
                jac[(k + 3, i)] = a[k];
            }
        }
        (t, jac)
    }

    /// Clamps joint positions into their limits.
    pub fn clamp(&self, q: &mut [f64]) {
        for (qi, l) in q.iter_mut().zip(&self.limits) {
            *qi = qi.clamp(l.lower, l.upper);
        }
    }

    /// True if every joint lies within its limits (with `tol` rad slack).
    pub fn within_limits(&self, q: &[f64], tol: f64) -> bool {
        q.iter()
            .zip(&self.limits)
            .all(|(qi, l)| *qi >= l.lower - tol && *qi <= l.upper + tol)
    }

    /// A folded "home" configuration: the middle of each joint's range,
    /// with the shoulder upright and the elbow and wrist folded forwards so
    /// the hand points down in front of the base.
    pub fn home(&self) -> Vec<f64> {
        let mut q: Vec<f64> = self
            .limits
            .iter()
            .map(|l| 0.0f64.clamp(l.lower, l.upper))
            .collect();
        if q.len() == 5 {
            q[2] = 1.2f64.clamp(self.limits[2].lower, self.limits[2].upper);
            q[3] = 1.0f64.clamp(self.limits[3].lower, self.limits[3].upper);
        }
        q
    }

    /// Distance from the first pitch joint to the tcp with the arm
    /// straight: an upper bound on the reach, m.
    pub fn max_reach_m(&self) -> f64 {
        let zero = vec![0.0; self.dof()];
        let tcp = self.fk(&zero).translation.vector;
        // The first joint whose origin is displaced from the base mount.
        let mut t = Iso3::identity();
        let mut shoulder = None;
        for j in &self.tcp_path {
            t *= j.origin;
            if j.arm_index == Some(1) {
                shoulder = Some(t.translation.vector);
            }
        }
        (tcp - shoulder.unwrap_or_default()).norm()
    }

    /// True if `link` is `ancestor` or lies below it in the kinematic tree.
    pub fn link_descends_from(&self, link: &str, ancestor: &str) -> bool {
        link == ancestor
            || self
                .paths
                .get(link)
                .is_some_and(|p| p.iter().any(|j| j.child == ancestor))
    }

    /// For an arm whose tool approach axis (tcp z) always lies in the plane
    /// through its first joint's axis and the tcp (a yaw joint followed by
    /// joints that only move in that plane, and a roll about the
    /// approach: the bundled Katana-like arm): a point on that axis and
    /// its unit direction, base frame. None for any other arm. Checked on
    /// the home pose and 32 deterministic poses within the limits (1e-6).
    /// Such an arm cannot reach a hand orientation whose approach leaves
    /// that plane, whatever the IK does.
    pub fn planar_arm(&self) -> Option<(Vec3, Vec3)> {
        use rand::{Rng, SeedableRng};
        let first = self.tcp_path.iter().position(|j| j.arm_index == Some(0))?;
        if self.tcp_path[first].prismatic || self.dof() < 2 {
            return None;
        }
        let mut t = Iso3::identity();
        for j in &self.tcp_path[..=first] {
            t *= j.origin;
        }
        let origin = t.translation.vector;
        let axis = (t.rotation * self.tcp_path[first].axis).try_normalize(1e-9)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x9a1a_7a11);
        let mut checked = 0;
        for k in 0..33 {
            let q: Vec<f64> = if k == 0 {
                self.home()
            } else {
                self.limits
                    .iter()
                    .map(|l| {
                        let (lo, hi) = (l.lower.max(-3.0), l.upper.min(3.0));
                        if hi > lo {
                            rng.random_range(lo..hi)
                        } else {
                            lo
                        }
                    })
                    .collect()
            };
            let tcp = self.fk(&q);
            let n = axis.cross(&(tcp.translation.vector - origin));
            if n.norm() < 0.05 {
                continue;
            }
            if (tcp.rotation * Vec3::z()).dot(&n.normalize()).abs() > 1e-6 {
                return None;
            }
            checked += 1;
        }
        (checked >= 8).then_some((origin, axis))
    }

    /// Position of the shoulder (second arm joint) in the base frame at q = 0.
    pub fn shoulder_in_base(&self) -> Vec3 {
        let mut t = Iso3::identity();
        for j in &self.tcp_path {
            t *= j.origin;
            if j.arm_index == Some(1) {
                return t.translation.vector;
            }
        }
        t.translation.vector
    }
}

/// The moving joints of the arm chain `tcp_raw` (root to tcp), with their
/// limits: revolute and continuous joints (continuous ones get
/// [-pi, pi]); fixed joints are skipped, any other type is an error.
fn arm_chain(
    tcp_raw: &[&urdf_rs::Joint],
    err: &dyn Fn(String) -> RobotError,
) -> Result<(Vec<String>, Vec<JointLimits>), RobotError> {
    let mut arm_joints = Vec::new();
    let mut limits = Vec::new();
    for j in tcp_raw {
        match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                let (lo, hi) = if matches!(j.joint_type, urdf_rs::JointType::Continuous) {
                    (-std::f64::consts::PI, std::f64::consts::PI)
                } else {
                    (j.limit.lower, j.limit.upper)
                };
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(err(format!(
                        "joint '{}' has impossible limits [{lo}, {hi}]",
                        j.name
                    )));
                }
                let vel = if j.limit.velocity > 0.0 { j.limit.velocity } else { 1.0 };
                if j.limit.effort.is_nan() || j.limit.effort < 0.0 {
                    return Err(err(format!(
                        "joint '{}' has an impossible effort limit {} N m (it must be >= 0; 0 means none)",
                        j.name, j.limit.effort
                    )));
                }
                let effort = if j.limit.effort > 0.0 {
                    j.limit.effort
                } else {
                    f64::INFINITY
                };
                arm_joints.push(j.name.clone());
                limits.push(JointLimits {
                    lower: lo,
                    upper: hi,
                    velocity: vel,
                    effort,
                });
            }
            urdf_rs::JointType::Fixed => {}
            ref t => {
                return Err(err(format!(
                    "joint '{}' on the arm chain is {t:?}; only revolute, continuous and fixed joints are supported there",
                    j.name
                )))
            }
        }
    }
    Ok((arm_joints, limits))
}

/// Half extents (x, y, m) of the root link's first box or cylinder
/// collision, the base footprint; 0.2 m x 0.2 m when it has none.
fn base_half_extents(urdf: &urdf_rs::Robot, root: &str) -> [f64; 2] {
    urdf.links
        .iter()
        .find(|l| l.name == root)
        .and_then(|l| {
            l.collision.iter().find_map(|c| match &c.geometry {
                urdf_rs::Geometry::Box { size } => Some([size.0[0] / 2.0, size.0[1] / 2.0]),
                urdf_rs::Geometry::Cylinder { radius, .. } => Some([*radius, *radius]),
                _ => None,
            })
        })
        .unwrap_or([0.2, 0.2])
}

/// The gripper's joints and pad in `urdf`: the opening (the fingers'
/// upper limits together, m), the pads' travel (m) and the pad's box
/// (x, y, z extents, m). Errors name the joint or link.
fn gripper_joints(
    urdf: &urdf_rs::Robot,
    names: &RobotNames,
    err: &dyn Fn(String) -> RobotError,
) -> Result<(f64, f64, [f64; 3]), RobotError> {
    let joint = |n: &str| -> Result<&urdf_rs::Joint, RobotError> {
        urdf.joints
            .iter()
            .find(|j| j.name == n)
            .ok_or_else(|| err(format!("has no joint named '{n}'")))
    };
    let mut max_open = 0.0;
    for n in &names.finger_joints {
        let j = joint(n)?;
        if !matches!(j.joint_type, urdf_rs::JointType::Prismatic) {
            return Err(err(format!("finger joint '{n}' must be prismatic")));
        }
        if j.limit.upper.partial_cmp(&j.limit.lower) != Some(std::cmp::Ordering::Greater) {
            return Err(err(format!("finger joint '{n}' has an empty range")));
        }
        max_open += j.limit.upper;
    }
    let mut pad_travel = f64::MAX;
    for n in &names.pad_joints {
        let j = joint(n)?;
        if !matches!(j.joint_type, urdf_rs::JointType::Prismatic) {
            return Err(err(format!("pad joint '{n}' must be prismatic")));
        }
        pad_travel = pad_travel.min(j.limit.upper - j.limit.lower);
    }
    let pad_link = urdf
        .links
        .iter()
        .find(|l| l.name == names.pad_links[0])
        .ok_or_else(|| err(format!("has no link named '{}'", names.pad_links[0])))?;
    let pad_box = pad_link
        .collision
        .iter()
        .find_map(|c| match &c.geometry {
            urdf_rs::Geometry::Box { size } => Some(size.0),
            _ => None,
        })
        .ok_or_else(|| {
            err(format!(
                "pad link '{}' needs a box collision",
                pad_link.name
            ))
        })?;
    Ok((max_open, pad_travel, pad_box))
}

/// The corners of link `link`'s box collisions in the tcp frame at zero
/// joints (fingers and pads at 0), m; empty without such boxes.
fn box_corners_in_tcp(model: &RobotModel, link: &str) -> Vec<crate::math::Point3> {
    let zero = vec![0.0; model.arm_joints.len()];
    let tcp = model.fk(&zero);
    let Some(world_from_link) = model.fk_link(&zero, link) else {
        return Vec::new();
    };
    let tcp_from_link = tcp.inverse() * world_from_link;
    let mut corners = Vec::new();
    for l in model.urdf.links.iter().filter(|l| l.name == link) {
        for c in &l.collision {
            if let urdf_rs::Geometry::Box { size } = &c.geometry {
                let o = urdf_origin(&c.origin);
                for corner in 0..8 {
                    let s = |k: usize| if corner & (1 << k) != 0 { 0.5 } else { -0.5 };
                    let p = crate::math::Point3::new(
                        s(0) * size.0[0],
                        s(1) * size.0[1],
                        s(2) * size.0[2],
                    );
                    corners.push(tcp_from_link * o * p);
                }
            }
        }
    }
    corners
}

/// How far behind the tcp the palm's collision box starts (the nearest of
/// its corners along -z of the tcp frame at zero joints), m; None without
/// such a box.
fn palm_clearance(model: &RobotModel) -> Option<f64> {
    let clearance = box_corners_in_tcp(model, &model.names.palm_link)
        .iter()
        .map(|p| -p.z)
        .fold(f64::MAX, f64::min);
    (clearance != f64::MAX && clearance > 0.0).then_some(clearance)
}

/// How far the fingers' and pads' collision boxes reach beyond the tcp
/// along +z, m: the farthest of their corners at zero joints, and at
/// least half the pad's length `pad_length_m`. The planner keeps this tip
/// clear of the support, so a finger longer than its pad counts.
fn finger_reach(model: &RobotModel, pad_length_m: f64) -> f64 {
    let names = &model.names;
    let finger_links = model
        .urdf
        .joints
        .iter()
        .filter(|j| names.finger_joints.contains(&j.name) || names.pad_joints.contains(&j.name))
        .map(|j| j.child.link.clone());
    finger_links
        .flat_map(|l| box_corners_in_tcp(model, &l))
        .map(|p| p.z)
        .fold(pad_length_m / 2.0, f64::max)
}

/// The bundled robot description.
pub fn default_urdf_path() -> PathBuf {
    match std::env::var_os("GRASPBED_ASSETS") {
        Some(d) => PathBuf::from(d).join("robots/yamabico_katana.urdf"),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots/yamabico_katana.urdf"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> RobotModel {
        RobotModel::load(&default_urdf_path(), &RobotNames::default()).unwrap()
    }

    #[test]
    fn bundled_robot_shape() {
        let m = model();
        assert_eq!(m.dof(), 5);
        assert_eq!(m.arm_joints[0], "arm_yaw");
        assert!((m.gripper.max_opening_m - 0.10).abs() < 1e-9);
        assert!(
            (m.max_reach_m() - 0.605).abs() < 1e-6,
            "{}",
            m.max_reach_m()
        );
        assert!((m.gripper.palm_clearance_m - 0.065).abs() < 1e-6);
        // The fingers end flush with the pads' tips, 18 mm past the tcp.
        assert!((m.gripper.finger_tip_m - 0.018).abs() < 1e-6);
        // Straight up: tcp above the arm mount.
        let t = m.fk(&[0.0; 5]);
        assert!(
            (t.translation.vector - Vec3::new(0.08, 0.0, 0.30 + 0.20 + 0.24 + 0.22 + 0.05 + 0.095))
                .norm()
                < 1e-9
        );
    }

    #[test]
    fn the_bundled_arm_is_planar_and_an_arm_with_a_sideways_wrist_is_not() {
        use rand::{Rng, SeedableRng};
        let m = model();
        let (o, u) = m.planar_arm().expect("yaw, three pitches and a roll");
        assert!(u.cross(&Vec3::z()).norm() < 1e-9, "axis {u:?}");
        assert!((o - Vec3::new(0.08, 0.0, 0.30)).norm() < 1e-9, "{o:?}");
        // The premise, checked against the IK: a reachable hand pose turned
        // 3 deg about the vertical through its tcp (its approach leaves the
        // arm's plane) is never reached in orientation.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let opts = crate::robot::ik::IkOptions::default();
        let mut tried = 0;
        while tried < 12 {
            let q: Vec<f64> = m
                .limits
                .iter()
                .map(|l| rng.random_range(l.lower.max(-1.5)..l.upper.min(1.5)))
                .collect();
            let t = m.fk(&q);
            let a = t.rotation * Vec3::z();
            if a.z.abs() > 0.9 {
                continue;
            }
            tried += 1;
            let turn =
                nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), 3f64.to_radians());
            let target = Iso3::from_parts(t.translation, turn * t.rotation);
            let r = crate::robot::ik::solve(&m, &target, &q, &opts);
            assert_ne!(r.status, crate::robot::ik::IkStatus::Reached, "{q:?}");
        }
        // A wrist that turns about x instead of y takes the approach out of
        // the plane.
        let text = std::fs::read_to_string(default_urdf_path()).unwrap();
        let pitch = r#"<origin xyz="0 0 0.22"/><axis xyz="0 1 0"/>"#;
        assert!(text.contains(pitch));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sideways_wrist.urdf");
        std::fs::write(
            &p,
            text.replace(pitch, r#"<origin xyz="0 0 0.22"/><axis xyz="1 0 0"/>"#),
        )
        .unwrap();
        let s = RobotModel::load(&p, &RobotNames::default()).unwrap();
        assert_eq!(s.planar_arm(), None);
    }

    #[test]
    fn fingers_longer_than_their_pads_set_the_reach_past_the_tcp() {
        // The bundled fingers end flush with the pads (18 mm past the tcp);
        // 7 mm longer fingers reach 25 mm, and the planner must know it.
        let text = std::fs::read_to_string(default_urdf_path()).unwrap();
        let short = r#"xyz="0 0.010 0.0415"/><geometry><box size="0.022 0.008 0.083"/>"#;
        assert!(text.contains(short));
        let long = text.replace(
            short,
            r#"xyz="0 0.010 0.045"/><geometry><box size="0.022 0.008 0.09"/>"#,
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("long_fingers.urdf");
        std::fs::write(&p, long).unwrap();
        let m = RobotModel::load(&p, &RobotNames::default()).unwrap();
        assert!(
            (m.gripper.finger_tip_m - 0.025).abs() < 1e-6,
            "{}",
            m.gripper.finger_tip_m
        );
        assert!((model().gripper.finger_tip_m - 0.018).abs() < 1e-6);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = model();
        let q = [0.3, 0.4, 0.9, -0.5, 0.7];
        let (t0, jac) = m.fk_jacobian(&q);
        for i in 0..5 {
            let mut q1 = q;
            q1[i] += 1e-6;
            let t1 = m.fk(&q1);
            let dp = (t1.translation.vector - t0.translation.vector) / 1e-6;
            let dr = (t1.rotation * t0.rotation.inverse()).scaled_axis() / 1e-6;
            for k in 0..3 {
                assert!((dp[k] - jac[(k, i)]).abs() < 1e-4);
                assert!((dr[k] - jac[(k + 3, i)]).abs() < 1e-4);
            }
        }
    }
}
