//! Grasp planning (F1 + F2 + F3, flat and hierarchical search,
//! base placement) on the oracle voxel model, and what the scores mean when
//! the grasps are executed in the simulator.

mod common;

use graspbed::eval::judge::{Judge, JudgeCriteria};
use graspbed::math::{Point3, Vec3};
use graspbed::model::HierarchyConfig;
use graspbed::planning::grasp_plan::{plan, Plan, PlannerConfig, RobotContext, Search};
use graspbed::planning::motion::execute_grasp;
use graspbed::scene::{self, Scene};
use graspbed::sim::SimWorld;
use graspbed::{run_trial, TrialOptions};

/// Plans on the oracle model of the scene's first object at its declared
/// pose (the planner sees only the voxel model, the robot model, the base
/// pose and the map).
fn plan_scene(sc: &Scene, search: Search) -> (graspbed::model::VoxelModel, Plan) {
    plan_scene_at(sc, search, 0.003)
}

fn plan_scene_at(sc: &Scene, search: Search, voxel_m: f64) -> (graspbed::model::VoxelModel, Plan) {
    let o = &sc.objects[0];
    let model = graspbed::eval::oracle_model::oracle_model(
        &o.mesh,
        &o.world_from_object,
        voxel_m,
        graspbed::trial::support_height(sc),
        HierarchyConfig::default(),
    );
    let p = plan_on(sc, &model, &PlannerConfig::default(), search);
    (model, p)
}

fn scene_with(dir: &std::path::Path, object: &str) -> Scene {
    let p = common::write_scene(dir, &format!("seed = 1\n{}\n{object}\n", common::TABLE));
    scene::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn a_box_is_grasped_across_parallel_faces_near_its_middle() {
    let sc = scene::load(&common::paper_scene("box")).unwrap();
    let (_, p) = plan_scene(&sc, Search::Hierarchical);
    let b = p.best().expect("a feasible grasp");
    let r = sc.objects[0].world_from_object.rotation;
    let (bx, by) = (r * Vec3::x(), r * Vec3::y());
    let a = Vec3::from(b.closing_axis);
    let across = a.dot(&bx).abs().max(a.dot(&by).abs());
    assert!(
        across > 0.97,
        "closing axis {a:?} is not along a face normal"
    );
    let c = sc.objects[0].world_from_object.translation.vector;
    let off = ((b.position_m[0] - c.x).powi(2) + (b.position_m[1] - c.y).powi(2)).sqrt();
    assert!(
        off < 0.012,
        "grasp {off:.3} m from the box's vertical centre line"
    );
    // Corner grasps exist in the candidate set and score worse.
    let corner = p
        .ranked
        .iter()
        .filter(|k| {
            let d = ((k.position_m[0] - c.x).powi(2) + (k.position_m[1] - c.y).powi(2)).sqrt();
            d > 0.03
        })
        .map(|k| k.f.unwrap_or(k.f_lower))
        .fold(f64::INFINITY, f64::min);
    assert!(
        corner > b.f.unwrap(),
        "an off-centre grasp scores {corner} <= best"
    );
}

#[test]
fn a_cylinder_is_grasped_across_its_diameter_away_from_its_ends() {
    let dir = tempfile::tempdir().unwrap();
    let (r, h) = (0.025, 0.12);
    let mesh = graspbed::scene::shapes::lathe(
        &[(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)],
        48,
        [0.0, 0.0, 1.0, 1.0],
    );
    mesh.write_obj(&dir.path().join("cyl.obj"), None).unwrap();
    let sc = scene_with(
        dir.path(),
        "[[objects]]\nname = \"cyl\"\nmesh = \"cyl.obj\"\nmass_kg = 0.2\nposition = [0.45, 0.02, 0.3]\n",
    );
    let (_, p) = plan_scene(&sc, Search::Hierarchical);
    let b = p.best().expect("a feasible grasp");
    let axis_xy = Point3::new(0.45, 0.02, 0.0);
    // The closing line passes through the cylinder's axis.
    let pos = Vec3::from(b.position_m);
    let a = Vec3::from(b.closing_axis);
    let rel = Vec3::new(pos.x - axis_xy.x, pos.y - axis_xy.y, 0.0);
    let miss = (rel - a * rel.dot(&a)).norm();
    assert!(miss < 0.004, "closing line {miss:.4} m from the axis");
    assert!((b.width_m - 2.0 * r).abs() < 0.004, "width {}", b.width_m);
    // Away from the ends: the pads sit between 15 % and 85 % of the height.
    let z = b.position_m[2] - 0.3;
    assert!(z > 0.15 * h && z < 0.85 * h, "grasp at {z:.3} m of {h} m");
}

/// Executes one grasp in a freshly settled world and judges it.
fn execute(sc: &Scene, g: &graspbed::planning::Grasp) -> graspbed::Outcome {
    let sim = SimWorld::new(sc).unwrap();
    let judge = Judge::new(0, JudgeCriteria::default());
    let mut robot = graspbed::body::SimRobot::new(sim, None, sc.seed, judge);
    robot.settle(sc.physics.settle_s).unwrap();
    let rep = execute_grasp(&mut robot, g, &sc.trial, None).unwrap();
    assert!(rep.reach_failure.is_none(), "{:?}", rep.reach_failure);
    let (lift, shake, failure) = robot.monitor.verdict();
    graspbed::Outcome {
        success: failure.is_none(),
        failure,
        lift,
        shake,
        ..Default::default()
    }
}

#[test]
fn a_long_bar_is_best_held_at_its_centre_and_end_grasps_score_and_do_worse() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::bar_scene(dir.path(), "");
    let sc = scene::load(&p).unwrap();
    let (_, plan) = plan_scene(&sc, Search::Flat);
    let c = sc.objects[0].world_from_object.translation.vector;
    let along = sc.objects[0].world_from_object.rotation * Vec3::x();
    let offset =
        |k: &graspbed::planning::grasp_plan::Candidate| (Vec3::from(k.position_m) - c).dot(&along);
    let best = plan.best().expect("a feasible grasp");
    assert!(
        offset(best).abs() < 0.02,
        "best grasp {:.3} m from the centre",
        offset(best)
    );
    // F2 grows towards the ends.
    let m_at = |lo: f64, hi: f64| {
        let v: Vec<f64> = plan
            .ranked
            .iter()
            .filter(|k| (lo..hi).contains(&offset(k).abs()))
            .map(|k| k.m)
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let (m_mid, m_end) = (m_at(0.0, 0.03), m_at(0.09, 0.15));
    assert!(
        m_end > 3.0 * m_mid.max(0.01),
        "M centre {m_mid:.3} vs ends {m_end:.3}"
    );
    // Executed, the centre holds and an end grasp does not.
    let end = plan
        .ranked
        .iter()
        .filter(|k| offset(k).abs() > 0.115 && k.f.is_some())
        .min_by(|a, b| a.f.unwrap().total_cmp(&b.f.unwrap()))
        .or_else(|| {
            // None was reached by the branch and bound: the best top-down
            // one (an orientation the arm takes over the table).
            plan.ranked
                .iter()
                .filter(|k| offset(k).abs() > 0.115 && k.approach[2] < -0.95)
                .min_by(|a, b| a.f_lower.total_cmp(&b.f_lower))
        })
        .expect("an end candidate");
    assert!(end.f.unwrap_or(end.f_lower) > best.f.unwrap());
    // F5: the weight's lever about the closing axis takes the pads'
    // torsional friction at an end, hardly at the centre.
    assert!(
        best.load_factor < 1.5 && end.load_factor > 3.0,
        "load factor centre {:.2}, end {:.2}",
        best.load_factor,
        end.load_factor
    );
    let g = |k: &graspbed::planning::grasp_plan::Candidate| {
        if k.flipped {
            k.grasp.flipped()
        } else {
            k.grasp
        }
    };
    let at_centre = execute(&sc, &g(best));
    let at_end = execute(&sc, &g(end));
    assert!(at_centre.success, "centre: {:?}", at_centre.failure);
    assert!(
        !at_end.success,
        "end grasp at {:.3} m held: {:?}",
        offset(end),
        at_end.lift
    );
}

#[test]
fn the_cup_is_grasped_on_the_side_without_the_handle() {
    let sc = scene::load(&common::paper_scene("cup")).unwrap();
    let (model, p) = plan_scene(&sc, Search::Hierarchical);
    let o = &sc.objects[0];
    // The handle: the part of the true mesh beyond the cup's 40 mm radius.
    let handle: Vec<Point3> = o
        .mesh
        .positions
        .iter()
        .filter(|q| q.x.hypot(q.y) > 0.043)
        .map(|q| o.world_from_object * q)
        .collect();
    assert!(!handle.is_empty());
    let axis = o.world_from_object.translation.vector;
    let hc = handle.iter().map(|q| q.coords).sum::<Vec3>() / handle.len() as f64;
    let hdir = Vec3::new(hc.x - axis.x, hc.y - axis.y, 0.0).normalize();
    let angle = |q: &Vec3| {
        let d = Vec3::new(q.x - axis.x, q.y - axis.y, 0.0).normalize();
        d.dot(&hdir).clamp(-1.0, 1.0).acos()
    };
    // A pad touches the handle side when its footprint (half its width, seen
    // from the cup's axis) overlaps the handle's angular extent.
    let handle_half = handle.iter().map(|q| angle(&q.coords)).fold(0.0, f64::max);
    let pad_half = (sc.robot.model.gripper.pad_width_m / 2.0 / 0.04).asin();
    let near_handle = |k: &graspbed::planning::grasp_plan::Candidate| {
        let pos = Vec3::from(k.position_m);
        let a = Vec3::from(k.closing_axis);
        [pos - a * (k.width_m / 2.0), pos + a * (k.width_m / 2.0)]
            .iter()
            .any(|q| angle(q) < handle_half + pad_half)
    };
    eprintln!(
        "handle spans +-{:.0} deg, pad +-{:.0} deg",
        handle_half.to_degrees(),
        pad_half.to_degrees()
    );
    let best = p.best().expect("a feasible grasp");
    assert!(!near_handle(best), "the best grasp touches the handle side");
    // The handle side is worse: far fewer of its candidates are feasible
    // (the handle is in the pads' and fingers' way).
    let rate = |near: bool| {
        let feasible = p.ranked.iter().filter(|k| near_handle(k) == near).count() as f64;
        let rejected = p
            .rejected_candidates
            .iter()
            .filter(|k| near_handle(k) == near)
            .count() as f64;
        feasible / (feasible + rejected).max(1.0)
    };
    let (r_near, r_away) = (rate(true), rate(false));
    eprintln!(
        "feasible: {:.1} % on the handle side, {:.1} % elsewhere",
        r_near * 100.0,
        r_away * 100.0
    );
    assert!(
        r_near < 0.7 * r_away,
        "handle side {r_near:.3} vs elsewhere {r_away:.3}"
    );
    assert!(model.surface.len() > 500);
}

#[test]
fn flat_and_hierarchical_search_agree_on_the_best_score() {
    // Tolerance: the hierarchical best F within 5 % of the flat best F, at
    // 3 mm and at 5 mm (the benchmark's 800-1500 surface voxels). Measured:
    // equal on all six (the toy's 5 mm best, 3.36, sits in a group whose
    // representative is blocked by the support; the stapler's, in a wall
    // top that only a shifted C grid holds in a group).
    for (voxel_m, name) in ["box", "cup", "toy", "stapler", "ornament", "bottle"]
        .iter()
        .flat_map(|n| [(0.003, *n), (0.005, *n)])
    {
        let sc = scene::load(&common::paper_scene(name)).unwrap();
        // At 5 mm, what `graspbed plan --voxel-mm 5` and the bench plan:
        // the oracle model of the settled object, from where the robot
        // stands after settling.
        let (model, h, f) = if voxel_m == 0.005 {
            let c =
                graspbed::trial::compare_planners(&sc, voxel_m, &PlannerConfig::default()).unwrap();
            (c.model, c.hierarchical, c.flat)
        } else {
            let (model, h) = plan_scene_at(&sc, Search::Hierarchical, voxel_m);
            (model, h, plan_scene_at(&sc, Search::Flat, voxel_m).1)
        };
        let (fh, ff) = (h.best().unwrap().f.unwrap(), f.best().unwrap().f.unwrap());
        let in_c = model
            .level_c
            .iter()
            .any(|c| c.members.contains(&(f.best().unwrap().p1 as u32)));
        let tolerance = 1.05;
        assert!(
            fh <= ff * tolerance + 1e-9,
            "{name} at {voxel_m} m: hierarchical F {fh} vs flat {ff} (flat best in C: {in_c})"
        );
        assert!(
            ff <= fh + 1e-9,
            "{name}: flat must be at least as good: {ff} vs {fh}"
        );
        assert!(
            h.p1_visited * 4 < f.p1_visited,
            "{name}: hierarchical visited {} P1 of the flat search's {}",
            h.p1_visited,
            f.p1_visited
        );
        // Work: candidates evaluated, at least 5x fewer (the benchmark's
        // time ratio is measured by `graspbed bench` and `graspbed plan`).
        assert!(
            h.candidates * 5 < f.candidates,
            "{name} at {voxel_m} m: hierarchical {} candidates of the flat search's {}",
            h.candidates,
            f.candidates
        );
        eprintln!(
            "{name} at {voxel_m} m: F hierarchical {fh:.3} flat {ff:.3}; P1 visited {} vs {}; candidates {} vs {}",
            h.p1_visited, f.p1_visited, h.candidates, f.candidates
        );
    }
}

#[test]
fn the_hierarchical_search_evaluates_each_rotation_once_and_refined_p1_fully() {
    // Stage 1 evaluates representatives at the coarse rotations only; a
    // refined group's members, representatives included, get the rest.
    // No (P1, rotation) may be evaluated twice, and every P1 that the
    // hierarchical search took further than stage 1 has exactly the flat
    // search's candidates. A rotation is told apart by its closing axis
    // too (P1's normal or that levelled, `levelled_axis_max_deg`).
    let sc = scene::load(&common::paper_scene("toy")).unwrap();
    let (_, h) = plan_scene_at(&sc, Search::Hierarchical, 0.005);
    let (_, f) = plan_scene_at(&sc, Search::Flat, 0.005);
    let key = |c: &graspbed::planning::grasp_plan::Candidate| {
        (c.p1, (c.levelled, (c.rotation_deg * 1e6) as i64))
    };
    let all = |p: &Plan| -> Vec<_> {
        p.ranked
            .iter()
            .chain(p.rejected_candidates.iter())
            .map(key)
            .collect()
    };
    let hk = all(&h);
    let unique: std::collections::BTreeSet<_> = hk.iter().copied().collect();
    assert_eq!(unique.len(), hk.len(), "a (P1, rotation) evaluated twice");
    let per_p1 = |keys: &[(usize, (bool, i64))]| {
        let mut m: std::collections::BTreeMap<usize, Vec<(bool, i64)>> = Default::default();
        for &(p, r) in keys {
            m.entry(p).or_default().push(r);
        }
        for v in m.values_mut() {
            v.sort_unstable();
        }
        m
    };
    let (hp, fp) = (per_p1(&hk), per_p1(&all(&f)));
    let full = fp.values().map(Vec::len).max().unwrap();
    let (mut coarse, mut refined) = (0, 0);
    for (p1, rots) in &hp {
        let flat = &fp[p1];
        if rots.len() == flat.len() {
            assert_eq!(rots, flat, "P1 {p1}");
            refined += 1;
        } else {
            assert!(rots.iter().all(|r| flat.contains(r)), "P1 {p1}");
            assert!(
                rots.len() * 2 < full,
                "P1 {p1}: {} of {full} rotations",
                rots.len()
            );
            coarse += 1;
        }
    }
    assert!(
        coarse > 20 && refined > 20,
        "coarse {coarse}, refined {refined}"
    );
}

#[test]
fn rejections_are_counted_by_reason_and_the_plan_is_deterministic() {
    let sc = scene::load(&common::paper_scene("stapler")).unwrap();
    let (_, a) = plan_scene(&sc, Search::Hierarchical);
    let (_, b) = plan_scene(&sc, Search::Hierarchical);
    assert_eq!(
        serde_json::to_string(&a.ranked).unwrap(),
        serde_json::to_string(&b.ranked).unwrap()
    );
    let rejected: usize = a.rejected.values().sum();
    assert_eq!(rejected + a.ranked.len(), a.candidates);
    for k in ["too_wide", "collision_support"] {
        assert!(
            a.rejected.get(k).copied().unwrap_or(0) > 0,
            "no '{k}' rejections: {:?}",
            a.rejected
        );
    }
    for c in &a.ranked {
        assert!(c.width_m + 0.01 <= sc.robot.model.gripper.max_opening_m + 1e-9);
        assert!(c.s_pads.iter().all(|s| *s > 0));
    }
}

#[test]
fn an_object_out_of_reach_makes_the_base_move_then_the_grasp_lifts() {
    let text = std::fs::read_to_string(common::paper_scene("box"))
        .unwrap()
        .replace(
            "base_pose = [0.0, 0.0, 0.0]",
            "base_pose = [-0.45, 0.35, 30.0]",
        );
    let dir = tempfile::tempdir().unwrap();
    let p = common::write_scene(dir.path(), &text);
    let sc = scene::load(&p).unwrap();
    let (_, plan) = plan_scene(&sc, Search::Hierarchical);
    let best = plan.best().expect("reachable after a base move");
    assert!(best.f3.unwrap() > 0.0 && best.base.is_some(), "{best:?}");
    let o = run_trial(&sc, &TrialOptions::default());
    assert!(o.success, "{}", o.to_json_line());
    let ps = o.plan.as_ref().unwrap();
    assert!(ps.base_moved_m > 0.2, "base moved {} m", ps.base_moved_m);
}

#[test]
fn the_outcome_line_carries_the_plan_for_both_searches() {
    for search in [Search::Hierarchical, Search::Flat] {
        let o = run_trial(
            &scene::load(&common::paper_scene("box")).unwrap(),
            &TrialOptions {
                planner: search,
                ..Default::default()
            },
        );
        assert!(o.success, "{}", o.to_json_line());
        let v: serde_json::Value = serde_json::from_str(&o.to_json_line()).unwrap();
        assert_eq!(v["planner"], search.name());
        let plan = &v["plan"];
        assert!(plan["candidates"].as_u64().unwrap() > 100);
        assert!(plan["rejected"].as_object().unwrap().len() >= 2);
        for k in ["f1", "f2", "f3", "f", "width_m"] {
            assert!(plan["best"][k].is_number(), "best.{k} missing: {plan}");
        }
        assert!(plan["planning_ms"].as_f64().unwrap() > 0.0);
        assert_eq!(plan["search"], search.name());
        // The executed grasp's terms: the best's, when the best was
        // executed.
        let executed = &plan["executed_terms"];
        if plan["executed_rank"] == 0 {
            for k in ["f1", "f2", "f4", "f6", "s", "m", "squeeze_deg"] {
                assert_eq!(executed[k], plan["best"][k], "executed_terms.{k}: {plan}");
            }
        } else {
            assert!(executed["f1"].is_number(), "{plan}");
        }
    }
}

#[test]
fn the_voxel_model_of_a_mesh_has_a_hierarchy_whose_c_voxels_know_their_a_voxels() {
    let sc = scene::load(&common::paper_scene("ornament")).unwrap();
    let (m, _) = plan_scene(&sc, Search::Hierarchical);
    assert!(!m.level_b.is_empty() && !m.level_c.is_empty());
    assert!(m.level_c.len() < m.level_b.len() && m.level_b.len() < m.surface.len());
    let w = m.hierarchy.w as i32;
    let [ob, oc] = m.hierarchy_offsets;
    assert!(
        ob.iter().chain(&oc).all(|o| (0..w).contains(o)),
        "{ob:?} {oc:?}"
    );
    for c in &m.level_c {
        for &a in &c.members {
            let idx = m.surface[a as usize].index;
            let b = [0, 1, 2].map(|k| (idx[k] + ob[k]).div_euclid(w));
            let cc = [0, 1, 2].map(|k| (b[k] + oc[k]).div_euclid(w));
            assert_eq!(cc, c.index);
            assert_eq!(m.level_c_cell(idx), c.index);
        }
    }
    for b in &m.level_b {
        for &a in &b.members {
            assert_eq!(m.level_b_cell(m.surface[a as usize].index), b.index);
        }
    }
}

/// A 20 mm high box and a 40 mm sphere: the 36 mm pads would reach into
/// the table if centred on the contact, so the hand slides back along its
/// approach until the fingertips clear the support. Both get feasible
/// grasps on the true model with the fingertips above the table, and both
/// lift (with rigid pads the hand had ended 20-odd mm inside the sphere;
/// the foam pads and 16 solver iterations hold it with none).
#[test]
fn low_objects_get_grasps_with_the_fingertips_clear_of_the_table() {
    let dir = tempfile::tempdir().unwrap();
    let low_box = graspbed::mesh::shapes::box_mesh([0.06, 0.04, 0.02]);
    low_box
        .write_obj(&dir.path().join("low_box.obj"), None)
        .unwrap();
    let sphere = graspbed::mesh::shapes::ellipsoid([0.0; 3], [0.02; 3], 48, [0.0, 0.0, 1.0, 1.0]);
    sphere
        .write_obj(&dir.path().join("sphere.obj"), None)
        .unwrap();
    for (file, z) in [("low_box.obj", 0.3105), ("sphere.obj", 0.3205)] {
        let text = format!(
            "seed = 1\n{}\n[[objects]]\nname = \"low\"\nmesh = \"{file}\"\nmass_kg = 0.08\nfriction = 0.8\nposition = [0.45, 0.0, {z}]\nrpy_deg = [0.0, 0.0, 15.0]\n",
            common::TABLE
        );
        let path = common::write_scene(dir.path(), &text);
        let sc = graspbed::scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let out = graspbed::run_trial(
            &sc,
            &graspbed::TrialOptions {
                model: graspbed::ModelSource::Oracle,
                ..Default::default()
            },
        );
        eprintln!("{file}: {}", out.to_json_line());
        assert!(out.error.is_none(), "{file}: {:?}", out.error);
        assert_ne!(
            out.failure_stage.as_deref(),
            Some("plan"),
            "{file}: {:?}",
            out.failure
        );
        // The fingertips (half the bundled 36 mm pad beyond the tcp along
        // the approach) stayed above the 0.30 m table top.
        let g = out.grasp.as_ref().expect("an executed grasp");
        let tip_z = g.position_m[2] + g.approach[2] * 0.018;
        assert!(tip_z > 0.30, "{file}: fingertips at z = {tip_z:.4} m");
        assert!(out.success, "{file}: {:?}", out.failure);
    }
}

/// The generated ring concave_13 (76 x 76 x 12 mm, a rounded 12 mm tube):
/// at 3 mm voxels no surface voxel lies on the tube's equator, so every P1
/// normal tilts 14 deg or more, and a closing axis along it lowers one
/// finger into the table. With the levelled closing axis the true model
/// gets feasible grasps, the best levelled; without it, none.
#[test]
fn a_low_rounded_ring_gets_grasps_with_a_levelled_closing_axis() {
    // The oracle model of the settled ring, from where the robot stands
    // after settling (what `graspbed plan` plans on).
    let sc = scene::load(&common::root().join("scenes/objects/scenes/concave_13.toml")).unwrap();
    let plan = |cfg: &PlannerConfig| {
        graspbed::trial::compare_planners(&sc, 0.003, cfg)
            .unwrap()
            .flat
    };
    let levelled = plan(&PlannerConfig::default());
    let n_levelled = levelled.ranked.iter().filter(|c| c.levelled).count();
    eprintln!(
        "feasible {} ({n_levelled} levelled), rejected {:?}",
        levelled.feasible(),
        levelled.rejected
    );
    assert!(n_levelled > 0, "{:?}", levelled.rejected);
    let best = levelled.best().unwrap();
    assert!(best.closing_axis[2].abs() < 1e-9, "{:?}", best.closing_axis);
    let normal_only = plan(&PlannerConfig {
        levelled_axis_max_deg: 0.0,
        normal_fallback_deg: 0.0,
        ..PlannerConfig::default()
    });
    eprintln!("without: {:?}", normal_only.rejected);
    assert_eq!(normal_only.feasible(), 0, "{:?}", normal_only.rejected);
    assert!(normal_only.candidates > 10_000);
}

#[test]
fn pressed_foam_leaves_at_least_the_bands_grasps_feasible() {
    use graspbed::planning::grasp_plan::ContactArea;
    // The paper's toy (an ellipsoid body), bottle (a cylinder) and box:
    // the foam pressed at 15 N leaves at least as many grasps feasible as
    // the paper's 2 mm band (measured: toy 5273 against 4121, bottle
    // 20702 against 19271, box 9117 against 9076).
    for name in ["toy", "bottle", "box"] {
        let sc = scene::load(&common::paper_scene(name)).unwrap();
        let o = &sc.objects[0];
        let model = graspbed::eval::oracle_model::oracle_model(
            &o.mesh,
            &o.world_from_object,
            0.003,
            graspbed::trial::support_height(&sc),
            HierarchyConfig::default(),
        );
        let s = |area| {
            let cfg = PlannerConfig {
                contact_area: area,
                ..PlannerConfig::default()
            };
            let p = plan_on(&sc, &model, &cfg, Search::Flat);
            (p.feasible(), p.best().map(|c| c.s_pads))
        };
        let (band_ok, _) = s(ContactArea::Band);
        let (foam_ok, _) = s(ContactArea::Foam);
        assert!(
            foam_ok >= band_ok,
            "{name}: feasible {foam_ok} vs {band_ok}"
        );
    }
}

/// The mean distance from the centre of an evenly pressed `a` x `b`
/// rectangle, m: d / 6 + a^2 / (12 b) ln((b + d) / a) + b^2 / (12 a)
/// ln((a + d) / b), d its diagonal (0.3826 of a square's side).
fn rectangle_mean_radius(a: f64, b: f64) -> f64 {
    let d = a.hypot(b);
    d / 6.0 + a * a / (12.0 * b) * ((b + d) / a).ln() + b * b / (12.0 * a) * ((a + d) / b).ln()
}

#[test]
fn the_load_factor_is_the_weights_lever_over_the_pads_torsion_radius() {
    // The two-way box's candidates (feasible or not) whose pads lie flat
    // on a side in full: the foam presses evenly over the pad, its
    // torsion radius is the pad rectangle's mean radius r, and lambda =
    // sqrt(1 + (d / r)^2), d the box centre's horizontal lever about the
    // closing axis through the tcp (the centre of pressure of a full
    // pad). Measured within 1.1 % on levers of 4.8-9.6 mm.
    let dir = tempfile::tempdir().unwrap();
    let (sc, _, plan, _) = two_way_box_planned(dir.path());
    let g = &sc.robot.model.gripper;
    assert!((rectangle_mean_radius(1.0, 1.0) - 0.3826).abs() < 1e-4);
    let r = rectangle_mean_radius(g.pad_width_m, g.pad_length_m);
    let voxel = 0.003;
    let full = g.pad_width_m * g.pad_length_m / (voxel * voxel);
    let centre = sc.objects[0].world_from_object.translation.vector;
    let (mut checked, mut longest) = (0, 0.0f64);
    for c in plan
        .ranked
        .iter()
        .chain(&plan.rejected_candidates)
        .filter(|c| c.s_pads.iter().all(|&s| s as f64 >= 0.97 * full))
    {
        let a = closing_axis(c);
        let lever = (centre - Vec3::from(c.position_m))
            .dot(&Vec3::z().cross(&a))
            .abs();
        let want = (1.0 + (lever / r).powi(2)).sqrt();
        assert!(
            (c.load_factor - want).abs() <= 0.02 * want,
            "lever {lever:.4} m: lambda {:.3}, want {want:.3}",
            c.load_factor
        );
        let excess = c.load_factor - 1.0;
        let f5 = if excess < 0.1 {
            0.0
        } else {
            excess.exp() - 1.0
        };
        assert!(
            (c.f5 - f5).abs() < 1e-12,
            "f5 {} at lambda {}",
            c.f5,
            c.load_factor
        );
        checked += 1;
        longest = longest.max(lever);
    }
    assert!(
        checked >= 10,
        "{checked} grasps with both pads flat in full"
    );
    assert!(longest > 0.008, "longest lever {longest:.4} m");
}

/// A 60 x 50 x 50 mm box on the table, turned 20 deg: both pairs of
/// sides fit the gripper. Its oracle model and the robot's context.
fn two_way_box(dir: &std::path::Path) -> Scene {
    graspbed::mesh::shapes::box_mesh([0.06, 0.05, 0.05])
        .write_obj(&dir.join("two_way.obj"), None)
        .unwrap();
    scene_with(
        dir,
        "[[objects]]\nname = \"box\"\nmesh = \"two_way.obj\"\nmass_kg = 0.15\nposition = [0.45, 0.0, 0.325]\nrpy_deg = [0.0, 0.0, 20.0]\n",
    )
}

/// [`two_way_box`], its true model, the flat search's plan on it and
/// that plan's best grasp.
fn two_way_box_planned(
    dir: &std::path::Path,
) -> (
    Scene,
    graspbed::model::VoxelModel,
    Plan,
    graspbed::planning::grasp_plan::Candidate,
) {
    let sc = two_way_box(dir);
    let (model, plan) = plan_scene(&sc, Search::Flat);
    let best = plan.best().expect("a feasible grasp").clone();
    (sc, model, plan, best)
}

/// Plans on `model` for `sc`'s robot where it starts, with the known map.
fn plan_on(
    sc: &Scene,
    model: &graspbed::model::VoxelModel,
    cfg: &PlannerConfig,
    search: Search,
) -> Plan {
    let map = graspbed::trial::base_map(sc);
    let ctx = RobotContext {
        model: &sc.robot.model,
        base: sc.robot.base_start,
        q_now: sc.robot.initial_joints.clone(),
        map: Some(&map),
        pads: Default::default(),
    };
    plan(model, &ctx, cfg, search)
}

/// The best grasp's closing axis from finger 1 to finger 2 as planned
/// (before any flip).
fn closing_axis(c: &graspbed::planning::grasp_plan::Candidate) -> Vec3 {
    Vec3::from(c.closing_axis)
}

/// The model with every side voxel's normal (within 45 deg of
/// horizontal) tilted `deg` up from horizontal, its hierarchy rebuilt.
fn sides_tilted(model: &graspbed::model::VoxelModel, deg: f64) -> graspbed::model::VoxelModel {
    let mut m = model.clone();
    let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
    for v in &mut m.surface {
        let h = Vec3::new(v.normal.x, v.normal.y, 0.0);
        if h.norm() > std::f64::consts::FRAC_1_SQRT_2 {
            v.normal = h.normalize() * c + Vec3::z() * s;
        }
    }
    m.build_hierarchy(HierarchyConfig::default());
    m
}

#[test]
fn a_wedge_costs_its_squeeze_and_the_axis_that_splits_it_wins() {
    // The box's sides tilted 10 deg up (a wedge narrowing upwards, as a
    // visual hull bevels a box's upper walls). Along minus a side's
    // normal the closing axis is 10 deg off horizontal: flat on the near
    // side, 20 deg off the far side's normal. Levelled, it is 10 deg off
    // both. F6 = tan(theta) / tan(25 deg) of the larger angle theta ranks
    // the levelled axis first; on the true box the best grasp squeezes
    // nothing. (F6 ranks at w6 = 1; by default it is only recorded.)
    let dir = tempfile::tempdir().unwrap();
    let (sc, model, _, true_best) = two_way_box_planned(dir.path());
    assert!(true_best.squeeze_deg < 1.0, "{}", true_best.squeeze_deg);
    assert!(true_best.f6 < 0.04, "{}", true_best.f6);
    let cfg = PlannerConfig {
        w6: 1.0,
        ..PlannerConfig::default()
    };
    let tan_tol = cfg.normal_tolerance_deg.to_radians().tan();
    let tilted = sides_tilted(&model, 10.0);
    let p = plan_on(&sc, &tilted, &cfg, Search::Flat);
    let best = p.best().expect("a grasp on the wedge");
    assert!(best.closing_axis[2].abs() < 1e-9, "{:?}", best.closing_axis);
    assert!(
        (best.squeeze_deg - 10.0).abs() < 0.5,
        "{}",
        best.squeeze_deg
    );
    let f6 = |deg: f64| deg.to_radians().tan() / tan_tol;
    for c in &p.ranked {
        assert!((c.f6 - f6(c.squeeze_deg)).abs() < 1e-9);
        let sum = cfg.w1 * c.f1 + cfg.w2 * c.f2 + cfg.w4 * c.f4 + cfg.w5 * c.f5 + cfg.w6 * c.f6;
        assert!((c.f_lower - sum).abs() < 1e-9, "{} vs {sum}", c.f_lower);
    }
    let along_normal: Vec<_> = p
        .ranked
        .iter()
        .filter(|c| !c.levelled && c.closing_axis[2].abs() > 0.1)
        .collect();
    assert!(!along_normal.is_empty());
    for c in &along_normal {
        assert!(c.squeeze_deg > 18.0, "{}", c.squeeze_deg);
        assert!(c.f_lower > best.f_lower + 0.3 * cfg.w6);
    }
    // Without F6 the squeeze does not rank: the along-normal axis and the
    // levelled one tie on F1 + F2 + F4.
    let blind = plan_on(
        &sc,
        &tilted,
        &PlannerConfig {
            w6: 0.0,
            ..cfg.clone()
        },
        Search::Flat,
    );
    let b = blind.best().unwrap();
    assert!(b.f.unwrap() <= best.f.unwrap() - best.f6 + 1e-9);
}

#[test]
fn contact_normals_past_the_strict_tolerance_get_a_grasp_only_within_the_wider_one() {
    // The box's true model plans within the strict tolerance. With its
    // sides' normals tilted 28 deg up (what the visual hull gives on a
    // low rounded wall), every candidate fails the strict 25 deg, and the
    // wider 35 deg finds one; at 40 deg, past the wider tolerance too,
    // none. The levelled closing axis is allowed up to 45 deg here, so
    // that the closing line stays horizontal and only the normal test
    // decides.
    let dir = tempfile::tempdir().unwrap();
    let (sc, model, strict, _) = two_way_box_planned(dir.path());
    let cfg = PlannerConfig::default();
    assert_eq!(strict.normal_tolerance_deg, cfg.normal_tolerance_deg);
    let levelled = PlannerConfig {
        levelled_axis_max_deg: 45.0,
        ..PlannerConfig::default()
    };
    let tilted = sides_tilted(&model, 28.0);
    let off = plan_on(
        &sc,
        &tilted,
        &PlannerConfig {
            normal_fallback_deg: 0.0,
            ..levelled.clone()
        },
        Search::Flat,
    );
    assert_eq!(off.feasible(), 0, "{:?}", off.rejected);
    assert!(
        off.rejected["normals_not_perpendicular"] > 100,
        "{:?}",
        off.rejected
    );
    let wide = plan_on(&sc, &tilted, &levelled, Search::Flat);
    assert_eq!(wide.normal_tolerance_deg, cfg.normal_fallback_deg);
    let best = wide.best().expect("a grasp within the wider tolerance");
    assert!(best.closing_axis[2].abs() < 1e-9, "{:?}", best.closing_axis);
    assert!(wide.candidates > off.candidates / 2);
    let steep = plan_on(&sc, &sides_tilted(&model, 40.0), &levelled, Search::Flat);
    assert_eq!(steep.feasible(), 0, "{:?}", steep.rejected);
    assert_eq!(steep.normal_tolerance_deg, cfg.normal_fallback_deg);
}

#[test]
fn keep_out_points_move_the_fingers_off_a_part_the_model_lacks() {
    use graspbed::planning::grasp_plan::Rejection;
    // The box planned on its true model; then the same model with
    // keep-out points 15 mm beyond the two sides the fingers closed on
    // (what the visual hull gives where a photometric model missed a
    // part).
    let dir = tempfile::tempdir().unwrap();
    let (sc, mut model, _, b) = two_way_box_planned(dir.path());
    let a = closing_axis(&b);
    model.keep_out = model
        .surface
        .iter()
        .filter(|s| s.normal.dot(&a).abs() > 0.9)
        .map(|s| s.position + s.normal * 0.015)
        .collect();
    assert!(model.keep_out.len() > 50, "{}", model.keep_out.len());
    let after = plan_on(&sc, &model, &PlannerConfig::default(), Search::Flat);
    // The old best now sweeps a finger through them.
    let old = after
        .rejected_candidates
        .iter()
        .find(|c| c.p1 == b.p1 && (c.rotation_deg - b.rotation_deg).abs() < 1e-9)
        .expect("the old best among the rejected");
    assert_eq!(old.rejected, Some(Rejection::CollisionModel));
    // No feasible grasp closes across those sides any more; the other
    // pair still holds one.
    assert!(after
        .ranked
        .iter()
        .all(|c| closing_axis(c).dot(&a).abs() < 0.5));
    let best = after.best().expect("a grasp across the other sides");
    assert!(closing_axis(best).dot(&a).abs() < 0.3);
}

#[test]
fn contact_no_camera_saw_costs_f4_and_does_not_count_when_asked() {
    // The box's true model with the two sides the best grasp closed on
    // marked unseen (moved to the end of the surface, past `observed`):
    // what a photometric model's closure of its unseen side is.
    let dir = tempfile::tempdir().unwrap();
    let (sc, mut model, _, b) = two_way_box_planned(dir.path());
    assert_eq!(b.f4, 0.0, "the true model is all seen");
    let a = closing_axis(&b);
    let (seen, unseen): (Vec<_>, Vec<_>) = model
        .surface
        .iter()
        .partition(|s| s.normal.dot(&a).abs() <= 0.9);
    model.observed = seen.len();
    model.surface = seen.into_iter().chain(unseen).collect();
    model.build_hierarchy(HierarchyConfig::default());
    let along = |c: &graspbed::planning::grasp_plan::Candidate| closing_axis(c).dot(&a).abs() > 0.9;
    // Default: grasps across the unseen sides cost F4 near 1 and lose.
    let p = plan_on(&sc, &model, &PlannerConfig::default(), Search::Flat);
    let best = p.best().expect("a grasp");
    assert!(!along(best) && best.f4 < 0.1, "{:?}", best.closing_axis);
    // Those across the unseen sides hold mostly on them (the edges and
    // corners in the band are seen).
    let mut guessed: Vec<f64> = p.ranked.iter().filter(|c| along(c)).map(|c| c.f4).collect();
    assert!(!guessed.is_empty());
    let least = guessed.iter().copied().fold(f64::INFINITY, f64::min);
    let median = graspbed::math::median(&mut guessed);
    assert!(
        least > 0.5 && median > 0.9,
        "F4 least {least}, median {median}"
    );
    // Without the term they tie with the best again (F1 and F2 met).
    let p0 = plan_on(
        &sc,
        &model,
        &PlannerConfig {
            w4: 0.0,
            ..PlannerConfig::default()
        },
        Search::Flat,
    );
    let best0 = p0.best().expect("a grasp").f_lower;
    assert!(
        (best0 - b.f_lower).abs() < 1e-9,
        "{best0} against {}",
        b.f_lower
    );
    assert!(p0
        .ranked
        .iter()
        .any(|c| along(c) && (c.f_lower - best0).abs() < 1e-9));
    // Counting contact only on seen surface, none is feasible.
    let po = plan_on(
        &sc,
        &model,
        &PlannerConfig {
            observed_contact_only: true,
            ..PlannerConfig::default()
        },
        Search::Flat,
    );
    assert!(po.ranked.iter().all(|c| !along(c)));
    assert!(po.best().is_some());
}

#[test]
fn f2_weighs_the_mass_the_model_joined_from_the_hull_as_the_centre_of_mass_does() {
    // The bar's true model with the solid of its -x half removed stands
    // for a photometric model that saw one end: its own solid puts the
    // balance a quarter of the bar off the middle. Joined with the whole
    // bar (as the visual hull would give it), F2's balance and the centre
    // of mass come back to the middle, where the true model has them.
    let dir = tempfile::tempdir().unwrap();
    let p = common::bar_scene(dir.path(), "");
    let sc = scene::load(&p).unwrap();
    let (full, full_plan) = plan_scene(&sc, Search::Flat);
    let c = sc.objects[0].world_from_object.translation.vector;
    let along = sc.objects[0].world_from_object.rotation * Vec3::x();
    let offset = |p: Vec3| (p - c).dot(&along);
    let mut half = full.clone();
    half.solid.retain(|i| offset(full.centre(*i).coords) > 0.0);
    let mut joined = half.clone();
    joined.join_mass(&full);
    let m_mid = |plan: &Plan| {
        let v: Vec<f64> = plan
            .ranked
            .iter()
            .filter(|k| offset(Vec3::from(k.position_m)).abs() < 0.03)
            .map(|k| k.m)
            .collect();
        assert!(!v.is_empty(), "candidates near the middle");
        v.iter().sum::<f64>() / v.len() as f64
    };
    let cfg = PlannerConfig::default();
    let (m_full, m_half, m_joined) = (
        m_mid(&full_plan),
        m_mid(&plan_on(&sc, &half, &cfg, Search::Flat)),
        m_mid(&plan_on(&sc, &joined, &cfg, Search::Flat)),
    );
    assert!(
        m_half > 3.0 * m_full.max(0.01),
        "the half solid's M in the middle {m_half:.3} against the whole's {m_full:.3}"
    );
    assert!(
        (m_joined - m_full).abs() < 0.25 * m_half,
        "joined M in the middle {m_joined:.3}, whole {m_full:.3}, half {m_half:.3}"
    );
    let com = |m: &graspbed::model::VoxelModel| offset(m.centre_of_mass().coords);
    assert!(com(&half) > 0.05, "the half's centre {:.3} m", com(&half));
    assert!(
        com(&joined).abs() < 0.005,
        "joined centre {:.3} m",
        com(&joined)
    );
}
