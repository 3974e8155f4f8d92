//! One 640 x 480 wrist-camera frame of the box scene (draw colour + depth,
//! linearise depth, read both back), on whatever adapter the environment
//! picks (GRASPBED_BACKEND), plus the time from a cold start (new device,
//! pipelines, scene upload) to the first frame.
//! Target: at most 15 ms per frame on lavapipe.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use graspbed::render::{BodyPoses, Gpu, Renderer};
use graspbed::scene;
use graspbed::sim::SimWorld;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let sc = scene::load(&root.join("scenes/paper/box.toml")).unwrap();
    let sim = SimWorld::new(&sc).unwrap();
    let poses = BodyPoses::from_sim(&sim);

    // Cold start: device, pipelines, scene assets, first frame.
    let mut colds = Vec::new();
    for _ in 0..5 {
        let t0 = Instant::now();
        let gpu = Arc::new(Gpu::new().unwrap());
        let t_dev = t0.elapsed().as_secs_f64();
        let mut r = Renderer::new(gpu).unwrap();
        let w = r.load_scene(&sc).unwrap();
        let _ = r.wrist_frame(&w, &poses, 0).unwrap();
        colds.push((t0.elapsed().as_secs_f64(), t_dev));
    }
    colds.sort_by(|a, b| a.0.total_cmp(&b.0));
    let gpu = Arc::new(Gpu::new().unwrap());
    eprintln!(
        "adapter: {} ({}, {}; {})",
        gpu.summary.name, gpu.summary.backend, gpu.summary.device_type, gpu.summary.driver
    );
    eprintln!(
        "cold start to first frame: median {:.0} ms (device {:.0} ms), min {:.0} ms, max {:.0} ms over {} starts",
        colds[colds.len() / 2].0 * 1e3,
        colds[colds.len() / 2].1 * 1e3,
        colds[0].0 * 1e3,
        colds[colds.len() - 1].0 * 1e3,
        colds.len()
    );
    let mut r = Renderer::new(gpu).unwrap();
    let world = r.load_scene(&sc).unwrap();
    let mut g = c.benchmark_group("render");
    g.sample_size(50);
    let mut i = 0u64;
    g.bench_function("wrist_frame_640x480_colour_depth_readback", |b| {
        b.iter(|| {
            i += 1;
            r.wrist_frame(&world, &poses, i).unwrap()
        })
    });
    let ov = graspbed::sweep::overview_camera(&sc, 1280, 960);
    g.bench_function("overview_1280x960", |b| {
        b.iter(|| r.render(&world, &poses, &ov, None).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
