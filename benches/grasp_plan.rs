//! Grasp planning on the oracle voxel model of each catalogue object, with
//! the hierarchical and the flat search in the same run (paper Fig. 9).
//! Target: hierarchical at most 10 ms per object on a model of
//! 800-1500 surface voxels on one core, at least 7x faster than flat.
//! Prints points, feasible candidates, candidates evaluated per second and
//! the speed-up next to criterion's timings.

use std::path::Path;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use graspbed::model::HierarchyConfig;
use graspbed::planning::grasp_plan::{plan, PlannerConfig, RobotContext, Search};
use graspbed::scene;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut g = c.benchmark_group("grasp_plan");
    g.sample_size(20);
    let cfg = PlannerConfig::default();
    for voxel_mm in [5.0, 3.0] {
        for name in ["box", "cup", "toy", "stapler", "ornament", "bottle"] {
            let sc = scene::load(&root.join(format!("scenes/paper/{name}.toml"))).unwrap();
            let o = &sc.objects[0];
            let model = graspbed::eval::oracle_model::oracle_model(
                &o.mesh,
                &o.world_from_object,
                voxel_mm / 1000.0,
                graspbed::trial::support_height(&sc),
                HierarchyConfig::default(),
            );
            let robot = &sc.robot.model;
            let map = graspbed::trial::base_map(&sc);
            let ctx = RobotContext {
                model: robot,
                base: sc.robot.base_start,
                q_now: sc.robot.initial_joints.clone(),
                map: Some(&map),
                pads: Default::default(),
            };
            let time = |s: Search| {
                let mut best = f64::INFINITY;
                let mut last = None;
                for _ in 0..5 {
                    let t0 = Instant::now();
                    let p = plan(&model, &ctx, &cfg, s);
                    best = best.min(t0.elapsed().as_secs_f64());
                    last = Some(p);
                }
                (best, last.unwrap())
            };
            let (th, ph) = time(Search::Hierarchical);
            let (tf, pf) = time(Search::Flat);
            eprintln!(
                "{voxel_mm} mm {name}: {} surface voxels, {} feasible; hierarchical {:.2} ms ({:.0} candidates/s), flat {:.2} ms ({:.0} candidates/s): {:.1}x; best F {:.3} vs {:.3}",
                model.surface.len(),
                ph.feasible(),
                th * 1e3,
                ph.candidates as f64 / th,
                tf * 1e3,
                pf.candidates as f64 / tf,
                tf / th,
                ph.best().and_then(|b| b.f).unwrap_or(f64::NAN),
                pf.best().and_then(|b| b.f).unwrap_or(f64::NAN),
            );
            if voxel_mm == 5.0 {
                g.bench_function(format!("hierarchical_{name}_5mm"), |b| {
                    b.iter(|| plan(&model, &ctx, &cfg, Search::Hierarchical))
                });
            }
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
