//! The simulated URG-04LX and localising the target with
//! it. The localiser reads the scan, the robot's odometry, its own model
//! and the known map; the checks compare with simulator truth.

mod common;

use graspbed::perception::localise::{localise, LocaliseConfig, Localised};
use graspbed::scene;
use graspbed::sim::lrf::LaserSpec;
use graspbed::sim::SimWorld;

fn settled(path: &std::path::Path) -> (scene::Scene, SimWorld) {
    let sc = scene::load(path).unwrap_or_else(|e| panic!("{e}"));
    let sim = SimWorld::new(&sc).unwrap();
    let mut robot = graspbed::body::SimRobot::new(sim, None, sc.seed, graspbed::truth::NoMonitor);
    robot.settle(sc.physics.settle_s).unwrap();
    (sc, robot.into_parts().0)
}

fn robot_laser_pose(
    sc: &scene::Scene,
    sim: &SimWorld,
) -> (graspbed::math::Iso3, graspbed::math::Iso3) {
    let world_from_base = sim.odometry().to_iso3();
    (
        world_from_base * sc.robot.model.base_from_laser,
        world_from_base,
    )
}

#[test]
fn the_laser_finds_every_catalogue_object_and_its_range() {
    let spec = LaserSpec::default();
    for name in ["box", "cup", "toy", "stapler", "ornament", "bottle"] {
        let (sc, sim) = settled(&common::paper_scene(name));
        let scan = sim.laser_scan(&spec, sc.seed, 0);
        assert_eq!(scan.ranges_m.len(), 683);
        let (wl, wb) = robot_laser_pose(&sc, &sim);
        let rough = sc.objects[0].world_from_object.translation.vector;
        let r = localise(
            &scan,
            &wl,
            &wb,
            &sc.tables,
            [rough.x, rough.y],
            &LocaliseConfig::default(),
        );
        let Localised::Found {
            centre_xy,
            surface_range_m,
            beams,
            ..
        } = &r
        else {
            panic!("{name}: {r:?}");
        };
        // Truth: the object's volume centroid, and the noise-free range of
        // the same beams.
        let pose = sim.truth_object_pose(0);
        let c = pose * graspbed::eval::oracle::centroid(&sc.objects[0].mesh);
        let err = (centre_xy[0] - c.x).hypot(centre_xy[1] - c.y);
        let clean = sim.laser_scan(
            &LaserSpec {
                noise_m: 0.0,
                ..spec
            },
            sc.seed,
            0,
        );
        let r_clean = localise(
            &clean,
            &wl,
            &wb,
            &sc.tables,
            [rough.x, rough.y],
            &LocaliseConfig::default(),
        );
        let Localised::Found {
            surface_range_m: range_truth,
            ..
        } = r_clean
        else {
            panic!("{name}: noise-free scan lost the object");
        };
        eprintln!(
            "{name}: {beams} beams, centre error {:.1} mm, range {:.4} m vs {:.4} m noise-free",
            err * 1e3,
            surface_range_m,
            range_truth
        );
        assert!(*beams >= 5, "{name}: {beams} beams");
        // One scan sees only the front: the centre is a rough estimate
        // (half the visible extent behind it; a long object seen end-on is
        // deeper than that), the range is the precise output.
        assert!(err < 0.05, "{name}: centre {:.1} mm off", err * 1e3);
        assert!(
            (surface_range_m - range_truth).abs() < 0.012,
            "{name}: range {surface_range_m} vs {range_truth}"
        );
    }
}

#[test]
fn nothing_at_the_given_position_is_a_clear_status() {
    let (sc, sim) = settled(&common::paper_scene("box"));
    let scan = sim.laser_scan(&LaserSpec::default(), 1, 0);
    let (wl, wb) = robot_laser_pose(&sc, &sim);
    // An empty spot on the table, 0.3 m to the side of the box.
    let r = localise(
        &scan,
        &wl,
        &wb,
        &sc.tables,
        [0.45, 0.30],
        &LocaliseConfig::default(),
    );
    match r {
        Localised::NotFound { reason } => assert!(reason.contains("no cluster"), "{reason}"),
        other => panic!("found something on an empty table: {other:?}"),
    }
}

#[test]
fn range_noise_is_seeded_and_about_10_mm() {
    let (sc, sim) = settled(&common::paper_scene("box"));
    let spec = LaserSpec::default();
    let a = sim.laser_scan(&spec, 7, 3);
    let b = sim.laser_scan(&spec, 7, 3);
    let c = sim.laser_scan(&spec, 7, 4);
    let clean = sim.laser_scan(
        &LaserSpec {
            noise_m: 0.0,
            ..spec
        },
        7,
        3,
    );
    assert_eq!(a, b);
    assert_ne!(a, c);
    let d: Vec<f64> = a
        .ranges_m
        .iter()
        .zip(&clean.ranges_m)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x - *y) as f64)
        .collect();
    assert!(d.len() > 5, "only {} returns", d.len());
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
    eprintln!("{} returns, noise rms {:.1} mm", d.len(), rms * 1e3);
    assert!(rms > 0.004 && rms < 0.02, "noise rms {rms}");
    assert_eq!(sc.objects.len(), 1);
}
