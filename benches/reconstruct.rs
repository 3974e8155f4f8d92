//! Sparse reconstruction on the synthetic 134-frame sequence (600 surface
//! points on a box, 0.3 px track noise; no rendering), side by side with
//! the paper's figures (Pentium M 2 GHz). Targets:
//! factorisation + BA on the first 10 frames <= 10 ms (paper 300 ms);
//! sequential step <= 2 ms per frame (paper 30 ms); whole sparse
//! reconstruction of 134 frames <= 0.5 s.

use criterion::{criterion_group, criterion_main, Criterion};
use graspbed::perception::reconstruct::{reconstruct, ReconstructConfig};
use graspbed::perception::synthetic::sequence;

fn bench(c: &mut Criterion) {
    let seq = sequence(7, 0.3);
    let input = seq.input();
    let cfg = ReconstructConfig::default();
    // The initial reconstruction alone: the factorisation frames only.
    let mut init_only = input.clone();
    init_only.frames = 28;
    let init_cfg = ReconstructConfig {
        window_every: 0,
        global_ba: false,
        ..cfg
    };
    let m = reconstruct(&input, &cfg);
    let r = &m.report;
    eprintln!(
        "stage timings (one run): initial (factorisation + BA, 10 frames) {:.1} ms [paper 300 ms, target 10 ms]; sequential {:.2} ms/frame over {} frames incl. windowed BA [paper 30 ms, target 2 ms]; global BA {:.1} ms; whole {:.1} ms [target 500 ms]",
        r.init_ms,
        r.sequential_ms / r.sequential_frames.max(1) as f64,
        r.sequential_frames,
        r.global_ms,
        r.total_ms
    );
    let mut g = c.benchmark_group("reconstruct");
    g.sample_size(10);
    g.bench_function("initial_10_frames_plus_18_sequential", |b| {
        b.iter(|| reconstruct(&init_only, &init_cfg))
    });
    g.bench_function("whole_134_frames", |b| b.iter(|| reconstruct(&input, &cfg)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
