//! Issue 4, stages 4-6 on rendered frames: the sparse reconstruction of
//! each catalogue object (localise, observe, track, factorise, bundle
//! adjust, sequential reconstruction, scale, registration), measured
//! against the simulator's truth; the texture-less variant fails cleanly.

mod common;

use graspbed::perception::reconstruct::ReconStatus;
use graspbed::reconstruction::{run_reconstruction, ReconOptions};
use graspbed::render::Renderer;
use graspbed::scene;

#[test]
fn every_catalogue_object_is_reconstructed_and_measured() {
    let mut r = Renderer::shared().unwrap();
    let mut worst_ate: f64 = 0.0;
    for name in ["bottle", "box", "cup", "ornament", "stapler", "toy"] {
        let sc = scene::load(&common::paper_scene(name)).unwrap();
        let run = run_reconstruction(&sc, &mut r, &ReconOptions::default()).unwrap();
        let s = run.summary(name, 0.0);
        eprintln!("{s}");
        assert_eq!(run.model.status, ReconStatus::Ok, "{name}: {s}");
        let t = run.eval.trajectory.expect("posed frames");
        assert_eq!(
            t.frames,
            run.observation.captures.len(),
            "{name}: every frame posed"
        );
        assert!(
            run.model.points.len() >= 100,
            "{name}: {} points",
            run.model.points.len()
        );
        assert!(run.model.reprojection_rms_px < 1.5, "{name}: {s}");
        // The target stands still while it is observed (it used to bounce
        // on its many-vertex collision hull: 3 mm of creep).
        let moved = run.object_moved_mm().expect("object truth per frame");
        assert!(moved < 0.5, "{name}: the object moved {moved} mm: {s}");
        // The targets on every object: ATE below 5 mm, scale error
        // below 3 %. Measured (lavapipe, default kinematic pose prior):
        // ATE 0.7 (bottle) .. 3.6 mm (stapler), scale error -0.1 .. +1.0 %,
        // points' median distance to the surface 1.0 .. 2.6 mm.
        assert!(run.eval.points_median_mm < 4.0, "{name}: {s}");
        assert!(t.ate_mm < 5.0, "{name}: ATE {} mm: {s}", t.ate_mm);
        assert!(
            t.scale_error_pct.abs() < 3.0,
            "{name}: scale {} %: {s}",
            t.scale_error_pct
        );
        assert!(run.model.report.kinematic_prior, "{name}: {s}");
        // Both scale estimates are reported; the laser's (the paper's) is
        // within 15 % (measured +0.1 .. +12 %, the toy worst).
        let laser = s["laser_scale_error_pct"].as_f64().expect("laser scale");
        assert!(laser.abs() < 15.0, "{name}: laser scale {laser} %: {s}");
        worst_ate = worst_ate.max(t.ate_mm);
        // Tracking measured against the true projections. Measured: median
        // 0.8-1.2 px on box, cup, stapler, toy; 6.6 and 8.4 px on the
        // bottle and the ornament, whose windows take in more of the
        // background (19-22 % of tracks lost per frame there).
        assert!(run.eval.tracks.median_px < 12.0, "{name}: {s}");
        assert!(run.eval.tracks.lost_per_frame < 0.3, "{name}: {s}");
        if matches!(name, "box" | "cup" | "toy") {
            assert!(run.eval.tracks.median_px < 2.0, "{name}: {s}");
        }
        // Issue 5: the dense stage on the same run (measured, lavapipe:
        // accuracy 0.8 mm toy .. 2.7 mm cup, completeness 25 % cup .. 74 %
        // ornament, normal error 7.9 deg toy .. 12.3 deg ornament).
        check_dense(name, &run, &s);
    }
    eprintln!("worst ATE {worst_ate:.1} mm");
}

#[test]
fn the_texture_less_object_fails_with_too_few_features() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::textureless_box_scene(dir.path());
    let sc = scene::load(&p).unwrap();
    let mut r = Renderer::shared().unwrap();
    let run = run_reconstruction(&sc, &mut r, &ReconOptions::default()).unwrap();
    eprintln!("{}", run.summary("box_plain", 0.0));
    match &run.model.status {
        ReconStatus::TooFewFeatures(reason) => {
            assert!(reason.contains("too little texture"), "{reason}")
        }
        other => panic!("texture-less box: {other:?}"),
    }
    assert!(run.model.points.is_empty());
}

fn check_dense(name: &str, run: &graspbed::reconstruction::ReconRun, s: &serde_json::Value) {
    use graspbed::perception::dense::DenseStatus;
    let d = run.dense.as_ref().expect("the dense stage ran");
    assert_eq!(d.status, DenseStatus::Ok, "{name}: {s}");
    let e = run.dense_eval.expect("dense evaluation");
    let m = &d.model;
    assert!(
        d.oriented.len() > 200_000,
        "{name}: {} oriented points",
        d.oriented.len()
    );
    assert!(
        m.surface.len() >= 300,
        "{name}: {} surface voxels",
        m.surface.len()
    );
    assert!(
        !m.level_c.is_empty() && m.level_c.len() < m.level_b.len(),
        "{name}: {s}"
    );
    assert!(m.solid.len() > d.observed_surface / 2, "{name}: {s}");
    // Thinning: far fewer voxels than the voted shell, each one voxel
    // apart from the next along its normal.
    assert!(d.observed_surface * 2 < d.voted.len(), "{name}: {s}");
    // The accuracy and normal targets on every object: measured
    // accuracy 0.7 (toy) .. 1.7 mm (bottle; the cup 1.3 since its flat
    // caps are mapped planar: with the lathe's radial fan its inside floor
    // came out 3-12 mm high, 2.2 mm in all). Completeness 67-74 % on the
    // ornament between runs of the code base, >= 50 % except on the cup
    // (23 %: its inside and handle are half hidden from the arc).
    assert!(e.normal_error_deg < 15.0, "{name}: {s}");
    assert!(e.accuracy_mm < 2.0, "{name}: {s}");
    assert!(e.completeness_pct > 20.0, "{name}: {s}");
    if name != "cup" {
        assert!(e.completeness_pct > 50.0, "{name}: {s}");
    }
    if name == "ornament" {
        assert!(e.completeness_pct > 60.0, "{name}: {s}");
    }
    // Over the surface some camera saw within 60 deg of its normal:
    // measured 70 % (bottle) .. 94 % (ornament); 32 % on the cup, whose
    // inside the dense stage barely reaches. The stages lose coverage in
    // order: oriented points >= voted shell >= thinned surface.
    if name == "cup" {
        assert!(e.completeness_well_seen_pct > 28.0, "{name}: {s}");
    } else {
        assert!(e.completeness_well_seen_pct > 68.0, "{name}: {s}");
    }
    assert!(
        e.completeness_well_seen_pct >= e.completeness_pct,
        "{name}: {s}"
    );
    // By the best view's angle: every seen sample in one bin; what was
    // seen head-on (under 45 deg) is reconstructed far better than what
    // was only grazed (75-90 deg). Measured 78-98 % against 4-36 % (the
    // cup 33 against 5).
    let bins = e.seen_by_view_angle;
    assert_eq!(bins.iter().sum::<usize>(), e.seen_samples, "{name}: {s}");
    let by = e.completeness_by_view_angle_pct;
    assert!(bins[0] > 100 && bins[3] > 100, "{name}: {s}");
    assert!(by[0] > by[3] + 10.0, "{name}: {s}");
    if name != "cup" {
        assert!(by[0] > 75.0, "{name}: {s}");
    }
    assert!(
        e.completeness_oriented_pct >= e.completeness_voted_pct,
        "{name}: {s}"
    );
    assert!(
        e.completeness_voted_pct + 1.0 >= e.completeness_pct,
        "{name}: {s}"
    );
    // Phantoms (surface voxels more than 5 mm off the true surface):
    // measured 0.2 % (toy) .. 4.6 % (box) .. 19 % (cup, its inside).
    if name != "cup" {
        assert!(e.phantom_surface_pct < 6.0, "{name}: {s}");
    }
    for key in [
        "oriented_points",
        "surface_voxels",
        "solid_voxels",
        "accuracy_mm",
        "accuracy_p90_mm",
        "completeness_pct",
        "normal_error_deg",
    ] {
        assert!(s[key].is_number(), "{name}: {key} missing in {s}");
    }
}
