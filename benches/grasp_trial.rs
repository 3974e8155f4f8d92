//! One full grasp trial (settle, pre-grasp, approach, close, lift, hold,
//! shake) in the simulator, per catalogue object. Prints simulated steps
//! per second and the real-time factor next to criterion's timings, then
//! the box's trial against the number of foam cells per pad
//! (`[physics] pad_cells`, each pad; the default is 10 x 14), and the box
//! with the arm's mass matrix rebuilt every substep instead of every 8.
//! Target: at least 50x faster than real time on one core.

use std::path::Path;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use graspbed::{run_trial, scene, TrialOptions};

/// The foam grids the box's trial is timed with: half, the default, twice
/// and four times the cells per side.
const PAD_CELLS: [[usize; 2]; 4] = [[5, 7], [10, 14], [20, 28], [40, 56]];

/// One warm trial of `sc`: prints its steps per second and real-time
/// factor under `label`.
fn report_one(label: &str, sc: &scene::Scene) {
    let t0 = Instant::now();
    let o = run_trial(sc, &TrialOptions::default());
    let wall = t0.elapsed().as_secs_f64();
    eprintln!(
        "{label}: {} steps ({:.1} s simulated) in {:.3} s wall: {:.0} steps/s, {:.0}x real time, success {}",
        o.sim_steps,
        o.sim_time_s,
        wall,
        o.sim_steps as f64 / wall,
        o.sim_time_s / wall,
        o.success
    );
}

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut g = c.benchmark_group("grasp_trial");
    g.sample_size(10);
    for name in ["box", "cup", "bottle"] {
        let sc = scene::load(&root.join(format!("scenes/paper/{name}.toml"))).unwrap();
        // Warm the collision-shape cache (convex decomposition happens once per process).
        let _ = run_trial(&sc, &TrialOptions::default());
        report_one(name, &sc);
        g.bench_function(name, |b| {
            b.iter(|| run_trial(&sc, &TrialOptions::default()))
        });
    }
    let boxed = scene::load(&root.join("scenes/paper/box.toml")).unwrap();
    // The same trial with the arm's mass matrix rebuilt before every
    // substep (upstream rapier's behaviour), against the default shared
    // by 8 (`[physics] mass_matrix_substeps`).
    let mut every = boxed.clone();
    every.physics.mass_matrix_substeps = 1;
    report_one("box, mass matrix every substep", &every);
    g.bench_function("box_mass_matrix_every_substep", |b| {
        b.iter(|| run_trial(&every, &TrialOptions::default()))
    });
    for cells in PAD_CELLS {
        let mut sc = boxed.clone();
        sc.physics.pad_cells = cells;
        let label = format!(
            "box, pad cells {}x{} ({} a pad)",
            cells[0],
            cells[1],
            cells[0] * cells[1]
        );
        report_one(&label, &sc);
        g.bench_function(format!("box_pad_cells_{}x{}", cells[0], cells[1]), |b| {
            b.iter(|| run_trial(&sc, &TrialOptions::default()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
