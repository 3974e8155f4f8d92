//! KLT on rendered 640 x 480 observation frames (the default first
//! station's 67-frame observation of the box): one `Tracker::process` step in mid-sequence
//! (pyramid, 150 features tracked forward and backward from their motion
//! predictions, replenishing inside the pipeline's object window).
//! Target: at most 1.5 ms per frame.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use graspbed::body::observe_scene;
use graspbed::perception::klt::{KltConfig, Tracker};
use graspbed::perception::reconstruct::{object_window, own_camera_pose};
use graspbed::planning::observe::ObservationConfig;
use graspbed::scene;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let sc = scene::load(&root.join("scenes/paper/box.toml")).unwrap();
    let (_, o) = observe_scene(&sc, &ObservationConfig::default()).unwrap();
    // The window around the object, as the pipeline places it.
    let opts = graspbed::reconstruction::ReconOptions::default();
    let roi = |i: usize| {
        let c = &o.captures[i];
        own_camera_pose(&sc.robot.model, c)
            .map(|w| object_window(&c.image.intrinsics, &w, &o.plan.target, opts.window_half()))
    };
    // The tracker as it stands at frame 40 of 67 (two thirds along).
    let at = 40;
    let mut warm = Tracker::new(KltConfig::default());
    for i in 0..at {
        warm.process(i, &o.captures[i].image.gray, roi(i));
    }
    let (next, next_roi) = (&o.captures[at].image.gray, roi(at));
    let mut g = c.benchmark_group("klt");
    g.sample_size(30);
    g.bench_function("process_640x480_150_features", |b| {
        b.iter_batched(
            || warm.clone(),
            |mut t| t.process(at, next, next_roi),
            criterion::BatchSize::LargeInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
