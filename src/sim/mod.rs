//! The rapier world built from a [`Scene`]: floor, furniture, the robot
//! (from its URDF, as reduced-coordinate multibody joints on a kinematic
//! differential-drive base), and the objects (convex hull or convex
//! decomposition). Controllers: base velocity, arm joint position motors,
//! force-limited coupled jaws, compliant pads. Sensors: joint encoders and
//! odometry. Methods named `truth_*` read simulator ground truth and are
//! for evaluation and rendering only, never for perception or planning.

pub mod base;
pub mod fixed_links;
pub mod foam_gaps;
pub mod lrf;
pub mod overlap;
pub mod pad;

use crate::truth::HandPenetration;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rapier3d::prelude::*;
use rapier3d_urdf::{urdf_rs, UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};

pub use crate::robot::interface::GripperCommand;
pub use base::{BaseDrive, DriveState};

use crate::math::{from_rapier, to_rapier, Iso3, Point3, Pose2};
use crate::scene::{CollisionSpec, ObjectDesc, Scene};

/// Errors of the simulation itself.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The robot description could not be turned into bodies.
    #[error("cannot build robot from {path}: {reason}")]
    Robot {
        /// The URDF.
        path: String,
        /// Why.
        reason: String,
    },
    /// The physics produced non-finite values (it blew up).
    #[error("physics blew up at step {step} (t = {time_s:.3} s): {what}")]
    NonFinite {
        /// Step count when detected.
        step: u64,
        /// Simulated time, s.
        time_s: f64,
        /// What went non-finite.
        what: String,
    },
}

/// Collision group of the floor and furniture.
pub const GROUP_ENV: Group = Group::GROUP_1;
/// Collision group of objects.
pub const GROUP_OBJECT: Group = Group::GROUP_2;
/// Collision group of the base and arm links.
pub const GROUP_ARM: Group = Group::GROUP_3;
/// Collision group of the palm, fingers, pads and camera.
pub const GROUP_HAND: Group = Group::GROUP_4;

fn groups(member: Group) -> InteractionGroups {
    let filter = match member {
        g if g == GROUP_ENV => GROUP_OBJECT | GROUP_ARM | GROUP_HAND,
        g if g == GROUP_OBJECT => GROUP_ENV | GROUP_OBJECT | GROUP_ARM | GROUP_HAND,
        _ => GROUP_ENV | GROUP_OBJECT,
    };
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

/// Handles of one object's body and colliders.
#[derive(Clone, Debug)]
pub struct ObjectHandles {
    /// The object's name.
    pub name: String,
    /// Its rigid body.
    pub body: RigidBodyHandle,
    /// Its collider.
    pub collider: ColliderHandle,
}

/// The fixed anchor of the base's planar joints (added to the robot's
/// URDF for the simulator only).
const PLANAR_WORLD_LINK: &str = "graspbed_planar_world";
/// The base's planar joints: x and y (prismatic, in the start pose's
/// frame), then yaw (continuous) into the URDF's root link.
const PLANAR_JOINTS: [&str; 3] = [
    "graspbed_planar_x",
    "graspbed_planar_y",
    "graspbed_planar_yaw",
];
/// Stiffness of the base's planar joint servos (acceleration-based, 1/s^2).
const BASE_MOTOR_K: f64 = 1e5;
/// Their damping (1/s): critically damped with [`BASE_MOTOR_K`].
const BASE_MOTOR_D: f64 = 632.0;

/// The robot's URDF with the base on three planar joints (x, y, yaw) from a
/// fixed anchor, as simulators model mobile bases (MuJoCo slide and hinge
/// joints). The base is then a moving link of the arm's multibody whose
/// velocity rapier knows, so that what the hand holds is carried by
/// friction when the base drives (a base moved by setting its pose, as a
/// kinematic multibody root must be, has zero velocity to the contact
/// solver: a carried object slipped out in the first 10-20 cm).
fn with_planar_base(robot: &urdf_rs::Robot, root: &str) -> urdf_rs::Robot {
    let mut r = robot.clone();
    let inertial = urdf_rs::Inertial {
        origin: Default::default(),
        mass: urdf_rs::Mass { value: 1.0 },
        inertia: urdf_rs::Inertia {
            ixx: 0.01,
            iyy: 0.01,
            izz: 0.01,
            ..Default::default()
        },
    };
    let link = |name: &str| urdf_rs::Link {
        name: name.to_string(),
        inertial: inertial.clone(),
        visual: Vec::new(),
        collision: Vec::new(),
    };
    let names = [
        PLANAR_WORLD_LINK,
        "graspbed_planar_x_link",
        "graspbed_planar_y_link",
    ];
    for n in names {
        r.links.push(link(n));
    }
    let joint = |name: &str, kind, parent: &str, child: &str, axis: [f64; 3]| urdf_rs::Joint {
        name: name.to_string(),
        joint_type: kind,
        origin: Default::default(),
        parent: urdf_rs::LinkName {
            link: parent.to_string(),
        },
        child: urdf_rs::LinkName {
            link: child.to_string(),
        },
        axis: urdf_rs::Axis {
            xyz: urdf_rs::Vec3(axis),
        },
        limit: urdf_rs::JointLimit {
            lower: -1.0e4,
            upper: 1.0e4,
            effort: 1.0e6,
            velocity: 1.0e3,
        },
        calibration: None,
        dynamics: None,
        mimic: None,
        safety_controller: None,
    };
    let chain = [
        (
            urdf_rs::JointType::Prismatic,
            names[0],
            names[1],
            [1.0, 0.0, 0.0],
        ),
        (
            urdf_rs::JointType::Prismatic,
            names[1],
            names[2],
            [0.0, 1.0, 0.0],
        ),
        (
            urdf_rs::JointType::Continuous,
            names[2],
            root,
            [0.0, 0.0, 1.0],
        ),
    ];
    for (name, (kind, parent, child, axis)) in PLANAR_JOINTS.iter().zip(chain) {
        r.joints.push(joint(name, kind, parent, child, axis));
    }
    r
}

/// Handles of the robot's parts in the rapier sets.
#[derive(Clone, Debug)]
pub struct RobotHandles {
    /// The base (the URDF's root link) body, on the planar joints.
    pub base: RigidBodyHandle,
    /// The base's planar joints: x, y (prismatic, m, in the start pose's
    /// frame) and yaw (rad, from the start heading); None when the base is
    /// the kinematic root ([`crate::scene::spec::PhysicsSpec::base_joints`]).
    pub planar: Option<[MultibodyJointHandle; 3]>,
    /// Arm joints, base to tip.
    pub arm: Vec<MultibodyJointHandle>,
    /// Finger joints: left, right.
    pub fingers: [MultibodyJointHandle; 2],
    /// Pad joints: left, right.
    pub pads: [MultibodyJointHandle; 2],
    /// The palm body.
    pub palm: RigidBodyHandle,
    /// Colliders of the left and right pads.
    pub pad_colliders: [Vec<ColliderHandle>; 2],
    /// Every collider of the hand (palm, fingers, pads, camera).
    pub hand_colliders: Vec<ColliderHandle>,
    /// The URDF link of each of `hand_colliders` (same order).
    pub hand_collider_links: Vec<String>,
    /// Body of each URDF link that has one, by link name.
    pub link_bodies: BTreeMap<String, RigidBodyHandle>,
    /// The links on fixed joints, welded into a body of `link_bodies`
    /// ([`fixed_links`]): that body's link and `body_from_link`.
    pub welded: fixed_links::WeldedLinks,
}

type ShapeKey = (String, [u64; 3], u8);

fn shape_cache() -> &'static Mutex<BTreeMap<ShapeKey, SharedShape>> {
    static CACHE: OnceLock<Mutex<BTreeMap<ShapeKey, SharedShape>>> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(BTreeMap::new()))
}

/// Builds (or fetches from the process-wide cache) an object's collision
/// shape. Returns the shape and whether a decomposition was used.
pub fn object_shape(o: &ObjectDesc) -> (SharedShape, bool) {
    let (lo, hi) = o.mesh.bounds();
    let key: ShapeKey = (
        o.mesh_path.display().to_string(),
        [
            (hi.x - lo.x).to_bits(),
            (hi.y - lo.y).to_bits(),
            (hi.z - lo.z).to_bits(),
        ],
        match o.collision {
            CollisionSpec::Auto => 0,
            CollisionSpec::ConvexHull => 1,
            CollisionSpec::Decomposition => 2,
        },
    );
    if let Some(s) = shape_cache().lock().ok().and_then(|c| c.get(&key).cloned()) {
        let dec = s.as_compound().is_some();
        return (s, dec);
    }
    let verts = o.mesh.rapier_vertices();
    let hull = steady_hull(&verts);
    let hull_volume = hull.as_ref().map(|h| h.mass_properties(1.0).mass() as f64);
    let mesh_volume = o.mesh.signed_volume().abs();
    let decompose = match o.collision {
        CollisionSpec::ConvexHull => false,
        CollisionSpec::Decomposition => true,
        CollisionSpec::Auto => hull_volume.is_none_or(|hv| hv > 1.10 * mesh_volume),
    };
    let shape = if decompose || hull.is_none() {
        let dec = SharedShape::convex_decomposition(&verts, &o.mesh.indices);
        match dec.as_compound() {
            Some(c) => {
                let parts: Vec<_> = c
                    .shapes()
                    .iter()
                    .map(|(pose, part)| {
                        let sparse = part
                            .as_convex_polyhedron()
                            .and_then(|p| steady_hull(p.points()))
                            .unwrap_or_else(|| part.clone());
                        (*pose, sparse)
                    })
                    .collect();
                SharedShape::compound(parts)
            }
            None => dec,
        }
    } else {
        hull.unwrap_or_else(|| SharedShape::ball(0.01))
    };
    if let Ok(mut c) = shape_cache().lock() {
        c.insert(key, shape.clone());
    }
    (shape, decompose)
}

/// Most vertices on one flat face of a collision hull (and of each part of
/// a convex decomposition). Rapier rebuilds the contact patch of a
/// many-vertex flat face from different vertices every step: measured, the
/// 120 mm bottle's hull (a 64-gon bottom) and the ornament's bottom part
/// bounced on the table at 0.01-0.13 m/s and crept 3 mm during a 13 s
/// observation. A face with more vertices keeps this many of them, spread
/// by farthest-point sampling (an inscribed polygon: on the bottle's 29 mm
/// radius bottom, 1 mm in at most); the rest of the hull is untouched.
pub const COLLISION_FACE_MAX_VERTICES: usize = 12;

/// The points of `verts`' convex hull with every flat face thinned to at
/// most `max` vertices, or None when no face has more (the hull stays as
/// it is).
fn thin_flat_faces(verts: &[Vector], max: usize) -> Option<Vec<Vector>> {
    let (hv, tris) = rapier3d::parry::transformation::convex_hull(verts);
    if hv.len() < 4 {
        return None;
    }
    // Planes of the hull's triangles, grouped (normals within ~0.5 deg,
    // offsets within 0.1 mm).
    let mut planes: Vec<(Vector, f32, std::collections::BTreeSet<u32>)> = Vec::new();
    for t in &tris {
        let (a, b, c) = (hv[t[0] as usize], hv[t[1] as usize], hv[t[2] as usize]);
        let n = (b - a).cross(c - a);
        if n.length() < 1e-12 {
            continue;
        }
        let n = n.normalize();
        let d = n.dot(a);
        let slot = planes
            .iter_mut()
            .find(|(pn, pd, _)| pn.dot(n) > 0.99996 && (pd - d).abs() < 1e-4);
        let set = match slot {
            Some(p) => &mut p.2,
            None => {
                planes.push((n, d, Default::default()));
                &mut planes.last_mut()?.2
            }
        };
        set.extend(t.iter().copied());
    }
    let mut drop = vec![false; hv.len()];
    let mut any = false;
    for (_, _, set) in &planes {
        if set.len() <= max {
            continue;
        }
        let face: Vec<usize> = set.iter().map(|&i| i as usize).collect();
        let pts: Vec<Vector> = face.iter().map(|&i| hv[i]).collect();
        let keep = farthest_points(&pts, max);
        for (k, &i) in face.iter().enumerate() {
            if !keep.contains(&k) {
                drop[i] = true;
                any = true;
            }
        }
    }
    any.then(|| {
        hv.iter()
            .zip(&drop)
            .filter(|(_, d)| !**d)
            .map(|(p, _)| *p)
            .collect()
    })
}

/// Indices of `max` of `pts` spread by farthest-point sampling
/// (deterministic: it starts at the first point).
fn farthest_points(pts: &[Vector], max: usize) -> Vec<usize> {
    let mut chosen = Vec::with_capacity(max);
    let mut dist: Vec<f32> = vec![f32::INFINITY; pts.len()];
    let mut next = 0;
    while chosen.len() < max.min(pts.len()) {
        chosen.push(next);
        let p = pts[next];
        for (d, q) in dist.iter_mut().zip(pts) {
            *d = d.min((*q - p).length_squared());
        }
        next = (0..pts.len())
            .max_by(|&a, &b| dist[a].total_cmp(&dist[b]))
            .unwrap_or(0);
    }
    chosen
}

/// A convex collision shape for `verts` with its flat faces thinned
/// ([`COLLISION_FACE_MAX_VERTICES`]).
fn steady_hull(verts: &[Vector]) -> Option<SharedShape> {
    match thin_flat_faces(verts, COLLISION_FACE_MAX_VERTICES) {
        Some(v) => SharedShape::convex_hull(&v),
        None => SharedShape::convex_hull(verts),
    }
}

/// The simulated world and the robot's controllers and sensors.
pub struct SimWorld {
    /// All rapier state.
    pub world: PhysicsWorld,
    /// Robot handles.
    pub robot: RobotHandles,
    /// Object handles, scene order.
    pub objects: Vec<ObjectHandles>,
    /// Furniture colliders, scene order.
    pub tables: Vec<ColliderHandle>,
    /// The base drive (truth and odometry).
    pub drive: BaseDrive,
    model: Arc<crate::robot::RobotModel>,
    palm_from_tcp: Iso3,
    /// The base's start pose (its planar joints' zero).
    base_start: Pose2,
    /// The planar joints' last targets: x, y (m), yaw (rad, unwrapped).
    planar_target: [f64; 3],
    arm_targets: Vec<f64>,
    arm_setpoint: Vec<f64>,
    gripper: GripperCommand,
    finger_target: f64,
    grip_force_n: f64,
    arm_gains: (f64, f64),
    encoder_noise: Option<Normal<f64>>,
    encoder_rng: ChaCha8Rng,
    steps: u64,
    dt: f64,
    /// The pads' foam and its contacts.
    foam: pad::PadFoamContacts,
    /// Each object's body, collider and friction coefficient.
    object_contact: Vec<(RigidBodyHandle, ColliderHandle, f64)>,
    /// The pads' spring stiffness ([`pad_spring_n_m`]), N/m.
    pad_spring_n_m: f64,
    /// Convex parts of each hand collider (`robot.hand_colliders` order)
    /// and of each object's collider, for the judge's overlap depth.
    overlap_parts: OverlapParts,
}

/// Convex parts of the hand's and the objects' colliders ([`overlap`]).
#[derive(Clone, Debug)]
struct OverlapParts {
    hand: Vec<Vec<overlap::ConvexPart>>,
    objects: Vec<Vec<overlap::ConvexPart>>,
}

impl OverlapParts {
    /// The parts of the `hand` colliders (each pad's as its rigid backing
    /// only, `faces`) and of the `objects`.
    fn new(
        world: &PhysicsWorld,
        hand: &[ColliderHandle],
        faces: &[pad::PadFace],
        objects: &[ObjectHandles],
    ) -> Self {
        let parts = |c: ColliderHandle, spacing: Option<f64>| {
            world
                .colliders
                .get(c)
                .map(|c| overlap::convex_parts(c.shared_shape(), spacing))
                .unwrap_or_default()
        };
        let spacing = overlap::SAMPLE_SPACING_M;
        let hand = hand
            .iter()
            .map(|c| match faces.iter().find(|f| f.collider == *c) {
                Some(f) => f
                    .backing
                    .and_then(|(pose, half)| overlap::box_part(&pose, half, spacing))
                    .into_iter()
                    .collect(),
                None => parts(*c, Some(spacing)),
            })
            .collect();
        OverlapParts {
            hand,
            objects: objects.iter().map(|o| parts(o.collider, None)).collect(),
        }
    }
}

/// The pads' spring stiffness, N/m: their foam's pressed flat over the
/// URDF pad's face, E A / h.
fn pad_spring_n_m(scene: &Scene) -> f64 {
    let g = &scene.robot.model.gripper;
    scene
        .robot
        .pad_foam
        .flat_stiffness_n_m(g.pad_width_m * g.pad_length_m)
}

fn link_id(world: &PhysicsWorld, h: MultibodyJointHandle) -> Option<usize> {
    world.multibody_joints.get(h).map(|(_, id)| id)
}

impl SimWorld {
    /// Builds the world for a validated scene.
    pub fn new(scene: &Scene) -> Result<SimWorld, SimError> {
        let model = scene.robot.model.clone();
        let ph = &scene.physics;
        let mut world = physics_world(ph);
        let tables = insert_environment(&mut world, scene);
        let (robot, q0, open0) = insert_robot(&mut world, scene)?;
        let objects = insert_objects(&mut world, scene);
        let names = &model.names;
        let grip = scene.robot.grip_force_n;
        let (k_arm, d_arm) = (ph.arm_stiffness, ph.arm_damping);
        let palm_from_tcp = {
            let zero = vec![0.0; model.dof()];
            let palm = model.fk_link(&zero, &names.palm_link).unwrap_or_default();
            palm.inverse() * model.fk(&zero)
        };
        let foam = install_pad_foam(&mut world, &robot, &palm_from_tcp, scene)?;
        let overlap_parts = OverlapParts::new(&world, &robot.hand_colliders, &foam.faces, &objects);
        let object_contact = objects
            .iter()
            .map(|o| {
                let mu = world
                    .colliders
                    .get(o.collider)
                    .map_or(0.5, |c| c.friction());
                (o.body, o.collider, mu as f64)
            })
            .collect();
        let seed = scene.seed;
        let drive = BaseDrive::new(
            scene.robot.base_start,
            2.0 * model.base_half_extents[1] * 0.8,
            scene.robot.odometry_slip_frac,
            seed ^ 0x0d0_e7e7,
        );
        Ok(SimWorld {
            world,
            robot,
            objects,
            tables,
            drive,
            palm_from_tcp,
            base_start: scene.robot.base_start,
            planar_target: [0.0; 3],
            arm_targets: q0.clone(),
            arm_setpoint: q0,
            gripper: GripperCommand::Open(model.gripper.max_opening_m),
            finger_target: open0,
            grip_force_n: grip,
            arm_gains: (k_arm, d_arm),
            encoder_noise: (scene.robot.encoder_noise_rad > 0.0)
                .then(|| Normal::new(0.0, scene.robot.encoder_noise_rad).ok())
                .flatten(),
            encoder_rng: ChaCha8Rng::seed_from_u64(seed ^ 0xe1c0de5),
            steps: 0,
            dt: ph.dt_s,
            model,
            foam,
            object_contact,
            pad_spring_n_m: pad_spring_n_m(scene),
            overlap_parts,
        })
    }

    /// The robot's kinematic model.
    pub fn model(&self) -> &crate::robot::RobotModel {
        &self.model
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Time step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Sets the arm's joint position targets, rad (clamped to the limits).
    pub fn set_arm_targets(&mut self, q: &[f64]) {
        let mut q = q.to_vec();
        self.model.clamp(&mut q);
        self.arm_targets = q;
    }

    /// The arm targets currently commanded, rad.
    pub fn arm_targets(&self) -> &[f64] {
        &self.arm_targets
    }

    /// Commands the jaws.
    pub fn set_gripper(&mut self, cmd: GripperCommand) {
        self.gripper = cmd;
    }

    /// Commands the base's linear (m/s) and angular (rad/s) velocity.
    pub fn set_base_velocity(&mut self, v: f64, w: f64) {
        self.drive.command(v, w);
    }

    fn joint_coord(&self, h: MultibodyJointHandle, prismatic: bool) -> f64 {
        self.world
            .multibody_joints
            .get(h)
            .and_then(|(mb, id)| mb.link(id))
            .map(|l| l.joint.coords()[if prismatic { 0 } else { 3 }] as f64)
            .unwrap_or(f64::NAN)
    }

    /// Joint encoder readings of the arm, rad (with the configured noise).
    pub fn encoders(&mut self) -> Vec<f64> {
        let raw: Vec<f64> = self
            .robot
            .arm
            .iter()
            .map(|h| self.joint_coord(*h, false))
            .collect();
        match self.encoder_noise {
            Some(n) => raw
                .iter()
                .map(|q| q + n.sample(&mut self.encoder_rng))
                .collect(),
            None => raw,
        }
    }

    /// Finger opening from the finger encoders, m (face to face, pads uncompressed).
    pub fn finger_opening(&self) -> f64 {
        self.joint_coord(self.robot.fingers[0], true)
            + self.joint_coord(self.robot.fingers[1], true)
    }

    /// Pad compressions (left, right) from the pad joints, m.
    pub fn pad_compression(&self) -> [f64; 2] {
        [
            self.joint_coord(self.robot.pads[0], true),
            self.joint_coord(self.robot.pads[1], true),
        ]
    }

    /// The pads' spring forces (left, right), N: their compression times
    /// the foam's flat-face stiffness.
    fn pad_forces(&self) -> [f64; 2] {
        self.pad_compression()
            .map(|c| self.pad_spring_n_m * c.max(0.0))
    }

    /// The foam grid of pad `pad` (0 left, 1 right).
    pub fn foam_grid(&self, pad: usize) -> crate::contact::FoamGrid {
        self.foam.faces[pad.min(1)].grid
    }

    /// The foam patch of each pad (left, right) on object `i` in the last
    /// step (simulator truth).
    pub fn truth_pad_patches(&self, i: usize) -> [pad::PadContact; 2] {
        [self.foam.contacts[0][i], self.foam.contacts[1][i]]
    }

    /// The base pose as the robot's odometry estimates it.
    pub fn odometry(&self) -> Pose2 {
        self.drive.odometry()
    }

    /// Advances the world by one step, applying the controllers first.
    pub fn step(&mut self) -> Result<(), SimError> {
        let dt = self.dt;
        let truth = self.drive.advance(dt);
        if let Some(planar) = self.robot.planar {
            // The base follows the drive's true pose through its planar
            // joints' servos (position in the start pose's frame, yaw
            // unwrapped, with the velocity fed forward), so rapier knows
            // its velocity.
            let st = self.base_start;
            let (dx, dy) = (truth.x - st.x, truth.y - st.y);
            let (c, sn) = (st.yaw.cos(), st.yaw.sin());
            let last = self.planar_target;
            let target = [
                c * dx + sn * dy,
                -sn * dx + c * dy,
                last[2] + crate::math::wrap_angle(truth.yaw - st.yaw - last[2]),
            ];
            self.planar_target = target;
            for (i, h) in planar.iter().enumerate() {
                let axis = if i < 2 {
                    JointAxis::LinX
                } else {
                    JointAxis::AngX
                };
                if let Some((mb, id)) = self.world.multibody_joints.get_mut(*h) {
                    if let Some(link) = mb.link_mut(id) {
                        link.joint.data.set_motor(
                            axis,
                            target[i] as f32,
                            ((target[i] - last[i]) / dt) as f32,
                            BASE_MOTOR_K as f32,
                            BASE_MOTOR_D as f32,
                        );
                    }
                }
            }
        } else {
            // The base is the multibody's kinematic root: rapier re-reads
            // the root body's pose at the start of each step (and
            // overwrites its next kinematic position with the link pose),
            // so the base is moved by setting its pose; the arm follows
            // through the root joint.
            let base_pose = to_rapier(&truth.to_iso3());
            if let Some(b) = self.world.bodies.get_mut(self.robot.base) {
                if (b.position().translation - base_pose.translation).length() > 0.0
                    || b.position().rotation != base_pose.rotation
                {
                    b.set_position(base_pose, true);
                }
            }
        }
        let (k, d) = self.arm_gains;
        // The joint servos follow their targets no faster than each joint's
        // velocity limit (URDF `limit velocity`), as real servos do, all
        // joints in step (a synchronous move: the slowest joint sets the
        // pace), so that the tool stays on the straight joint-space line
        // between targets instead of swinging off it while each joint runs
        // at its own limit.
        let pace = self
            .arm_setpoint
            .iter()
            .zip(&self.arm_targets)
            .zip(&self.model.limits)
            .map(|((sp, t), l)| (t - sp).abs() / (l.velocity * dt).max(f64::MIN_POSITIVE))
            .fold(1.0, f64::max);
        for (sp, t) in self.arm_setpoint.iter_mut().zip(&self.arm_targets) {
            *sp += (t - *sp) / pace;
        }
        let (goal, force) = match self.gripper {
            GripperCommand::Open(w) => (
                (w / 2.0).clamp(0.0, self.model.gripper.max_opening_m / 2.0),
                self.grip_force_n.max(5.0),
            ),
            GripperCommand::Close => (-0.02, self.grip_force_n),
        };
        // The finger set-point moves at the jaw speed (like a real gripper's
        // drive); the force limit then sets the squeeze. Closing, the drive
        // is stiffer ([`FINGER_CLOSE_K`]) and its set-point leads the finger
        // by no more than the spring stretch that gives the grip force
        // (plus [`FINGER_LEAD_MARGIN_M`]), as a speed-controlled,
        // force-limited gripper behaves: a finger that loses its contact
        // for a step moves on about as far as the jaw speed takes it. (With
        // the set-point ramped on past the object at the opening's
        // stiffness, the jaws closed 13.6 mm in one 60 Hz step on a 20 g
        // lemon, and a pad sank 4.6 mm into it.)
        let step = FINGER_SPEED_M_S * dt;
        self.finger_target += (goal - self.finger_target).clamp(-step, step);
        let finger_k = if matches!(self.gripper, GripperCommand::Close) {
            let lead = force / FINGER_CLOSE_K + FINGER_LEAD_MARGIN_M;
            let at = self.joint_coord(self.robot.fingers[0], true);
            self.finger_target = self.finger_target.max(at - lead);
            FINGER_CLOSE_K
        } else {
            FINGER_K as f64
        };
        let finger_target = self.finger_target;
        let mut cmds: Vec<(MultibodyJointHandle, JointAxis, f64, f64, f64, Option<f64>)> = self
            .robot
            .arm
            .iter()
            .zip(&self.arm_setpoint)
            .map(|(h, q)| (*h, JointAxis::AngX, *q, k, d, None))
            .collect();
        for f in self.robot.fingers {
            cmds.push((
                f,
                JointAxis::LinX,
                finger_target,
                finger_k,
                FINGER_D as f64,
                Some(force),
            ));
        }
        for (h, axis, target, k, d, max_force) in cmds {
            if let Some((mb, id)) = self.world.multibody_joints.get_mut(h) {
                if let Some(link) = mb.link_mut(id) {
                    link.joint
                        .data
                        .set_motor_position(axis, target as f32, k as f32, d as f32);
                    if let Some(f) = max_force {
                        link.joint.data.set_motor_max_force(axis, f as f32);
                    }
                }
            }
        }
        let forces = self.pad_forces();
        self.foam
            .update(&mut self.world, &self.object_contact, forces);
        self.world.step_with_events(&self.foam, &());
        self.steps += 1;
        if !self.world.quarantine().is_empty() {
            return Err(self.non_finite(format!(
                "{} bodies became non-finite and were quarantined",
                self.world.quarantine().bodies().len()
            )));
        }
        for (name, h) in self
            .objects
            .iter()
            .map(|o| (o.name.as_str(), o.body))
            .chain(std::iter::once(("palm", self.robot.palm)))
        {
            let ok = self
                .world
                .bodies
                .get(h)
                .is_some_and(|b| b.position().is_finite() && b.linvel().is_finite());
            if !ok {
                return Err(
                    self.non_finite(format!("body '{name}' has a non-finite pose or velocity"))
                );
            }
        }
        Ok(())
    }

    fn non_finite(&self, what: String) -> SimError {
        SimError::NonFinite {
            step: self.steps,
            time_s: self.time_s(),
            what,
        }
    }

    /// Steps `n` times.
    pub fn run(&mut self, n: usize) -> Result<(), SimError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    // ---- Ground truth: evaluation and rendering only. ----

    /// True `world_from_object` of object `i`.
    pub fn truth_object_pose(&self, i: usize) -> Iso3 {
        self.world
            .bodies
            .get(self.objects[i].body)
            .map(|b| from_rapier(b.position()))
            .unwrap_or_default()
    }

    /// True centre of mass of object `i` (world, m).
    pub fn truth_object_com(&self, i: usize) -> Point3 {
        self.world
            .bodies
            .get(self.objects[i].body)
            .map(|b| {
                let c = b.center_of_mass();
                Point3::new(c.x as f64, c.y as f64, c.z as f64)
            })
            .unwrap_or_else(Point3::origin)
    }

    /// True linear speed of object `i`, m/s.
    pub fn truth_object_speed(&self, i: usize) -> f64 {
        self.world
            .bodies
            .get(self.objects[i].body)
            .map(|b| b.linvel().length() as f64)
            .unwrap_or(0.0)
    }

    /// An upper bound on how far object `i`'s collider reaches from its
    /// centre of mass, m (truth: the far corner of its world-aligned
    /// bounding box): a rotation by a rad about the centre of mass moves
    /// none of its points further than a times this.
    pub fn truth_object_radius(&self, i: usize) -> f64 {
        let (Some(b), Some(c)) = (
            self.world.bodies.get(self.objects[i].body),
            self.world.colliders.get(self.objects[i].collider),
        ) else {
            return 0.0;
        };
        let com = b.center_of_mass();
        let aabb = c.compute_aabb();
        let (lo, hi) = (aabb.mins, aabb.maxs);
        Vector::new(
            (com.x - lo.x).abs().max((hi.x - com.x).abs()),
            (com.y - lo.y).abs().max((hi.y - com.y).abs()),
            (com.z - lo.z).abs().max((hi.z - com.z).abs()),
        )
        .length() as f64
    }

    /// Scenario set-up, not a robot action: adds `w` (world frame, rad/s)
    /// to object `i`'s angular velocity and wakes it.
    pub fn nudge_object(&mut self, i: usize, w: crate::math::Vec3) {
        if let Some(b) = self.world.bodies.get_mut(self.objects[i].body) {
            let v = b.angvel() + Vector::new(w.x as f32, w.y as f32, w.z as f32);
            b.set_angvel(v, true);
        }
    }

    /// Scenario set-up: puts every object to sleep (rapier keeps a
    /// sleeping body still until an awake one touches it).
    pub fn sleep_objects(&mut self) {
        for i in 0..self.objects.len() {
            self.sleep_object(i);
        }
    }

    /// Scenario set-up: puts object `i` to sleep.
    pub fn sleep_object(&mut self, i: usize) {
        if let Some(b) = self.world.bodies.get_mut(self.objects[i].body) {
            b.sleep();
        }
    }

    /// Wakes every sleeping object ([`SimWorld::sleep_objects`]).
    pub fn wake_objects(&mut self) {
        for o in &self.objects {
            if let Some(b) = self.world.bodies.get_mut(o.body) {
                b.wake_up(true);
            }
        }
    }

    /// True `world_from_tcp`.
    pub fn truth_tcp_pose(&self) -> Iso3 {
        self.world
            .bodies
            .get(self.robot.palm)
            .map(|b| from_rapier(b.position()) * self.palm_from_tcp)
            .unwrap_or_default()
    }

    /// True base pose on the floor.
    pub fn truth_base(&self) -> Pose2 {
        self.drive.truth()
    }

    /// True `world_from_link` of every URDF link with a body, by name, and
    /// of every link welded into one ([`fixed_links`]).
    pub fn truth_link_poses(&self) -> Vec<(String, Iso3)> {
        let body_pose = |link: &str| {
            let h = self.robot.link_bodies.get(link)?;
            self.world.bodies.get(*h).map(|b| from_rapier(b.position()))
        };
        let mut poses: Vec<(String, Iso3)> = self
            .robot
            .link_bodies
            .keys()
            .filter_map(|n| Some((n.clone(), body_pose(n)?)))
            .collect();
        poses.extend(
            self.robot
                .welded
                .iter()
                .filter_map(|(n, (body, off))| Some((n.clone(), body_pose(body)? * off))),
        );
        poses
    }

    /// Whether each pad (left, right) touches object `i` now.
    pub fn truth_pad_contacts(&self, i: usize) -> [bool; 2] {
        let oc = self.objects[i].collider;
        let touching = |cs: &Vec<ColliderHandle>| {
            cs.iter().any(|c| {
                self.world
                    .narrow_phase
                    .contact_pair(*c, oc)
                    .is_some_and(|p| p.has_any_active_contact())
            })
        };
        let foam = |p: usize| self.foam.contacts[p][i].patch.force_n > 0.0;
        [
            foam(0) || touching(&self.robot.pad_colliders[0]),
            foam(1) || touching(&self.robot.pad_colliders[1]),
        ]
    }

    /// Deepest penetration between any hand collider and object `i`
    /// (depth >= 0, m) and the hand link it belongs to (None when no hand
    /// collider overlaps the object): the shapes' overlap measured by
    /// plane tests on sampled points ([`overlap`]), for the pairs that
    /// rapier has within its prediction distance. Measured (direct oracle
    /// trials, default cells): box 1467, cup 408 and bottle 513 steps/s
    /// when every hand collider whose bounding box met the object's was
    /// tested.
    pub fn truth_hand_penetration(&self, i: usize) -> HandPenetration {
        let mut deepest = HandPenetration::default();
        let (Some(object), Some(object_parts)) = (
            self.world.colliders.get(self.objects[i].collider),
            self.overlap_parts.objects.get(i),
        ) else {
            return deepest;
        };
        let object_box = object.compute_aabb();
        let world_from_object = from_rapier(object.position());
        for ((c, link), parts) in self
            .robot
            .hand_colliders
            .iter()
            .zip(&self.robot.hand_collider_links)
            .zip(&self.overlap_parts.hand)
        {
            // Rapier's contact pairs are the broad filter: a collider with
            // no manifold point is farther than the prediction distance.
            let near = self
                .world
                .narrow_phase
                .contact_pair(*c, self.objects[i].collider)
                .is_some_and(|p| p.manifolds().iter().any(|m| !m.points.is_empty()));
            let Some(hand) = self
                .world
                .colliders
                .get(*c)
                .filter(|h| near && h.compute_aabb().intersects(&object_box))
            else {
                continue;
            };
            let depth = overlap::overlap_depth(
                &from_rapier(hand.position()),
                parts,
                &world_from_object,
                object_parts,
            );
            if depth > deepest.depth_m {
                deepest = HandPenetration {
                    depth_m: depth,
                    link: Some(link.clone()),
                };
            }
        }
        deepest
    }

    /// The hand colliders other than the pads, with their URDF links.
    fn non_pad_hand_colliders(&self) -> impl Iterator<Item = (ColliderHandle, &String)> {
        let pads = &self.robot.pad_colliders;
        self.robot
            .hand_colliders
            .iter()
            .zip(&self.robot.hand_collider_links)
            .filter(move |(c, _)| !pads.iter().flatten().any(|p| p == *c))
            .map(|(c, link)| (*c, link))
    }

    /// The largest contact force of a hand collider other than the pads on
    /// object `i` in the last step, N, and its link.
    pub fn truth_hand_strike(&self, i: usize) -> crate::truth::HandStrike {
        let oc = self.objects[i].collider;
        let mut strike = crate::truth::HandStrike::default();
        for (c, link) in self.non_pad_hand_colliders() {
            let Some(pair) = self.world.narrow_phase.contact_pair(c, oc) else {
                continue;
            };
            let force = pair.total_impulse_magnitude() as f64 / self.dt;
            if force > strike.force_n {
                strike = crate::truth::HandStrike {
                    force_n: force,
                    link: Some(link.clone()),
                };
            }
        }
        strike
    }

    /// Whether any hand collider other than the pads touches object `i`
    /// (e.g. the palm pressing on it).
    pub fn truth_non_pad_contact(&self, i: usize) -> bool {
        let oc = self.objects[i].collider;
        self.non_pad_hand_colliders()
            .filter_map(|(c, _)| self.world.narrow_phase.contact_pair(c, oc))
            .any(|p| p.has_any_active_contact())
    }
}

/// An error of the simulator's robot built from `model`'s URDF.
fn robot_err(model: &crate::robot::RobotModel, reason: String) -> SimError {
    SimError::Robot {
        path: model.path.display().to_string(),
        reason,
    }
}

/// An empty world with the scene's gravity and the integration parameters
/// that make grasps behave (see `shared/NOTES.md`): friction in the bias
/// pass, contacts recycled within 2 mm, the hand-scale length unit, and
/// the scene's contact stiffness and prediction distance
/// ([`crate::scene::PhysicsSpec::contact_hz`]), and the arm's mass matrix
/// shared between substeps ([`crate::scene::PhysicsSpec::mass_matrix_substeps`],
/// a field of the patched rapier in `vendor/rapier3d`). Measured on 76 quick oracle
/// trials at dt and dt/4: 60 Hz contacts with rapier's 2 mm prediction lifted
/// 65 and 69 (66 outcomes agreeing); 120 Hz with 5 mm, 72 and 72 (72).
fn physics_world(ph: &crate::scene::PhysicsSpec) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(
        ph.gravity[0] as f32,
        ph.gravity[1] as f32,
        ph.gravity[2] as f32,
    );
    {
        let ip = &mut world.integration_parameters;
        ip.dt = ph.dt_s as f32;
        ip.num_solver_iterations = ph.solver_iterations;
        // The patched rapier's (vendor/rapier3d/README.md).
        ip.multibody_mass_matrix_substeps = ph.mass_matrix_substeps;
        ip.friction_in_bias_pass = true;
        // Hand-scale world: rapier's tolerances (allowed penetration,
        // prediction distance, corrective velocity) scale with the
        // length unit; 1 m lets light objects rock on 5 mm of slack.
        ip.length_unit = ph.length_unit_m as f32;
        ip.normalized_contact_recycle_distance = 0.002 / ph.length_unit_m as f32;
        ip.contact_softness =
            SpringCoefficients::new(ph.contact_hz as f32, ph.contact_damping_ratio as f32);
        ip.normalized_prediction_distance = (ph.contact_prediction_m / ph.length_unit_m) as f32;
    }
    world
}

/// The floor (if any) and the tables; returns the tables' colliders.
fn insert_environment(world: &mut PhysicsWorld, scene: &Scene) -> Vec<ColliderHandle> {
    if let Some(fr) = scene.floor_friction {
        let floor =
            world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)));
        world.insert_collider(
            ColliderBuilder::cuboid(20.0, 20.0, 0.05)
                .friction(fr as f32)
                .collision_groups(groups(GROUP_ENV)),
            Some(floor),
        );
    }
    let mut tables = Vec::new();
    for t in &scene.tables {
        let b = world.insert_body(RigidBodyBuilder::fixed().pose(to_rapier(&t.world_from_box)));
        let h = t.half_extents;
        let c = world.insert_collider(
            ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32)
                .friction(t.friction as f32)
                .collision_groups(groups(GROUP_ENV)),
            Some(b),
        );
        tables.push(c);
    }
    tables
}

/// The robot from its URDF: links (a kinematic root, or a planar base),
/// joint motors, finger coupling, the initial pose. Returns its handles,
/// the initial arm joints (rad) and the initial finger position (m).
fn insert_robot(
    world: &mut PhysicsWorld,
    scene: &Scene,
) -> Result<(RobotHandles, Vec<f64>, f64), SimError> {
    let model = scene.robot.model.clone();
    let rerr = |reason: String| robot_err(&model, reason);
    let ph = &scene.physics;
    let world_from_base = scene.robot.base_start.to_iso3();
    let opts = UrdfLoaderOptions {
        shift: to_rapier(&world_from_base),
        rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
        collider_blueprint: ColliderBuilder::default().density(0.0).friction(0.5),
        ..Default::default()
    };
    let mesh_dir = model
        .path
        .parent()
        .map(|p| p.to_path_buf())
        .unwrap_or_default();
    let planar_base = match ph.base_joints {
        crate::scene::spec::BaseJoints::Planar => true,
        crate::scene::spec::BaseJoints::Kinematic => false,
        crate::scene::spec::BaseJoints::Auto => scene.delivery.is_some(),
    };
    let sim_urdf = if planar_base {
        with_planar_base(&model.urdf, &model.root_link)
    } else {
        model.urdf.clone()
    };
    // The links the simulator addresses as bodies stay bodies of their
    // own (a palm on a fixed joint, say).
    let keep: Vec<&str> = std::iter::once(&model.names.palm_link)
        .chain(&model.names.pad_links)
        .map(String::as_str)
        .collect();
    let (sim_urdf, welded) = fixed_links::weld_fixed_links(&sim_urdf, &keep);
    let mut urdf = UrdfRobot::from_robot(&sim_urdf, opts, &mesh_dir);
    let names = &model.names;
    let root_index = model
        .urdf
        .links
        .iter()
        .position(|l| l.name == model.root_link)
        .ok_or_else(|| rerr("root link vanished".into()))?;
    let palm_joint_child = names.palm_link.clone();
    let hand_links: Vec<String> = model
        .urdf
        .links
        .iter()
        .filter(|l| model.link_descends_from(&l.name, &palm_joint_child))
        .map(|l| l.name.clone())
        .collect();
    mark_links(
        &mut urdf,
        &sim_urdf,
        &model,
        planar_base,
        root_index,
        &hand_links,
    );
    let q0 = scene.robot.initial_joints.clone();
    let grip = scene.robot.grip_force_n;
    let open0 = model.gripper.max_opening_m / 2.0;
    let joint_names = set_joint_motors(
        &mut urdf,
        &sim_urdf,
        &model,
        ph,
        &q0,
        grip,
        open0,
        pad_spring_n_m(scene),
    );
    let link_names: Vec<String> = urdf
        .links
        .iter()
        .map(|l| sim_urdf.links[l.urdf_link_index].name.clone())
        .collect();
    let handles = urdf.insert_using_multibody_joints(
        &mut world.bodies,
        &mut world.colliders,
        &mut world.multibody_joints,
        UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
    );
    let mut joint_by_name = BTreeMap::new();
    for (n, jh) in joint_names.iter().zip(&handles.joints) {
        if let Some(h) = jh.joint {
            joint_by_name.insert(n.clone(), h);
        }
    }
    let mut link_bodies = BTreeMap::new();
    let mut link_colliders: BTreeMap<String, Vec<ColliderHandle>> = BTreeMap::new();
    for (n, lh) in link_names.iter().zip(&handles.links) {
        link_bodies.insert(n.clone(), lh.body);
        link_colliders.insert(n.clone(), lh.colliders.iter().map(|c| c.handle).collect());
    }
    let jh = |n: &String| {
        joint_by_name
            .get(n)
            .copied()
            .ok_or_else(|| rerr(format!("joint '{n}' did not become a multibody joint")))
    };
    let arm: Vec<MultibodyJointHandle> =
        model.arm_joints.iter().map(jh).collect::<Result<_, _>>()?;
    let planar = if planar_base {
        Some([
            jh(&PLANAR_JOINTS[0].to_string())?,
            jh(&PLANAR_JOINTS[1].to_string())?,
            jh(&PLANAR_JOINTS[2].to_string())?,
        ])
    } else {
        None
    };
    let fingers = [jh(&names.finger_joints[0])?, jh(&names.finger_joints[1])?];
    let pads = [jh(&names.pad_joints[0])?, jh(&names.pad_joints[1])?];
    let base = *link_bodies
        .get(&model.root_link)
        .ok_or_else(|| rerr("the root link has no body".into()))?;
    let palm = *link_bodies
        .get(&names.palm_link)
        .ok_or_else(|| rerr(format!("palm link '{}' has no body", names.palm_link)))?;
    let pad_colliders = [
        link_colliders
            .get(&names.pad_links[0])
            .cloned()
            .unwrap_or_default(),
        link_colliders
            .get(&names.pad_links[1])
            .cloned()
            .unwrap_or_default(),
    ];
    if pad_colliders.iter().any(|c| c.is_empty()) {
        return Err(rerr("pad links need collision shapes".into()));
    }
    let (hand_colliders, hand_collider_links) = hand_links
        .iter()
        .flat_map(|l| {
            let cs = link_colliders.get(l).cloned().unwrap_or_default();
            cs.into_iter().map(move |c| (c, l.clone()))
        })
        .unzip();
    couple_and_pose(world, &model, &arm, fingers, &q0, open0)?;
    Ok((
        RobotHandles {
            base,
            planar,
            arm,
            fingers,
            pads,
            palm,
            pad_colliders,
            hand_colliders,
            hand_collider_links,
            link_bodies,
            welded,
        },
        q0,
        open0,
    ))
}

/// Collision groups of every link (hand or arm; a planar base touches
/// objects only), the pads' friction rule, the root's body type.
fn mark_links(
    urdf: &mut UrdfRobot,
    sim_urdf: &urdf_rs::Robot,
    model: &crate::robot::RobotModel,
    planar_base: bool,
    root_index: usize,
    hand_links: &[String],
) {
    let names = &model.names;
    for link in &mut urdf.links {
        let lname = sim_urdf.links[link.urdf_link_index].name.clone();
        if lname == PLANAR_WORLD_LINK {
            link.body.set_body_type(RigidBodyType::Fixed, false);
        }
        if !planar_base && link.urdf_link_index == root_index {
            link.body
                .set_body_type(RigidBodyType::KinematicPositionBased, false);
        }
        let is_hand = hand_links.contains(&lname);
        let is_pad = names.pad_links.contains(&lname);
        for c in &mut link.colliders {
            c.collider
                .set_collision_groups(groups(if is_hand { GROUP_HAND } else { GROUP_ARM }));
            if planar_base && lname == model.root_link {
                // The base stands on the floor by its planar joints:
                // contacts with the floor and furniture (which the
                // base never meets: its paths keep clear of them)
                // would only shake it against its servos.
                c.collider.set_collision_groups(InteractionGroups::new(
                    GROUP_ARM,
                    GROUP_OBJECT,
                    InteractionTestMode::And,
                ));
            }
            if is_pad {
                c.collider.set_friction(1.0);
                c.collider
                    .set_friction_combine_rule(CoefficientCombineRule::Multiply);
            }
        }
    }
}

/// Motors of every joint: the planar base's servos, the arm's position
/// motors at `q0`, the force-limited fingers (`grip` N) at `open0`, the
/// pads' springs (`pad_spring` N/m). Returns the joints' names in the URDF robot's order.
#[allow(clippy::too_many_arguments)]
fn set_joint_motors(
    urdf: &mut UrdfRobot,
    sim_urdf: &urdf_rs::Robot,
    model: &crate::robot::RobotModel,
    ph: &crate::scene::PhysicsSpec,
    q0: &[f64],
    grip: f64,
    open0: f64,
    pad_spring: f64,
) -> Vec<String> {
    let names = &model.names;
    let (k_arm, d_arm) = (ph.arm_stiffness, ph.arm_damping);
    let mut joint_names = Vec::new();
    for j in &mut urdf.joints {
        let jname = sim_urdf.joints[j.urdf_joint_index].name.clone();
        if let Some(axis) = PLANAR_JOINTS
            .iter()
            .position(|n| *n == jname)
            .map(|i| [JointAxis::LinX, JointAxis::LinX, JointAxis::AngX][i])
        {
            j.joint.set_motor_model(axis, MotorModel::AccelerationBased);
            j.joint
                .set_motor(axis, 0.0, 0.0, BASE_MOTOR_K as f32, BASE_MOTOR_D as f32);
        } else if let Some(i) = model.arm_joints.iter().position(|n| *n == jname) {
            j.joint
                .set_motor_model(JointAxis::AngX, MotorModel::AccelerationBased);
            j.joint
                .set_motor_position(JointAxis::AngX, q0[i] as f32, k_arm as f32, d_arm as f32);
            // The servo's torque is the joint's effort limit at most, so
            // a collision stalls the arm instead of driving it through.
            let effort = model.limits[i].effort;
            if effort.is_finite() {
                j.joint.set_motor_max_force(JointAxis::AngX, effort as f32);
            }
        } else if names.finger_joints.contains(&jname) {
            j.joint
                .set_motor_model(JointAxis::LinX, MotorModel::ForceBased);
            j.joint
                .set_motor_position(JointAxis::LinX, open0 as f32, FINGER_K, FINGER_D);
            j.joint.set_motor_max_force(JointAxis::LinX, grip as f32);
        } else if names.pad_joints.contains(&jname) {
            // The pad's spring: the foam's stiffness on a flat face.
            j.joint
                .set_motor_model(JointAxis::LinX, MotorModel::ForceBased);
            j.joint.set_motor_position(
                JointAxis::LinX,
                0.0,
                pad_spring as f32,
                ph.pad_damping_n_s_m as f32,
            );
        }
        joint_names.push(jname);
    }
    joint_names
}

/// Cuts each pad's collision box back to its backing and sets up the foam
/// on its face ([`pad`]): the face normal is the tcp's -y on the left pad
/// and +y on the right one, its width along the tcp's x.
fn install_pad_foam(
    world: &mut PhysicsWorld,
    robot: &RobotHandles,
    palm_from_tcp: &Iso3,
    scene: &Scene,
) -> Result<pad::PadFoamContacts, SimError> {
    let model = &scene.robot.model;
    let rerr = |reason: String| robot_err(model, reason);
    let world_from_tcp = world
        .bodies
        .get(robot.palm)
        .map(|b| from_rapier(b.position()) * palm_from_tcp)
        .ok_or_else(|| rerr("the palm has no body".into()))?;
    let names = &model.names;
    let mut faces = Vec::new();
    for (p, sign) in [(0usize, -1.0), (1, 1.0)] {
        let body = robot
            .link_bodies
            .get(&names.pad_links[p])
            .copied()
            .ok_or_else(|| rerr(format!("pad link '{}' has no body", names.pad_links[p])))?;
        let world_from_pad = world
            .bodies
            .get(body)
            .map(|b| from_rapier(b.position()))
            .ok_or_else(|| rerr("pad body lost".into()))?;
        let to_pad = world_from_pad.rotation.inverse() * world_from_tcp.rotation;
        let normal = to_pad * (crate::math::Vec3::y() * sign);
        let width = to_pad * crate::math::Vec3::x();
        let collider = robot.pad_colliders[p]
            .first()
            .copied()
            .ok_or_else(|| rerr("pad links need collision shapes".into()))?;
        let face = pad::install_face(
            &mut world.colliders,
            body,
            collider,
            normal,
            width,
            scene.robot.pad_foam,
            scene.physics.pad_cells,
        )
        .map_err(|e| rerr(format!("pad link '{}': {e}", names.pad_links[p])))?;
        faces.push(face);
    }
    let faces: [pad::PadFace; 2] = faces
        .try_into()
        .map_err(|_| rerr("two pads expected".into()))?;
    Ok(pad::PadFoamContacts::new(faces, scene.objects.len()))
}

/// Couples the fingers (the URDF mimic) and puts the arm at `q0` and the
/// fingers at `open0`.
fn couple_and_pose(
    world: &mut PhysicsWorld,
    model: &crate::robot::RobotModel,
    arm: &[MultibodyJointHandle],
    fingers: [MultibodyJointHandle; 2],
    q0: &[f64],
    open0: f64,
) -> Result<(), SimError> {
    let rerr = |reason: String| robot_err(model, reason);
    {
        let l0 = link_id(world, fingers[0]).ok_or_else(|| rerr("finger joint lost".into()))?;
        let l1 = link_id(world, fingers[1]).ok_or_else(|| rerr("finger joint lost".into()))?;
        let PhysicsWorld {
            multibody_joints,
            bodies,
            ..
        } = world;
        let (mb, _) = multibody_joints
            .get_mut(fingers[0])
            .ok_or_else(|| rerr("finger joint lost".into()))?;
        mb.add_dof_coupling(MultibodyDofCoupling {
            link1: l0,
            dof1: 0,
            axis1: 0,
            link2: l1,
            dof2: 0,
            axis2: 0,
            coeff: 1.0,
            offset: 0.0,
        });
        mb.forward_kinematics(bodies, true);
    }
    let mut targets: Vec<(MultibodyJointHandle, f64)> =
        arm.iter().zip(q0).map(|(h, q)| (*h, *q)).collect();
    targets.push((fingers[0], open0));
    targets.push((fingers[1], open0));
    {
        let ndofs = world
            .multibody_joints
            .get(arm[0])
            .map(|(mb, _)| mb.ndofs())
            .ok_or_else(|| rerr("arm joint lost".into()))?;
        let mut disp = vec![0.0f32; ndofs];
        for (h, q) in &targets {
            let (mb, id) = world
                .multibody_joints
                .get(*h)
                .ok_or_else(|| rerr("joint lost".into()))?;
            let a = mb.link(id).map(|l| l.assembly_id()).unwrap_or(0);
            if a < disp.len() {
                disp[a] = *q as f32;
            }
        }
        let PhysicsWorld {
            multibody_joints,
            bodies,
            ..
        } = world;
        let (mb, _) = multibody_joints
            .get_mut(arm[0])
            .ok_or_else(|| rerr("arm joint lost".into()))?;
        mb.apply_displacements(&disp);
        mb.forward_kinematics(bodies, true);
        mb.update_rigid_bodies(bodies, false);
    }
    Ok(())
}

/// The scene's objects as dynamic bodies of their mass; returns their
/// handles, scene order.
fn insert_objects(world: &mut PhysicsWorld, scene: &Scene) -> Vec<ObjectHandles> {
    let mut objects = Vec::new();
    for o in &scene.objects {
        let (shape, _) = object_shape(o);
        let volume = shape.mass_properties(1.0).mass() as f64;
        let density = if volume > 0.0 {
            o.mass_kg / volume
        } else {
            1000.0
        };
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_rapier(&o.world_from_object))
                .can_sleep(false),
        );
        let collider = world.insert_collider(
            ColliderBuilder::new(shape)
                .density(density as f32)
                .friction(o.friction as f32)
                .collision_groups(groups(GROUP_OBJECT)),
            Some(body),
        );
        objects.push(ObjectHandles {
            name: o.name.clone(),
            body,
            collider,
        });
    }
    objects
}

impl crate::truth::Truth for SimWorld {
    fn time_s(&self) -> f64 {
        SimWorld::time_s(self)
    }
    fn object_count(&self) -> usize {
        self.objects.len()
    }
    fn object_pose(&self, i: usize) -> Iso3 {
        self.truth_object_pose(i)
    }
    fn object_speed(&self, i: usize) -> f64 {
        self.truth_object_speed(i)
    }
    fn tcp_pose(&self) -> Iso3 {
        self.truth_tcp_pose()
    }
    fn base_pose(&self) -> Pose2 {
        self.truth_base()
    }
    fn pad_contacts(&self, i: usize) -> [bool; 2] {
        self.truth_pad_contacts(i)
    }
    fn hand_penetration(&self, i: usize) -> HandPenetration {
        self.truth_hand_penetration(i)
    }
    fn non_pad_contact(&self, i: usize) -> bool {
        self.truth_non_pad_contact(i)
    }
    fn hand_strike(&self, i: usize) -> crate::truth::HandStrike {
        self.truth_hand_strike(i)
    }
    fn finger_opening(&self) -> f64 {
        SimWorld::finger_opening(self)
    }
    fn pad_compression(&self) -> [f64; 2] {
        SimWorld::pad_compression(self)
    }
}

/// Finger position-motor stiffness, N/m (force-limited by the grip force).
pub const FINGER_K: f32 = 2000.0;
/// Speed of each finger's set-point, m/s.
pub const FINGER_SPEED_M_S: f64 = 0.05;
/// How much further than the grip force's spring stretch a closing
/// finger's set-point may lead the finger, m.
pub const FINGER_LEAD_MARGIN_M: f64 = 0.001;
/// Finger position-motor stiffness while closing, N/m: the grip force
/// (15 N) needs 1 mm of lead. Measured on the oracle half of the
/// unknown-objects suite: 128/128 lifted (deepest hand penetration
/// 2.5 mm), against 126/128 with the set-point ramped on at [`FINGER_K`]
/// and 112/128 with a speed drive (velocity motor, 3000 N s/m: stalled,
/// it squeezed about 4.5 N). With the lead bound at [`FINGER_K`] (8.5 mm
/// of lead) the 20 g lemon still sank in; at 15000 or 30000 N/m it did
/// not.
pub const FINGER_CLOSE_K: f64 = 15_000.0;
/// Finger position-motor damping, N s/m.
pub const FINGER_D: f32 = 40.0;
