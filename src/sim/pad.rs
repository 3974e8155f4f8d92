//! The pads' foam in the simulator ([`crate::contact`]): a grid of
//! Winkler cells on each pad's face whose gaps to each object are measured
//! along the pad's normal every step (the object's faces projected onto
//! the cells, [`crate::sim::foam_gaps`]; a ray per cell for primitive
//! shapes).
//!
//! The normal force and the sliding friction are rapier's contact between
//! the pad and the object, at one point (the pad's collision face is a
//! flat pyramid, [`FACE_APEX_M`]), along the face's normal as the foam's
//! cells push (the contact hook, `impl PhysicsHooks for
//! PadFoamContacts`); the pad's compliance is its spring, of
//! the foam's stiffness on a flat face (E A / h). What a point contact
//! lacks is the patch: nothing resists turning about the pad's normal. So
//! the foam is pressed into the measured gaps at the pad's spring force
//! ([`FoamGrid::press`], the same call the planner makes on its voxel
//! model), and the patch's torsional friction, mu ∫ p r dA about its centre
//! of pressure, acts through one impulse joint per pad and object,
//! re-anchored every step at that centre: a velocity motor about the
//! normal, capped at that torque (MuJoCo's soft-finger contact, condim 4,
//! with the radius from the pressure instead of a hand-set one).
//!
//! A sticking contact holds its place: each pad keeps a stick anchor on
//! each object it touches (`StickAnchor`), a material point of both and
//! their turn about the normal at the first touch. The sliding friction
//! (through the solver contacts' tangent velocity, set in the hook) and
//! the torsion motor aim at returning the anchor's drift within a step
//! and its turn within three (`STICK_RETURN_STEPS`, `TURN_RETURN_STEPS`),
//! so rapier's velocity-level friction no longer lets a held object creep
//! by the solver's residual; past the foam's shear at Coulomb's limit, the
//! anchor slides with the object.
//!
//! Why not the whole contact through the foam: measured on rapier 0.36, a
//! joint's motor springs act as position corrections, not forces (a
//! velocity motor driving a free ball at 0.1 m/s left it at rest 0.057 m
//! on; a 10 N load pushed a 20 kN/m motor spring 70 mm), and a one-sided
//! limit held at the foam's indentation let a box tip into the foam (the
//! limit holds one point), and the joint's sliding-friction motors on the
//! pads' multibody links threw a held box out of the jaws. The angular
//! velocity motor towards rest does resist loads: the held cylinder's
//! breakaway torque is within 25 % of mu ∫ p r dA (`tests/pad_foam.rs`).
//!
//! Rapier's manifolds between a pad and an object's convex part are
//! checked against the exact contact query: one whose normal puts the
//! object on the pad's far side, deeper than the query finds it, is
//! replaced by the query's contact (`replace_phantom_depth`).
//!
//! The torsion cap acts on its own, not in a Coulomb ellipsoid with the
//! sliding friction as MuJoCo's: a load that twists and slides at once
//! meets up to sqrt(2) times the combined limit.

use rapier3d::prelude::*;

use crate::contact::{nearest_gap, FoamGrid, PadFoam, Patch};
use crate::math::{from_rapier, to_rapier, Iso3, Point3, UnitQuat, Vec3};
use crate::sim::foam_gaps::HeightFieldTarget;

/// Damping of the torsional friction motor, N m s/rad (compliance under
/// 1 % of a 1e-3 kg m^2 object's inverse inertia).
const TORSION_DAMPING_NMS: f32 = 1.0e2;
/// A pad touches an object whose nearest point is closer to its face than
/// this, m (rapier keeps contacts within about this of the surface), or
/// whose rapier contact presses its face ([`face_penetrated`]: the cells
/// sample the object at their centres and can miss a ridge or a rim).
const TOUCH_GAP_M: f64 = 0.0005;
/// How far the centre of the pad's collision face is raised, m: the face
/// is a flat pyramid, so that rapier's contact with it is one point (a
/// flat face would give a line or area contact whose corner points' own
/// friction resists turning, twice the foam's torsion on a cylinder,
/// measured). Faces tilted less than atan(0.5 / 13) = 2.2 deg to the pad
/// still meet the apex.
pub const FACE_APEX_M: f64 = 0.0005;
/// How far in front of the foam the cells measure their gap, m.
const GAP_REACH_M: f64 = 0.005;

/// Time constant of the stick anchors' return, in steps: a sticking
/// contact's drift from its anchor is fed back as a tangential velocity of
/// drift / (this x dt), so that each step aims to return all of it (the
/// hook that sets the target runs once per step, and the solver's
/// substeps share it).
///
/// Why one step, measured (a 0.5 kg box held at 8 N per pad in a hand
/// turning at 0.3 rad/s, 0.25 m/s at the tcp, pulled out along the pads
/// by a ramped load, `tests/pad_foam.rs`): the solver's residual creep
/// grows with the hand's speed and with the substeps per second, and the
/// return must outrun it before the drift reaches the foam's shear at
/// Coulomb's limit. Timed at 0.05 s (three 60 Hz steps), the box slid out
/// at half its Coulomb limit at 60 Hz, and at a quarter of that step
/// 0.5 kg objects slid out of the heavy suite's grasps (its best grasps
/// agreed on 98 of 128 at dt and dt / 4; at one step, 120 of 128). At one
/// step the box slides within 4 % of its limit at 60 Hz, at a quarter of
/// it and with twice the substeps. Faster than a step is unstable: at 3/8
/// of a step the box slid out at 17 % of its limit.
const STICK_RETURN_STEPS: f64 = 1.0;

/// Time constant of the stick anchors' return of their turn about the
/// face's normal (the torsion motor's target), in steps. Three, not one:
/// measured on the unknown-objects suite's true models, a one-step return
/// of the turn as well lost 2 of 128 lifts (lathe_23, seed 2, turned
/// 90 deg in the pads in the shake, the hand 4.3 mm inside it) and put 6
/// trials past 2 mm of penetration (none at 0.05 s); at three steps,
/// 128/128, none past 2 mm, and the heavy suite's best grasps agree at dt
/// and dt / 4 as often as with a one-step turn (120 of 128).
const TURN_RETURN_STEPS: f64 = 3.0;

/// One pad's face and foam in its link's frame.
#[derive(Clone, Debug)]
pub struct PadFace {
    /// The pad link's body.
    pub body: RigidBodyHandle,
    /// The pad's collision shape (the pyramid-faced box).
    pub collider: ColliderHandle,
    /// `pad_from_face`: origin at the face's centre; x along the pad's
    /// width (tcp x), y along its normal towards the object, z along its
    /// length (tcp z).
    pub pad_from_face: Iso3,
    /// The foam cells on the face.
    pub grid: FoamGrid,
    /// `collider_from_backing` and the half extents (m) of the pad's rigid
    /// backing: its collision box less the foam's thickness on the face
    /// side (None: the foam is the whole pad). An object inside the foam
    /// only compresses it; inside the backing, the hand is in the object.
    pub backing: Option<(Iso3, Vec3)>,
}

/// A pad's contact with one object in the last step.
#[derive(Clone, Copy, Debug, Default)]
pub struct PadContact {
    /// The foam's patch on the object.
    pub patch: Patch,
    /// The contact's friction coefficient (foam x object).
    pub friction: f64,
}

/// The foam contact state of both pads against every object.
#[derive(Clone, Debug)]
pub struct PadFoamContacts {
    /// Left and right pad faces.
    pub faces: [PadFace; 2],
    /// Joints by pad and object (created on first contact).
    joints: [Vec<Option<ImpulseJointHandle>>; 2],
    /// Last step's contacts by pad and object.
    pub contacts: [Vec<PadContact>; 2],
    /// The stick anchors by pad and object (None: not touching).
    anchors: [Vec<Option<StickAnchor>>; 2],
    /// The face contacts the coming step's solver sees (the hook's data).
    face_contacts: Vec<FaceContact>,
    /// By object: the collision shape last seen and its parts for the
    /// cells' height field (None: the cells cast rays).
    targets: Vec<Option<(SharedShape, Option<HeightFieldTarget>)>>,
}

/// A pad face pressed on an object, as the contact hook applies it.
#[derive(Clone, Debug)]
struct FaceContact {
    /// The pad's collider.
    pad: ColliderHandle,
    /// The object's collider.
    object: ColliderHandle,
    /// `world_from_face` at the start of the step.
    world_from_face: Iso3,
    /// Half the face's size (width, length), m.
    half_size_m: [f64; 2],
    /// The velocity of the object relative to the pad that the friction
    /// aims at, m/s, world frame (the stick anchor's return), or None when
    /// the pad does not touch.
    tangent_velocity: Option<Vec3>,
    /// The foam's nearest gap to the object at the start of the step, m
    /// (negative: pressed in; [`crate::contact::nearest_gap`]).
    nearest_gap_m: f64,
    /// For a compound object (a convex decomposition, whose pair has a
    /// manifold per part): each part's nearest gap (m) and where on the
    /// face, (x, z) in the face frame (m), or None where no cell meets the
    /// part; empty for an object of one shape or when the cells cast rays.
    parts: Vec<PartGap>,
}

/// A convex part's nearest gap to a pad's face, m, and where on the face,
/// (x, z) in the face frame, m; None where no cell meets the part.
type PartGap = Option<(f64, [f64; 2])>;

/// Where a sticking pad contact holds: the same material point on the pad
/// and on the object, at the first touch. Rapier's friction is
/// velocity-level: each substep leaves a residual sliding velocity, which
/// a sticking contact integrates into a creep that grows with the number
/// of substeps (measured on a held box lifted 10 cm: 3.3 mm at 60 Hz,
/// 12.9 mm at 240 Hz, 8.8 mm at 60 Hz with 4x the solver iterations,
/// whatever the friction model, contact softness or arm gains). A foam
/// pad holds a sticking patch by shear, like a bristle model's bristle
/// (Dahl; Haessig and Friedland, "On the modeling and simulation of
/// friction", 1991): the anchor's drift is fed back to the solver as a
/// tangential velocity target, and it slides along with the object once
/// the drift passes the foam's shear at Coulomb's limit (mu N / k_t).
/// The solver still caps the friction at mu N, so a load beyond it slides.
#[derive(Clone, Copy, Debug)]
struct StickAnchor {
    /// The anchor in the pad body's frame, m.
    pad_point: Point3,
    /// The anchor in the object body's frame, m.
    object_point: Point3,
    /// `pad_from_object`'s rotation when it sticks (its turn about the
    /// face's normal is held as the position is).
    pad_from_object: UnitQuat,
}

/// What a stick anchor asks of the coming step: the object's velocity
/// relative to the pad that returns it to the anchor.
#[derive(Clone, Copy, Debug)]
struct StickReturn {
    /// Linear, at the anchor, m/s, world frame.
    linear: Vec3,
    /// Angular about the face's normal (towards the object), rad/s.
    angular: f64,
}

/// Why a pad could not carry foam.
#[derive(Debug, thiserror::Error)]
pub enum PadError {
    /// The pad link's collision shape is not one box.
    #[error("its collision shape must be one box facing the tcp")]
    NotABox,
}

/// The face of the pad's collision box towards `toward_tcp` (the face
/// normal in the pad link's frame), with the foam's grid of `cells`.
pub fn install_face(
    colliders: &mut ColliderSet,
    body: RigidBodyHandle,
    collider: ColliderHandle,
    toward_tcp: Vec3,
    width_axis: Vec3,
    foam: PadFoam,
    cells: [usize; 2],
) -> Result<PadFace, PadError> {
    let c = colliders.get(collider).ok_or(PadError::NotABox)?;
    let half = c
        .shape()
        .as_cuboid()
        .map(|b| b.half_extents)
        .ok_or(PadError::NotABox)?;
    let pad_from_box = c
        .position_wrt_parent()
        .map(from_rapier)
        .unwrap_or_else(Iso3::identity);
    // The box axis along the normal, and the box's extents along the
    // width and the length.
    let n_box = pad_from_box.rotation.inverse() * toward_tcp;
    let axis = (0..3)
        .max_by(|&a, &b| n_box[a].abs().total_cmp(&n_box[b].abs()))
        .unwrap_or(1);
    if n_box[axis].abs() < 0.999 {
        return Err(PadError::NotABox);
    }
    let he = Vec3::new(half.x as f64, half.y as f64, half.z as f64);
    let extent = |dir: Vec3| {
        let d = pad_from_box.rotation.inverse() * dir;
        2.0 * (d.x.abs() * he.x + d.y.abs() * he.y + d.z.abs() * he.z)
    };
    let n = toward_tcp.normalize();
    let w = (width_axis - n * width_axis.dot(&n)).normalize();
    let l = w.cross(&n);
    let size = [extent(w), extent(l)];
    let centre = pad_from_box.translation.vector + n * he[axis];
    // The collision box with its face raised to an apex at the centre.
    let n_col = pad_from_box.rotation.inverse() * n;
    let mut pts: Vec<Vector> = Vec::with_capacity(9);
    for i in 0..8 {
        let sgn = |b: usize| if i & (1 << b) != 0 { 1.0 } else { -1.0 };
        pts.push(Vector::new(
            (sgn(0) * he.x) as f32,
            (sgn(1) * he.y) as f32,
            (sgn(2) * he.z) as f32,
        ));
    }
    let apex = n_col * (he[axis] + FACE_APEX_M);
    pts.push(Vector::new(apex.x as f32, apex.y as f32, apex.z as f32));
    if let (Some(shape), Some(c)) = (SharedShape::convex_hull(&pts), colliders.get_mut(collider)) {
        c.set_shape(shape);
        // Its contacts' normal is the face's (`PadFoamContacts`'s hook).
        c.set_active_hooks(c.active_hooks() | ActiveHooks::MODIFY_SOLVER_CONTACTS);
    }
    let rot =
        nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[w, n, l]));
    let backing = (2.0 * he[axis] > foam.thickness_m).then(|| {
        let mut half = he;
        half[axis] -= foam.thickness_m / 2.0;
        let mut centre = Vec3::zeros();
        centre[axis] = -n_col[axis].signum() * foam.thickness_m / 2.0;
        (Iso3::translation(centre.x, centre.y, centre.z), half)
    });
    Ok(PadFace {
        backing,
        body,
        collider,
        pad_from_face: Iso3::from_parts(centre.into(), UnitQuat::from_rotation_matrix(&rot)),
        grid: FoamGrid {
            foam,
            size_m: size,
            cells,
        },
    })
}

impl PadFoamContacts {
    /// Contacts for the two faces and `objects` objects.
    pub fn new(faces: [PadFace; 2], objects: usize) -> Self {
        PadFoamContacts {
            faces,
            joints: [vec![None; objects], vec![None; objects]],
            contacts: [
                vec![PadContact::default(); objects],
                vec![PadContact::default(); objects],
            ],
            anchors: [vec![None; objects], vec![None; objects]],
            face_contacts: Vec::new(),
            targets: vec![None; objects],
        }
    }

    /// Measures every pad's foam against every object at the pads' normal
    /// forces `force_n` (N, left and right) and sets the torsional friction
    /// joints for the coming step. `objects`: each object's body, collider
    /// and friction coefficient.
    pub fn update(
        &mut self,
        world: &mut PhysicsWorld,
        objects: &[(RigidBodyHandle, ColliderHandle, f64)],
        force_n: [f64; 2],
    ) {
        self.face_contacts.clear();
        for (i, &(_, collider, _)) in objects.iter().enumerate() {
            let Some(shape) = world.colliders.get(collider).map(|c| c.shared_shape()) else {
                continue;
            };
            let seen = matches!(&self.targets[i], Some((old, _)) if std::sync::Arc::ptr_eq(&old.0, &shape.0));
            if !seen {
                self.targets[i] = Some((shape.clone(), HeightFieldTarget::new(shape)));
            }
        }
        for (pad, &force) in force_n.iter().enumerate() {
            let face = &self.faces[pad];
            let Some(pb) = world.bodies.get(face.body) else {
                continue;
            };
            let world_from_face = from_rapier(pb.position()) * face.pad_from_face;
            for (i, &(body, collider, mu_obj)) in objects.iter().enumerate() {
                let measured = self
                    .measure(world, pad, i, &world_from_face, collider)
                    .map(|(g, parts)| (nearest_gap(&g), g, parts));
                let pad_collider = self.faces[pad].collider;
                let touch = measured
                    .as_ref()
                    .filter(|(g0, _, _)| {
                        *g0 <= TOUCH_GAP_M || face_penetrated(world, pad_collider, collider)
                    })
                    .and_then(|(g0, g, _)| Some((self.press(pad, g, force, mu_obj)?, *g0)));
                let ret = self.stick(world, pad, i, body, &world_from_face, touch);
                let tangent_velocity = ret.map(|r| r.linear);
                if let Some((nearest_gap_m, _, parts)) = measured {
                    self.face_contacts.push(FaceContact {
                        nearest_gap_m,
                        parts,
                        pad: pad_collider,
                        object: collider,
                        world_from_face,
                        half_size_m: self.faces[pad].grid.size_m.map(|s| s / 2.0),
                        tangent_velocity,
                    });
                }
                self.contacts[pad][i] = touch.map(|t| t.0).unwrap_or_default();
                self.set_joint(world, pad, i, body, touch.zip(ret.map(|r| r.angular)));
            }
        }
    }

    /// Each cell's gap to object `i`'s collider along the pad's normal
    /// (`world_from_face`: the face now), from the uncompressed face (m;
    /// negative inside the foam; None:
    /// nothing within the foam and [`GAP_REACH_M`] in front), with each
    /// convex part's nearest gap and its cell for a compound object (empty
    /// otherwise, [`FaceContact::parts`]), or None when the object is
    /// nowhere near the pad.
    fn measure(
        &self,
        world: &PhysicsWorld,
        pad: usize,
        i: usize,
        world_from_face: &Iso3,
        collider: ColliderHandle,
    ) -> Option<(Vec<Option<f64>>, Vec<PartGap>)> {
        let face = &self.faces[pad];
        let col = world.colliders.get(collider)?;
        let g = &face.grid;
        let h = g.foam.thickness_m;
        // Quick reject: the foam's box (and the reach in front) against
        // the object's bounding box.
        let half = Vec3::new(
            g.size_m[0] / 2.0,
            (h + GAP_REACH_M) / 2.0,
            g.size_m[1] / 2.0,
        );
        let centre = world_from_face * Point3::new(0.0, (GAP_REACH_M - h) / 2.0, 0.0);
        let r = world_from_face.rotation.to_rotation_matrix();
        let ext = Vec3::from_fn(|a, _| (0..3).map(|b| r[(a, b)].abs() * half[b]).sum());
        let aabb = col.compute_aabb();
        let (mn, mx) = (aabb.mins, aabb.maxs);
        let overlaps = (0..3)
            .all(|a| centre[a] + ext[a] >= mn[a] as f64 && centre[a] - ext[a] <= mx[a] as f64);
        if !overlaps {
            return None;
        }
        if let Some((_, Some(target))) = &self.targets[i] {
            let face_from_collider = world_from_face.inverse() * from_rapier(col.position());
            let centres = g.cell_centres();
            let (gaps, parts) = target.gaps_by_part(&face_from_collider, &centres, h, GAP_REACH_M);
            let parts = if parts.len() > 1 {
                parts
                    .iter()
                    .map(|p| p.map(|(gap, k)| (gap, centres[k])))
                    .collect()
            } else {
                Vec::new()
            };
            return gaps.iter().any(|g| g.is_some()).then_some((gaps, parts));
        }
        let n = world_from_face.rotation * Vec3::y();
        let dir = Vector::new(n.x as f32, n.y as f32, n.z as f32);
        let mut gaps = Vec::with_capacity(g.len());
        for c in g.cell_centres() {
            let o = world_from_face * Point3::new(c[0], -h, c[1]);
            let ray = Ray::new(Vector::new(o.x as f32, o.y as f32, o.z as f32), dir);
            gaps.push(
                col.shape()
                    .cast_ray(col.position(), &ray, (h + GAP_REACH_M) as f32, true)
                    .map(|t| t as f64 - h),
            );
        }
        gaps.iter()
            .any(|g| g.is_some())
            .then_some((gaps, Vec::new()))
    }

    /// The foam pressed into the object at `force_n`.
    fn press(
        &self,
        pad: usize,
        gaps: &[Option<f64>],
        force_n: f64,
        mu_obj: f64,
    ) -> Option<PadContact> {
        let g = &self.faces[pad].grid;
        let (_, patch) = g.pressed(gaps, force_n)?;
        Some(PadContact {
            patch,
            friction: g.foam.friction * mu_obj,
        })
    }

    /// Moves the stick anchor of pad `pad` on object `i` (body `body`) and
    /// returns the object's velocity relative to the pad that returns it
    /// (m/s, world frame), or None (and no anchor) without a contact.
    /// `touch`: the contact and its nearest point's gap (m); the anchor is
    /// set at its centre of pressure on first touch.
    fn stick(
        &mut self,
        world: &PhysicsWorld,
        pad: usize,
        i: usize,
        body: RigidBodyHandle,
        world_from_face: &Iso3,
        touch: Option<(PadContact, f64)>,
    ) -> Option<StickReturn> {
        let face = &self.faces[pad];
        let (Some((c, nearest_m)), Some(pb), Some(ob)) =
            (touch, world.bodies.get(face.body), world.bodies.get(body))
        else {
            self.anchors[pad][i] = None;
            return None;
        };
        let world_from_pad = from_rapier(pb.position());
        let world_from_obj = from_rapier(ob.position());
        let anchor = self.anchors[pad][i].get_or_insert_with(|| {
            let p =
                world_from_face * Point3::new(c.patch.centre_m[0], nearest_m, c.patch.centre_m[1]);
            StickAnchor {
                pad_point: world_from_pad.inverse() * p,
                object_point: world_from_obj.inverse() * p,
                pad_from_object: world_from_pad.rotation.inverse() * world_from_obj.rotation,
            }
        });
        let n = world_from_face.rotation * Vec3::y();
        let on_pad = world_from_pad * anchor.pad_point;
        let d = world_from_obj * anchor.object_point - on_pad;
        let mut drift = d - n * n.dot(&d);
        // The drift at which the foam's shear reaches Coulomb's limit.
        let g = &face.grid;
        let [w, l] = g.size_m;
        let k_t = g.foam.shear_stiffness_n_m(w * l);
        let slide_m = c.friction * c.patch.force_n / k_t;
        let len = drift.norm();
        if len > slide_m {
            // Sliding: the anchor on the pad follows the object.
            let follow = drift * (1.0 - slide_m / len);
            anchor.pad_point = world_from_pad.inverse() * (on_pad + follow);
            drift -= follow;
        }
        // The turn about the normal, against the face's torsional
        // stiffness k_t (w^2 + l^2) / 12 (its polar moment of area).
        let held = world_from_pad.rotation * anchor.pad_from_object;
        let mut turn = (world_from_obj.rotation * held.inverse())
            .scaled_axis()
            .dot(&n);
        let slide_rad = c.friction * c.patch.torsion_nm / (k_t * (w * w + l * l) / 12.0);
        if turn.abs() > slide_rad {
            let follow = turn - slide_rad.copysign(turn);
            let about_n = UnitQuat::from_scaled_axis(n * follow);
            anchor.pad_from_object = world_from_pad.rotation.inverse() * about_n * held;
            turn -= follow;
        }
        let dt = world.integration_parameters.dt as f64;
        Some(StickReturn {
            linear: -drift / (STICK_RETURN_STEPS * dt),
            angular: -turn / (TURN_RETURN_STEPS * dt),
        })
    }

    /// Stops the torsional friction of pad `pad` on object `i`.
    fn disable(&self, world: &mut PhysicsWorld, pad: usize, i: usize) {
        if let Some(j) = self.joints[pad][i].and_then(|h| world.impulse_joints.get_mut(h, false)) {
            j.data.set_enabled(false);
        }
    }

    /// Anchors the torsional friction of pad `pad` on object `i` (body
    /// `body`) at the contact's centre of pressure, on the plane of the
    /// object's nearest point (`touch`: the contact, that point's gap, m,
    /// and the stick anchor's angular return, rad/s), or stops it without
    /// a contact.
    fn set_joint(
        &mut self,
        world: &mut PhysicsWorld,
        pad: usize,
        i: usize,
        body: RigidBodyHandle,
        touch: Option<((PadContact, f64), f64)>,
    ) {
        let face = &self.faces[pad];
        let cap = touch.map(|((c, _), _)| c.friction * c.patch.torsion_nm);
        let (Some(((c, nearest_m), turn_back)), Some(cap)) = (touch, cap.filter(|t| t.is_finite()))
        else {
            self.disable(world, pad, i);
            return;
        };
        let (Some(pb), Some(ob)) = (world.bodies.get(face.body), world.bodies.get(body)) else {
            return;
        };
        let p = &c.patch;
        let world_from_pad = from_rapier(pb.position());
        let world_from_obj = from_rapier(ob.position());
        let world_from_face = world_from_pad * face.pad_from_face;
        let anchor = world_from_face * Point3::new(p.centre_m[0], nearest_m, p.centre_m[1]);
        let n = world_from_face.rotation * Vec3::y();
        let w = world_from_face.rotation * Vec3::x();
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            n,
            w,
            n.cross(&w),
        ]));
        let world_from_anchor =
            Iso3::from_parts(anchor.coords.into(), UnitQuat::from_rotation_matrix(&rot));
        let mut joint = GenericJoint::default();
        joint.set_contacts_enabled(true);
        joint.set_local_frame1(to_rapier(&(world_from_pad.inverse() * world_from_anchor)));
        joint.set_local_frame2(to_rapier(&(world_from_obj.inverse() * world_from_anchor)));
        // Torsional friction: a velocity motor about the normal through the
        // centre of pressure, towards the stick anchor's turn, capped at
        // mu ∫ p r dA.
        joint.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
        joint.set_motor(
            JointAxis::AngX,
            0.0,
            turn_back as f32,
            0.0,
            TORSION_DAMPING_NMS,
        );
        joint.set_motor_max_force(JointAxis::AngX, cap as f32);
        match self.joints[pad][i].and_then(|h| world.impulse_joints.get_mut(h, false)) {
            Some(j) => {
                // Keep the last impulses: they warm-start the solver.
                for (new, old) in joint.motors.iter_mut().zip(&j.data.motors) {
                    new.impulse = old.impulse;
                }
                j.data = joint;
            }
            None => {
                let h = world.impulse_joints.insert(face.body, body, joint, true);
                self.joints[pad][i] = Some(h);
            }
        }
    }
}

/// Whether rapier's last contact between the pad's collider `pad` and
/// the object's collider `object` has a point inside the pad's face (its
/// separation not positive): the pad presses the object even where the
/// foam's cells, which sample the object's surface at their centres,
/// measure their nearest gap beyond [`TOUCH_GAP_M`]. Measured on a 0.5 kg
/// bowl held at its rim: rapier's contact 0.36 mm inside the pyramid face
/// while the cells' nearest gap read 0.7 mm, so that pad had no stick
/// anchor and no torsional friction, and the bowl crept out of the grasp
/// at a third of the pads' Coulomb limit.
fn face_penetrated(world: &PhysicsWorld, pad: ColliderHandle, object: ColliderHandle) -> bool {
    world
        .narrow_phase
        .contact_pair(pad, object)
        .is_some_and(|pair| {
            pair.manifolds()
                .iter()
                .any(|m| m.points.iter().any(|p| p.dist <= 0.0))
        })
}

/// How much farther than the foam's nearest gap to a convex part a
/// manifold may claim the part to be before the hook takes the foam's
/// gap instead, m (float noise and the cells' sampling of the face; the
/// true separation cannot exceed any gap measured along the normal).
const GAP_AGREEMENT_M: f64 = 0.00025;

/// How far a solver contact's point on the pad may lie from the face's
/// raised plane, or outside its edges, and still count as on the face, m.
const ON_FACE_TOLERANCE_M: f64 = 0.001;

impl PhysicsHooks for PadFoamContacts {
    /// A contact of a pad's face acts along the face's normal, as the
    /// foam's cells do (each is a spring along that normal). Rapier's
    /// separations stay: also setting them to the cells' nearest gap made
    /// the held cylinder's breakaway torque move 16 % when the cells were
    /// halved (against under 10 % without), for 67 against 64 of 76 quick
    /// oracle trials lifted, no clear gain.
    ///
    /// A manifold whose separation exceeds the foam's gap to its convex
    /// part (no separation can exceed a gap measured along a ray) is
    /// replaced by the foam's contact ([`face_contact_from_foam`]).
    ///
    /// Why: the face is a flat pyramid (see [`FACE_APEX_M`]), and on
    /// rapier 0.36 its contact with a hull sometimes came out along a
    /// wrong normal: measured on a held superquadric, one step's normal was
    /// 75 deg off the face's, with a +0.1 mm separation, so the solver let
    /// go; the fingers closed 33 mm in that step, 29 mm into the object.
    /// Contacts on the pad's sides, back or edges are left as rapier made
    /// them, but for one that pushes the object out through the pad's far
    /// side, which the exact contact query replaces
    /// ([`replace_phantom_depth`]).
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let (c1, c2) = (context.collider1, context.collider2);
        let colliders: &ColliderSet = context.colliders;
        let Some(rigid) = context.rigid_mut() else {
            return;
        };
        // Every manifold of a pad, also one with an object the foam does
        // not yet measure (nothing within its reach in front of the face).
        replace_phantom_depth(colliders, c1, c2, rigid);
        let Some((fc, pad_first)) = self.face_contacts.iter().find_map(|f| {
            if f.pad == c1 && f.object == c2 {
                Some((f, true))
            } else if f.pad == c2 && f.object == c1 {
                Some((f, false))
            } else {
                None
            }
        }) else {
            return;
        };
        let face_from_world = fc.world_from_face.inverse();
        let on_face = |p: Vector| {
            let q = face_from_world * Point3::new(p.x as f64, p.y as f64, p.z as f64);
            q.x.abs() <= fc.half_size_m[0] + ON_FACE_TOLERANCE_M
                && q.z.abs() <= fc.half_size_m[1] + ON_FACE_TOLERANCE_M
                && q.y >= -ON_FACE_TOLERANCE_M
                && q.y <= FACE_APEX_M + ON_FACE_TOLERANCE_M
        };
        let all_on_face = rigid
            .solver_contacts
            .iter()
            .all(|c| on_face(if pad_first { c.anchor1 } else { c.anchor2 }));
        // No separation from a convex part can exceed a gap measured along
        // a ray from the face: a manifold that claims more is wrong.
        let nearest_sep = rigid
            .solver_contacts
            .iter()
            .map(|c| c.dist as f64)
            .fold(f64::INFINITY, f64::min);
        // The gap of the manifold's own part, and where it is (the apex
        // for an object of one shape).
        let (gap, at) = if fc.parts.is_empty() {
            (Some(fc.nearest_gap_m), [0.0, 0.0])
        } else {
            let part = if pad_first {
                rigid.manifold.subshape2
            } else {
                rigid.manifold.subshape1
            } as usize;
            match fc.parts.get(part).copied().flatten() {
                Some((g, at)) => (Some(g), at),
                None => (None, [0.0, 0.0]),
            }
        };
        let degenerate = gap.filter(|g| *g <= TOUCH_GAP_M && nearest_sep > g + GAP_AGREEMENT_M);
        if let Some(gap) = degenerate {
            face_contact_from_foam(fc, gap, at, pad_first, rigid);
        } else if rigid.solver_contacts.is_empty() || !all_on_face {
            return;
        }
        let n = fc.world_from_face.rotation * Vec3::y();
        let n = if pad_first { n } else { -n };
        *rigid.normal = Vector::new(n.x as f32, n.y as f32, n.z as f32);
        // The solver aims body 2's velocity relative to body 1 at a
        // contact's tangent velocity.
        if let Some(v) = fc.tangent_velocity {
            let v = if pad_first { v } else { -v };
            let v = Vector::new(v.x as f32, v.y as f32, v.z as f32);
            for c in rigid.solver_contacts.iter_mut() {
                c.tangent_velocity = v;
            }
        }
    }
}

/// A pad's solver contact may claim at most this much more penetration
/// than the exact contact query between the pad and the manifold's convex
/// part gives, m, when the two disagree on the side (see
/// [`REVERSED_NORMAL_COS`]).
const PHANTOM_DEPTH_M: f64 = 0.0005;

/// A manifold whose normal and the exact query's make an angle beyond
/// this cosine's (120 deg) has the object on the wrong side of the pad.
///
/// Why not every manifold deeper than the query: a convex part pressed
/// across a pad's side edge has its exact (least) separating direction
/// sideways, a fraction of a mm, while rapier's manifold keeps pushing it
/// out along the face's normal, several mm deep. Replacing those by the
/// query's contact as well (measured, `grasp_ranks.toml`) let the jaws
/// close into the objects: 114 of 640 trials past 1 mm of penetration
/// against 38, and the lift record unchanged at 602 against 604.
const REVERSED_NORMAL_COS: f32 = -0.5;

/// Replaces a pad's manifold that pushes the object out through the
/// pad's far side: its normal more than 120 deg from the exact contact
/// query's (parry's `query::contact` between the pad's shape and the
/// manifold's convex part, [`REVERSED_NORMAL_COS`]) and its deepest point
/// deeper than the query's ([`PHANTOM_DEPTH_M`]). The manifold becomes
/// the query's one contact, its normal and witness points; it is cleared
/// when the query finds the two apart beyond the distance the manifold
/// claims. `c1`, `c2`: the pair's colliders (the pad and an object, the
/// table or the other pad, in either order). Objects that are neither a
/// convex shape nor a compound of them (the query has no answer) are
/// left as they are.
///
/// Why: on rapier 0.36 a new manifold between a held lathe's convex part
/// (a decomposition's) and the back of a pad came out, in one step of
/// the shake, as four points 10.9-14.1 mm deep along a normal 166 deg off
/// the exact query's, which gave 0.31 mm along the face's normal
/// (`scenes/objects/lathe_02`, seed 2). The solver shoved the object at
/// 0.3 m/s in that step, and it lodged 4 mm into a finger. The same
/// happened in that trial's approach (17 mm deep, 140 deg off, the pad
/// 0.17 mm clear of the part).
fn replace_phantom_depth(
    colliders: &ColliderSet,
    c1: ColliderHandle,
    c2: ColliderHandle,
    rigid: &mut ModifiableManifold<'_>,
) {
    let Some(deepest) = rigid
        .solver_contacts
        .iter()
        .map(|c| c.dist as f64)
        .reduce(f64::min)
    else {
        return;
    };
    // Only a manifold that claims a penetration can push the object
    // through (and the query is not run on the rest: most pads' contacts
    // in a grasp rest within it).
    if deepest >= -PHANTOM_DEPTH_M {
        return;
    }
    let (Some(col1), Some(col2)) = (colliders.get(c1), colliders.get(c2)) else {
        return;
    };
    // Each collider's shape, or the convex part of a compound (an
    // object's decomposition) the manifold is of.
    fn part(col: &Collider, sub: u32) -> Option<(Pose, &dyn Shape)> {
        match col.shape().as_compound() {
            Some(comp) => comp
                .shapes()
                .get(sub as usize)
                .map(|(local, sh)| (*col.position() * *local, &**sh)),
            None => Some((*col.position(), col.shape())),
        }
    }
    let (sub1, sub2) = (rigid.manifold.subshape1, rigid.manifold.subshape2);
    let (Some((pos1, s1)), Some((pos2, s2))) = (part(col1, sub1), part(col2, sub2)) else {
        return;
    };
    match check_manifold(&pos1, s1, &pos2, s2, *rigid.normal, deepest) {
        ManifoldCheck::Keep => {}
        ManifoldCheck::Clear => rigid.solver_contacts.clear(),
        ManifoldCheck::Replace(e) => {
            rigid.solver_contacts.truncate(1);
            if let Some(c) = rigid.solver_contacts.first_mut() {
                c.anchor1 = e.point1;
                c.anchor2 = e.point2;
                c.dist = e.dist;
            }
            *rigid.normal = e.normal1;
        }
    }
}

/// What [`replace_phantom_depth`] does with a pad's manifold.
#[derive(Debug)]
enum ManifoldCheck {
    /// It stands.
    Keep,
    /// The shapes are farther apart than it claims: no contact.
    Clear,
    /// It pushes through the pad's far side: the exact query's contact
    /// (world frame) replaces it.
    Replace(rapier3d::parry::query::Contact),
}

/// Checks a pad's manifold, its normal `normal` (world frame, from shape
/// 1 towards shape 2) and the separation of its deepest solver contact
/// `deepest_m` (m, negative inside), against the exact contact query of
/// `s1` at `pos1` and `s2` at `pos2` (the pad and the manifold's convex
/// part, in the pair's order); see [`replace_phantom_depth`].
fn check_manifold(
    pos1: &Pose,
    s1: &dyn Shape,
    pos2: &Pose,
    s2: &dyn Shape,
    normal: Vector,
    deepest_m: f64,
) -> ManifoldCheck {
    // Far enough to find the pair wherever the manifold puts it.
    let prediction = deepest_m.abs() as f32 + 0.01;
    match rapier3d::parry::query::contact(pos1, s1, pos2, s2, prediction) {
        Ok(Some(e))
            if deepest_m < 0.0
                && deepest_m < e.dist as f64 - PHANTOM_DEPTH_M
                && normal.dot(e.normal1) < REVERSED_NORMAL_COS =>
        {
            ManifoldCheck::Replace(e)
        }
        Ok(None) => ManifoldCheck::Clear,
        _ => ManifoldCheck::Keep,
    }
}

/// Replaces a degenerate manifold of pad face `fc` (one that claims its
/// convex part of the object farther than the foam's gap `gap_m`, m,
/// measured along the face's normal at the start of the step) by one
/// contact at that gap's cell `at` ((x, z) in the face frame, m; the apex
/// for an object of one shape), its separation the gap less the pyramid
/// face's height there (so that a face resting on the object reads as
/// rapier's own contact does). `pad_first`: the pad is collider 1. The
/// caller then sets the face's normal.
///
/// Why: on rapier 0.36 a held box's contact with a pad came out, in one
/// step of the shake, as one point 2.4 mm inside the pad, 75 deg off the
/// face's normal, at +1.4 mm separation, while the foam measured the box
/// 0.5 mm from the face; the solver let go, and the fingers closed 25 mm
/// in that step, the pad 16 mm into the box. On a convex decomposition
/// each part has its own manifold, so each is checked against its own
/// part's gap, at its own cell: with the whole object's gap, or the
/// part's at the apex, 4 of 128 oracle lifts of the unknown-objects suite
/// were lost.
fn face_contact_from_foam(
    fc: &FaceContact,
    gap_m: f64,
    at: [f64; 2],
    pad_first: bool,
    rigid: &mut ModifiableManifold<'_>,
) {
    let n = fc.world_from_face.rotation * Vec3::y();
    // The face's height there: the pyramid falls from the apex to the edges.
    let h = FACE_APEX_M
        * (1.0 - (at[0].abs() / fc.half_size_m[0]).max(at[1].abs() / fc.half_size_m[1]))
            .clamp(0.0, 1.0);
    let on_pad = fc.world_from_face * Point3::new(at[0], h, at[1]);
    let dist = gap_m - h;
    let on_object = on_pad + n * dist;
    let (a1, a2) = if pad_first {
        (on_pad, on_object)
    } else {
        (on_object, on_pad)
    };
    let v = |p: Point3| Vector::new(p.x as f32, p.y as f32, p.z as f32);
    rigid.solver_contacts.truncate(1);
    if let Some(c) = rigid.solver_contacts.first_mut() {
        c.anchor1 = v(a1);
        c.anchor2 = v(a2);
        c.dist = dist as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pad's back box (26 x 6 x 36 mm, its face at y = 0, normal +y)
    /// and a ball of 20 mm radius `gap_m` in front of the face.
    fn pad_and_ball(gap_m: f32) -> (Pose, Cuboid, Pose, Ball) {
        let pad = Pose::translation(0.0, -0.003, 0.0);
        let ball = Pose::translation(0.0, 0.020 + gap_m, 0.0);
        (
            pad,
            Cuboid::new(Vector::new(0.013, 0.003, 0.018)),
            ball,
            Ball::new(0.020),
        )
    }

    #[test]
    fn a_manifold_that_pushes_the_object_through_the_pads_back_takes_the_exact_contact() {
        // The object 0.3 mm into the face; the manifold claims it 10.9 mm
        // deep along -y (out through the pad's back), as measured.
        let (p1, pad, p2, ball) = pad_and_ball(-0.0003);
        match check_manifold(&p1, &pad, &p2, &ball, -Vector::Y, -0.0109) {
            ManifoldCheck::Replace(c) => {
                assert!((c.dist + 0.0003).abs() < 2e-5, "{}", c.dist);
                assert!(c.normal1.dot(Vector::Y) > 0.999, "{:?}", c.normal1);
            }
            other => panic!("{other:?}"),
        }
        // The pair in the other order: the normal runs from the ball.
        match check_manifold(&p2, &ball, &p1, &pad, Vector::Y, -0.0109) {
            ManifoldCheck::Replace(c) => assert!(c.normal1.dot(-Vector::Y) > 0.999),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_manifold_along_the_faces_normal_stands_however_deep() {
        // Along the face's normal, or sideways (a part across the pad's
        // side edge), the manifold's depth stands, even where the exact
        // query finds less.
        let (p1, pad, p2, ball) = pad_and_ball(-0.0003);
        for n in [Vector::Y, Vector::X, -Vector::X] {
            assert!(matches!(
                check_manifold(&p1, &pad, &p2, &ball, n, -0.0065),
                ManifoldCheck::Keep
            ));
        }
        // A reversed normal that claims no more than the query stands too.
        assert!(matches!(
            check_manifold(&p1, &pad, &p2, &ball, -Vector::Y, -0.0002),
            ManifoldCheck::Keep
        ));
        // So does a separated one.
        let (p1, pad, p2, ball) = pad_and_ball(0.002);
        assert!(matches!(
            check_manifold(&p1, &pad, &p2, &ball, -Vector::Y, 0.001),
            ManifoldCheck::Keep
        ));
    }

    #[test]
    fn a_manifold_with_the_object_far_from_the_pad_is_cleared() {
        let (p1, pad, p2, ball) = pad_and_ball(0.05);
        assert!(matches!(
            check_manifold(&p1, &pad, &p2, &ball, -Vector::Y, -0.004),
            ManifoldCheck::Clear
        ));
    }
}
