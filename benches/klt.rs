//! KLT on rendered 640 x 480 observation frames: one `Tracker::process`
//! step (pyramid, 150 features tracked forward and backward, replenishing).
//! Target (issue 4): at most 1.5 ms per frame.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use graspbed::perception::klt::{KltConfig, Tracker};
use graspbed::perception::observe::observe;
use graspbed::planning::motion::NoObserver;
use graspbed::planning::observe::ObservationConfig;
use graspbed::render::Renderer;
use graspbed::scene;
use graspbed::sim::SimWorld;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let sc = scene::load(&root.join("scenes/paper/box.toml")).unwrap();
    let mut sim = SimWorld::new(&sc).unwrap();
    graspbed::trial::settle(&mut sim, sc.physics.settle_s, &mut NoObserver).unwrap();
    let mut r = Renderer::shared().unwrap();
    let world = r.load_scene(&sc).unwrap();
    let cfg = ObservationConfig {
        frames: 20,
        ..Default::default()
    };
    let o = observe(&sc, &mut sim, &mut r, &world, &cfg, &mut NoObserver).unwrap();
    let frames: Vec<_> = o.captures.iter().map(|c| c.image.gray.clone()).collect();
    // The window around the object, as the pipeline uses it (280 x 280).
    let roi = [180.0f32, 100.0, 460.0, 380.0];
    let mut g = c.benchmark_group("klt");
    g.sample_size(30);
    g.bench_function("process_640x480_150_features", |b| {
        b.iter_batched(
            || {
                let mut t = Tracker::new(KltConfig::default());
                t.process(0, &frames[8], Some(roi));
                t
            },
            |mut t| t.process(1, &frames[9], Some(roi)),
            criterion::BatchSize::LargeInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
