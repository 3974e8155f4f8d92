//! One full grasp trial (settle, pre-grasp, approach, close, lift, hold,
//! shake) in the simulator, per catalogue object. Prints simulated steps
//! per second and the real-time factor next to criterion's timings.
//! Target: at least 50x faster than real time on one core.

use std::path::Path;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use graspbed::{run_trial, scene, TrialOptions};

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut g = c.benchmark_group("grasp_trial");
    g.sample_size(10);
    for name in ["box", "cup", "bottle"] {
        let sc = scene::load(&root.join(format!("scenes/paper/{name}.toml"))).unwrap();
        // Warm the collision-shape cache (convex decomposition happens once per process).
        let _ = run_trial(&sc, &TrialOptions::default());
        let t0 = Instant::now();
        let o = run_trial(&sc, &TrialOptions::default());
        let wall = t0.elapsed().as_secs_f64();
        eprintln!(
            "{name}: {} steps ({:.1} s simulated) in {:.3} s wall: {:.0} steps/s, {:.0}x real time, success {}",
            o.sim_steps,
            o.sim_time_s,
            wall,
            o.sim_steps as f64 / wall,
            o.sim_time_s / wall,
            o.success
        );
        g.bench_function(name, |b| {
            b.iter(|| run_trial(&sc, &TrialOptions::default()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
