//! Issue 4, stages 4-6 on rendered frames: the sparse reconstruction of
//! each catalogue object (localise, observe, track, factorise, bundle
//! adjust, sequential reconstruction, laser scale, registration), measured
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
        // Points lie on the true surface (median), the cameras follow the
        // true path. Measured (lavapipe): ATE 2.3 (box) to 12.1 mm
        // (stapler), points' median distance 1.0 to 6.4 mm.
        assert!(run.eval.points_median_mm < 10.0, "{name}: {s}");
        assert!(t.ate_mm < 20.0, "{name}: ATE {} mm", t.ate_mm);
        assert!(t.scale_error_pct.abs() < 25.0, "{name}: {s}");
        worst_ate = worst_ate.max(t.ate_mm);
        if name == "box" {
            // The target, met on the box.
            assert!(t.ate_mm < 5.0, "box ATE {} mm", t.ate_mm);
            assert!(
                t.scale_error_pct.abs() < 3.0,
                "box scale {} %",
                t.scale_error_pct
            );
        }
        // Tracking measured against the true projections. Measured: median
        // 0.8-1.2 px on box, cup, stapler, toy; 6.6 and 8.4 px on the
        // bottle and the ornament, whose windows take in more of the
        // background (19-22 % of tracks lost per frame there).
        assert!(run.eval.tracks.median_px < 12.0, "{name}: {s}");
        assert!(run.eval.tracks.lost_per_frame < 0.3, "{name}: {s}");
        if matches!(name, "box" | "cup" | "toy") {
            assert!(run.eval.tracks.median_px < 2.0, "{name}: {s}");
        }
    }
    eprintln!("worst ATE {worst_ate:.1} mm");
}

#[test]
fn the_texture_less_object_fails_with_too_few_features() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::paper_scene("box"))
        .unwrap()
        .replace(
            "catalogue = \"box\"",
            "catalogue = \"box\"\ntextured = false",
        );
    let p = common::write_scene(dir.path(), &text);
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
