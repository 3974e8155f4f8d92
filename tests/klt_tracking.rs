//! KLT tracking on rendered observation frames, measured
//! against the true projections of the tracked surface points.

mod common;

use graspbed::body::observe_scene;
use graspbed::math::Point3;
use graspbed::perception::klt::{KltConfig, Tracker};
use graspbed::planning::observe::ObservationConfig;
use graspbed::scene;

#[test]
fn tracks_follow_the_true_projections_of_surface_points() {
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    // The paper's single sweep of 134 frames.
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
    let model = &sc.robot.model;
    let mut tracker = Tracker::new(KltConfig::default());
    let mut alive = Vec::new();
    let mut lost = Vec::new();
    for c in &o.captures {
        // The window around the object from what the robot knows: the
        // laser's target and its own camera pose (FK of the encoders).
        let k = c.image.intrinsics;
        let world_from_cam = c.odometry.to_iso3()
            * model
                .fk_link(&c.encoders, &model.names.camera_link)
                .unwrap();
        let uv = k
            .project(&(world_from_cam.inverse() * o.plan.target))
            .unwrap_or([k.cx, k.cy]);
        let roi = [
            (uv[0] - 140.0) as f32,
            (uv[1] - 140.0) as f32,
            (uv[0] + 140.0) as f32,
            (uv[1] + 140.0) as f32,
        ];
        let st = tracker.process(c.index, &c.image.gray, Some(roi));
        lost.push(st.lost as f64 / (st.tracked + st.lost).max(1) as f64);
        alive.push(tracker.alive().len());
    }
    // Evaluation with the frames' truth.
    let obj_from_world = sim.truth_object_pose(0).inverse();
    let (lo, hi) = sc.objects[0].mesh.bounds();
    let mut errs: Vec<f64> = Vec::new();
    let mut first_step: Vec<f64> = Vec::new();
    let mut lengths = Vec::new();
    for t in &tracker.tracks {
        let (f0, p0) = t.points[0];
        let c0 = &o.captures[f0];
        let t0 = &truths[f0];
        let k = c0.image.intrinsics;
        let (x, y) = (p0[0] as u32, p0[1] as u32);
        if x < 2 || y < 2 || x + 2 >= k.width || y + 2 >= k.height {
            continue;
        }
        // Only features whose whole 11 x 11 neighbourhood lies on the
        // object (not on its outline against the table, where a corner is
        // made by two surfaces and slides as the view changes).
        let on_object = (0..121).all(|i| {
            let (xx, yy) = (
                (x + i % 11).saturating_sub(5),
                (y + i / 11).saturating_sub(5),
            );
            if xx >= k.width || yy >= k.height {
                return false;
            }
            let d = t0.frame.depth_at(k.width, xx, yy) as f64;
            if !d.is_finite() {
                return false;
            }
            let q = obj_from_world
                * (t0.frame.world_from_cam * k.unproject([xx as f64 + 0.5, yy as f64 + 0.5], d));
            (0..3).all(|a| q[a] >= lo[a] - 1e-3 && q[a] <= hi[a] + 1e-3)
        });
        if !on_object {
            continue;
        }
        let z = t0.frame.depth_at(k.width, x, y) as f64;
        let xw: Point3 = t0.frame.world_from_cam * k.unproject([p0[0] as f64, p0[1] as f64], z);
        lengths.push(t.points.len());
        for &(f, p) in &t.points[1..] {
            let pc = truths[f].frame.world_from_cam.inverse() * xw;
            let Some(e) = k.project(&pc) else { continue };
            let err = ((e[0] - p[0] as f64).powi(2) + (e[1] - p[1] as f64).powi(2)).sqrt();
            errs.push(err);
            if f == f0 + 1 {
                first_step.push(err);
            }
        }
    }
    errs.sort_by(f64::total_cmp);
    first_step.sort_by(f64::total_cmp);
    let med = errs[errs.len() / 2];
    let p95 = errs[errs.len() * 95 / 100];
    let step_p95 = first_step[first_step.len() * 95 / 100];
    let mean_alive = alive.iter().sum::<usize>() as f64 / alive.len() as f64;
    lengths.sort_unstable();
    eprintln!(
        "{} tracks, {} tracked points on the object; error median {med:.3} px, p95 {p95:.3} px (drift over the whole track); one frame after birth p95 {step_p95:.3} px; {mean_alive:.0} features per frame; median track length {} frames",
        tracker.tracks.len(),
        errs.len(),
        lengths[lengths.len() / 2]
    );
    assert!(errs.len() > 3000, "only {} tracked points", errs.len());
    // Frame-to-frame tracking drifts along a track (tracks here live about
    // a hundred frames); bundle adjustment absorbs that later.
    assert!(med < 1.5, "median track error {med} px");
    // Measured 1.44-1.65 px (it moves with the observation path's IK and
    // with where features are replenished).
    assert!(step_p95 < 1.75, "p95 one-frame track error {step_p95} px");
    assert!(p95 < 10.0, "p95 track error {p95} px");
    assert!(mean_alive > 100.0, "{mean_alive} features per frame");
    let lost_mean = lost.iter().sum::<f64>() / lost.len() as f64;
    let lost_max = lost.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "tracks lost per frame: mean {:.1} %, worst {:.1} %",
        lost_mean * 100.0,
        lost_max * 100.0
    );
    assert!(
        lost_max < 0.5,
        "a frame lost {:.0} % of its tracks",
        lost_max * 100.0
    );

    // Factorisation of the tracks seen in 10 frames spread over the start
    // of the sequence (every third frame, about 11 deg of view change;
    // normalised coordinates) recovers their 3-D layout up to similarity,
    // compared with the true surface points (truth used only here).
    let picks: Vec<usize> = (0..10).map(|i| 3 * i).collect();
    let k = o.captures[0].image.intrinsics;
    let full: Vec<&graspbed::perception::klt::Track> = tracker
        .tracks
        .iter()
        .filter(|t| t.points.len() >= 28 && t.points[0].0 == 0)
        .collect();
    assert!(full.len() >= 30, "{} tracks span frames 0-27", full.len());
    let obs: Vec<Vec<[f64; 2]>> = picks
        .iter()
        .map(|&f| {
            full.iter()
                .map(|t| {
                    let p = t.points[f].1;
                    [(p[0] as f64 - k.cx) / k.fx, (p[1] as f64 - k.cy) / k.fy]
                })
                .collect()
        })
        .collect();
    let fac = graspbed::perception::factorize::factorize(&obs).unwrap();
    let t0 = &truths[0];
    let truth: Vec<nalgebra::Vector3<f64>> = full
        .iter()
        .map(|t| {
            let p = t.points[0].1;
            let z = t0.frame.depth_at(k.width, p[0] as u32, p[1] as u32) as f64;
            (t0.frame.world_from_cam * k.unproject([p[0] as f64, p[1] as f64], z)).coords
        })
        .collect();
    let n = truth.len() as f64;
    let (ca, cb) = (
        fac.shape.iter().sum::<nalgebra::Vector3<f64>>() / n,
        truth.iter().sum::<nalgebra::Vector3<f64>>() / n,
    );
    let mut h = nalgebra::Matrix3::zeros();
    let mut sa = 0.0;
    for (a, b) in fac.shape.iter().zip(&truth) {
        h += (a - ca) * (b - cb).transpose();
        sa += (a - ca).norm_squared();
    }
    let svd = h.svd(true, true);
    let r = svd.v_t.unwrap().transpose() * svd.u.unwrap().transpose();
    let scale = svd.singular_values.sum() / sa;
    let rms = (fac
        .shape
        .iter()
        .zip(&truth)
        .map(|(a, b)| ((r * (a - ca)) * scale - (b - cb)).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let spread = (truth.iter().map(|b| (b - cb).norm_squared()).sum::<f64>() / n).sqrt();
    eprintln!(
        "factorisation of {} tracks over 10 frames (0, 3, .., 27): shape RMS {:.2} mm after similarity alignment (points spread {:.1} mm), W residual {:.2e}",
        full.len(),
        rms * 1e3,
        spread * 1e3,
        fac.residual_rms
    );
    // Measured 0.254 of the spread once settling nudges the box (its rest
    // pose moves by a fraction of a millimetre, and with it where the
    // tracks fall); ten frames over 11 deg leave the depth weakly
    // constrained. A wrong layout is far off: a flat or shuffled one is at
    // the spread itself.
    assert!(rms < 0.3 * spread, "shape RMS {rms} m vs spread {spread} m");
}
