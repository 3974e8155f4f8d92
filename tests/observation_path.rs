//! The observation trajectory, executed by the simulated
//! arm, with frames rendered at capture times from the simulated camera.

mod common;

use graspbed::body::observe_scene;
use graspbed::math::Vec3;
use graspbed::planning::observe::ObservationConfig;
use graspbed::scene;

#[test]
fn the_arm_carries_the_camera_round_the_object_and_every_frame_sees_it() {
    let sc = scene::load(&common::paper_scene("bottle")).unwrap();
    // The paper's single sweep of 134 frames (one station: `observe`
    // covers one; the stations are tested in sparse_reconstruction.rs).
    let cfg = ObservationConfig {
        frames: 134,
        stations: 1,
        ..Default::default()
    };
    let (robot, o) = observe_scene(&sc, &cfg).unwrap();
    let sim = robot.sim();
    let truths = robot
        .frame_truths(o.captures.iter().map(|c| c.seq))
        .unwrap();
    let n = o.captures.len();
    assert!(n >= 120, "only {n} of {} frames captured", cfg.frames);
    let pose = sim.truth_object_pose(0);
    let centre = pose * graspbed::eval::oracle::centroid(&sc.objects[0].mesh);
    // The object's bounding radius about its centroid: the depth at the
    // centroid's pixel must be on the object.
    let radius = sc.objects[0]
        .mesh
        .positions
        .iter()
        .map(|q| (pose * q - centre).norm())
        .fold(0.0, f64::max);
    let model = &sc.robot.model;
    let mut worst_fk = 0.0f64;
    let mut prev: Option<graspbed::math::Iso3> = None;
    let mut arc = 0.0;
    for (c, t) in o.captures.iter().zip(&truths) {
        let k = c.image.intrinsics;
        let w = t.frame.world_from_cam;
        let p = w.inverse() * centre;
        let uv = k.project(&p).expect("object in front of the camera");
        assert!(
            uv[0] > 0.1 * k.width as f64
                && uv[0] < 0.9 * k.width as f64
                && uv[1] > 0.1 * k.height as f64
                && uv[1] < 0.9 * k.height as f64,
            "frame {}: object centre at {uv:?}",
            c.index
        );
        let z = t.frame.depth_at(k.width, uv[0] as u32, uv[1] as u32) as f64;
        assert!(
            (z - p.z).abs() < radius,
            "frame {}: depth {z} vs centre at {} m",
            c.index,
            p.z
        );
        // The robot's own estimate of the camera pose (FK of the encoders
        // from odometry) agrees with the rendered pose.
        let est = c.odometry.to_iso3()
            * model
                .fk_link(&c.encoders, &model.names.camera_link)
                .unwrap();
        worst_fk = worst_fk.max((est.translation.vector - w.translation.vector).norm());
        if let Some(q) = prev {
            let step = (w.translation.vector - q.translation.vector).norm();
            let turn = (w.rotation * Vec3::z()).angle(&(q.rotation * Vec3::z()));
            assert!(
                step < 0.012 && turn < 4f64.to_radians(),
                "frame {}: {step} m, {turn} rad",
                c.index
            );
            arc += step;
        }
        prev = Some(w);
    }
    eprintln!(
        "{n} frames, camera path {:.3} m, worst FK-vs-render camera error {:.2} mm",
        arc,
        worst_fk * 1e3
    );
    assert!(
        worst_fk < 0.003,
        "FK camera pose {:.1} mm from the rendered one",
        worst_fk * 1e3
    );
    assert!(arc > 0.15, "the camera travelled only {arc} m");
    let (a, b) = (
        truths[0].frame.world_from_cam,
        truths[n - 1].frame.world_from_cam,
    );
    let swing = (a.rotation * Vec3::z())
        .angle(&(b.rotation * Vec3::z()))
        .to_degrees();
    eprintln!("the view turned {swing:.0} deg");
    assert!(swing > 30.0, "the view turned only {swing:.0} deg");
}
