//! Harmonic-potential base paths on a scene's known map: the base goes
//! round the table, never through it.

mod common;

use graspbed::planning::base_path::{plan_path, OccupancyGrid};
use graspbed::scene;

#[test]
fn base_goes_round_the_table_on_the_scene_map() {
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    let radius = sc.robot.model.base_half_extents[0].hypot(sc.robot.model.base_half_extents[1]);
    let grid = OccupancyGrid::from_map(&sc.known_map(), radius);
    let goal = [1.2, 0.0]; // behind the table (it spans x 0.28..0.78)
    let path = plan_path(&grid, [-0.1, 0.0], goal).unwrap();
    assert_eq!(*path.last().unwrap(), goal);
    for p in &path {
        let (i, j) = grid.cell_of(p[0], p[1]).unwrap();
        assert!(
            !grid.is_occupied(i, j),
            "path enters the inflated table at {p:?}"
        );
    }
    let widest = path.iter().map(|p| p[1].abs()).fold(0.0, f64::max);
    assert!(
        widest > 0.4 + radius - grid.cell_m,
        "must pass beside the 0.8 m wide table: {widest}"
    );
}
