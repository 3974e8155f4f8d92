//! Links on fixed joints welded to their parents before the robot enters
//! the simulator, as MuJoCo and Drake weld bodies that nothing moves apart.
//!
//! A link on a fixed joint (a sensor's mount, a camera, a tool frame) adds
//! nothing a rigid body could not carry, but rapier makes it a multibody
//! link of its own, and a multibody's mass matrix, rebuilt in every solver
//! substep, costs time with the number of links. Welded, the link's
//! collision and visual shapes move onto the parent at their poses, and
//! its mass and inertia merge into the parent's (about the joint centre of
//! mass, by the parallel-axis theorem). Measured on the bundled arm's
//! trials (`graspbed run --model oracle`, box and bottle, one thread):
//! dropping its laser's and wrist camera's links took 14-17 % off each
//! trial's execution.
//!
//! Frames: each welded link's pose is kept as `body_from_link`, the body
//! being the link it was welded into (after every weld, the one that
//! stays in the simulator). Metres, kilograms.

use std::collections::BTreeMap;

use rapier3d_urdf::urdf_rs;

use crate::math::{iso_from_xyz_rpy, Iso3, Vec3};

/// Where a welded link is: the link whose body carries it and
/// `body_from_link`.
pub type WeldedLinks = BTreeMap<String, (String, Iso3)>;

/// `robot` with every link on a fixed joint welded into its parent (see
/// the module doc), but for the links in `keep` (those the simulator
/// addresses as bodies of their own: the palm, the fingers, the pads),
/// and where each welded link went. Inertials are written about their
/// centre of mass in the link's axes (`rpy` 0), the only form rapier's
/// URDF loader reads whole: it ignores an inertial's `rpy`.
pub fn weld_fixed_links(robot: &urdf_rs::Robot, keep: &[&str]) -> (urdf_rs::Robot, WeldedLinks) {
    let mut r = robot.clone();
    let mut welded = WeldedLinks::new();
    while let Some(j) = r.joints.iter().position(|j| {
        matches!(j.joint_type, urdf_rs::JointType::Fixed) && !keep.contains(&j.child.link.as_str())
    }) {
        let joint = r.joints.remove(j);
        let (parent, child) = (joint.parent.link, joint.child.link);
        let parent_from_child = pose_iso(&joint.origin);
        let Some(c) = r.links.iter().position(|l| l.name == child) else {
            continue;
        };
        let child_link = r.links.remove(c);
        let Some(p) = r.links.iter_mut().find(|l| l.name == parent) else {
            // A fixed joint to a missing parent: the robot model's own
            // checks name it; the child stays as it was.
            r.links.push(child_link);
            continue;
        };
        let moved = |origin: &urdf_rs::Pose| iso_pose(&(parent_from_child * pose_iso(origin)));
        p.collision
            .extend(child_link.collision.iter().map(|c| urdf_rs::Collision {
                origin: moved(&c.origin),
                ..c.clone()
            }));
        p.visual
            .extend(child_link.visual.iter().map(|v| urdf_rs::Visual {
                origin: moved(&v.origin),
                ..v.clone()
            }));
        p.inertial = merged_inertial(&p.inertial, &child_link.inertial, &parent_from_child);
        for j in r.joints.iter_mut().filter(|j| j.parent.link == child) {
            j.parent.link = parent.clone();
            j.origin = moved(&j.origin);
        }
        for (body, body_from_link) in welded.values_mut() {
            if *body == child {
                *body = parent.clone();
                *body_from_link = parent_from_child * *body_from_link;
            }
        }
        welded.insert(child, (parent, parent_from_child));
    }
    for l in &mut r.links {
        if l.inertial.origin.rpy.0 != [0.0; 3] {
            l.inertial = merged_inertial(&l.inertial, &zero_inertial(), &Iso3::identity());
        }
    }
    (r, welded)
}

/// A link's `parent_from_link` (or an element's `link_from_element`).
fn pose_iso(p: &urdf_rs::Pose) -> Iso3 {
    iso_from_xyz_rpy(p.xyz.0, p.rpy.0)
}

/// The URDF pose of `iso` (rpy in URDF's fixed-axis x-y-z order).
fn iso_pose(iso: &Iso3) -> urdf_rs::Pose {
    let (roll, pitch, yaw) = iso.rotation.euler_angles();
    let t = iso.translation.vector;
    urdf_rs::Pose {
        xyz: urdf_rs::Vec3([t.x, t.y, t.z]),
        rpy: urdf_rs::Vec3([roll, pitch, yaw]),
    }
}

fn zero_inertial() -> urdf_rs::Inertial {
    urdf_rs::Inertial {
        origin: Default::default(),
        mass: urdf_rs::Mass { value: 0.0 },
        inertia: Default::default(),
    }
}

/// The inertia tensor of `i`, kg m^2, in its inertial frame's axes.
fn tensor(i: &urdf_rs::Inertia) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    )
}

/// `a` (in the parent link's frame) and `b` (in a child's frame, placed by
/// `parent_from_child`) as one inertial in the parent's frame: the total
/// mass at the joint centre of mass, the tensor about it in the parent's
/// axes.
fn merged_inertial(
    a: &urdf_rs::Inertial,
    b: &urdf_rs::Inertial,
    parent_from_child: &Iso3,
) -> urdf_rs::Inertial {
    let parts = [
        (a.mass.value, pose_iso(&a.origin), tensor(&a.inertia)),
        (
            b.mass.value,
            parent_from_child * pose_iso(&b.origin),
            tensor(&b.inertia),
        ),
    ];
    let mass: f64 = parts.iter().map(|p| p.0).sum();
    let com = if mass > 0.0 {
        parts
            .iter()
            .map(|(m, pose, _)| pose.translation.vector * *m)
            .sum::<Vec3>()
            / mass
    } else {
        a.origin.xyz.0.into()
    };
    let mut total = nalgebra::Matrix3::zeros();
    for (m, pose, i) in &parts {
        let r = pose.rotation.to_rotation_matrix().into_inner();
        let d = pose.translation.vector - com;
        total += r * i * r.transpose()
            + (nalgebra::Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
    }
    urdf_rs::Inertial {
        origin: urdf_rs::Pose {
            xyz: urdf_rs::Vec3([com.x, com.y, com.z]),
            rpy: urdf_rs::Vec3([0.0; 3]),
        },
        mass: urdf_rs::Mass { value: mass },
        inertia: urdf_rs::Inertia {
            ixx: total[(0, 0)],
            ixy: total[(0, 1)],
            ixz: total[(0, 2)],
            iyy: total[(1, 1)],
            iyz: total[(1, 2)],
            izz: total[(2, 2)],
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(text: &str) -> urdf_rs::Robot {
        urdf_rs::read_from_string(text).unwrap()
    }

    #[test]
    fn a_fixed_chain_welds_into_one_body_with_its_mass_shapes_and_frames() {
        // base -(revolute)- arm -(fixed, turned 90 deg about z)- mount
        // -(fixed)- camera; a revolute joint after the mount.
        let r = robot(
            r#"<robot name="t">
  <link name="base"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><origin xyz="0 0 0.1"/><mass value="2"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="mount"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
    <inertia ixx="0.001" iyy="0.002" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.05 0 0"/><geometry><sphere radius="0.01"/></geometry></collision></link>
  <link name="camera"/>
  <link name="tip"><inertial><mass value="0.5"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <joint name="m" type="fixed"><parent link="arm"/><child link="mount"/><origin xyz="0 0 0.2" rpy="0 0 1.5707963267948966"/></joint>
  <joint name="c" type="fixed"><parent link="mount"/><child link="camera"/><origin xyz="0.03 0 0"/></joint>
  <joint name="j2" type="revolute"><parent link="mount"/><child link="tip"/><origin xyz="0.2 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>"#,
        );
        let (w, welded) = weld_fixed_links(&r, &[]);
        let names: Vec<&str> = w.links.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["base", "arm", "tip"]);
        assert!(w
            .joints
            .iter()
            .all(|j| !matches!(j.joint_type, urdf_rs::JointType::Fixed)));
        let near = |a: Vec3, b: Vec3| (a - b).norm() < 1e-12;
        // The camera rides on the arm: 0.03 m along the mount's x, which
        // is the arm's y.
        let (body, arm_from_camera) = &welded["camera"];
        assert_eq!(body, "arm");
        assert!(near(
            arm_from_camera.translation.vector,
            Vec3::new(0.0, 0.03, 0.2)
        ));
        // The tip's joint now hangs from the arm where it was.
        let j2 = w.joints.iter().find(|j| j.name == "j2").unwrap();
        assert_eq!(j2.parent.link, "arm");
        assert!(near(
            pose_iso(&j2.origin).translation.vector,
            Vec3::new(0.0, 0.2, 0.2)
        ));
        let arm = &w.links[1];
        // The mount's sphere on the arm, at its place.
        assert_eq!(arm.collision.len(), 2);
        assert!(near(
            pose_iso(&arm.collision[1].origin).translation.vector,
            Vec3::new(0.0, 0.05, 0.2)
        ));
        // 3 kg at the joint centre of mass: (2 (0, 0, 0.1) + 1 (0, 0.1, 0.2)) / 3.
        let i = &arm.inertial;
        assert_eq!(i.mass.value, 3.0);
        assert!(near(
            i.origin.xyz.0.into(),
            Vec3::new(0.0, 0.1 / 3.0, 0.4 / 3.0)
        ));
        // About x: the arm's 0.01 and the mount's 0.002 (its y axis is the
        // arm's x), plus each mass times its squared distance from the
        // joint centre in the y-z plane.
        let d_arm: f64 = (0.1f64 / 3.0).powi(2) + (0.1 - 0.4 / 3.0f64).powi(2);
        let d_mount: f64 = (0.1 - 0.1 / 3.0f64).powi(2) + (0.2 - 0.4 / 3.0f64).powi(2);
        let ixx = 0.01 + 0.002 + 2.0 * d_arm + d_mount;
        assert!(
            (i.inertia.ixx - ixx).abs() < 1e-12,
            "{} {ixx}",
            i.inertia.ixx
        );
        // About z: the arm's 0.03, the mount's 0.003, and the mount's
        // offset in y.
        let izz = 0.03 + 0.003 + 2.0 * (0.1f64 / 3.0).powi(2) + (0.1 - 0.1 / 3.0f64).powi(2);
        assert!((i.inertia.izz - izz).abs() < 1e-12);
        assert!(i.inertia.ixy.abs() < 1e-12);
        // A kept link stays a body of its own on its fixed joint; the
        // camera behind it welds into it.
        let (k, welded) = weld_fixed_links(&r, &["mount"]);
        let names: Vec<&str> = k.links.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["base", "arm", "mount", "tip"]);
        assert_eq!(welded["camera"].0, "mount");
        assert!(k.joints.iter().any(|j| j.name == "m"));
    }
}
