//! `graspbed bench`: every stage's speed on the bundled objects, in one
//! table next to its target and the paper's figure
//! (Pentium M 2.0 GHz) where the paper gives one. This is what a user runs
//! to see where the time goes on their machine; the criterion benches
//! (`benches/`) stay for development.

use std::time::Instant;

use serde::Serialize;

use crate::perception::reconstruct::{input_from_observation, reconstruct, track_observation};
use crate::reconstruction::{run_reconstruction, ReconOptions};
use crate::render::Renderer;

/// One row of the table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchRow {
    /// Stage.
    pub stage: String,
    /// Unit of the figures.
    pub unit: &'static str,
    /// Samples (objects or frames).
    pub n: usize,
    /// Median over the samples.
    pub median: f64,
    /// Smallest sample.
    pub min: f64,
    /// Largest sample.
    pub max: f64,
    /// The target (upper bound), same unit.
    pub target: Option<f64>,
    /// The paper's figure, same unit.
    pub paper: Option<f64>,
    /// median / target (<= 1: met); for the speed-up, a lower bound per
    /// object, target / min.
    pub ratio_target: Option<f64>,
    /// paper / median (the speed-up over the paper).
    pub speedup_vs_paper: Option<f64>,
    /// What is measured.
    pub note: String,
}

fn row(
    stage: &str,
    unit: &'static str,
    mut v: Vec<f64>,
    target: Option<f64>,
    paper: Option<f64>,
    note: &str,
) -> BenchRow {
    v.retain(|x| x.is_finite());
    let median = crate::math::median(&mut v);
    BenchRow {
        stage: stage.into(),
        unit,
        n: v.len(),
        median,
        min: v.first().copied().unwrap_or(f64::NAN),
        max: v.last().copied().unwrap_or(f64::NAN),
        target,
        paper,
        ratio_target: target.map(|t| median / t),
        speedup_vs_paper: paper.map(|p| p / median),
        note: note.into(),
    }
}

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// No objects were named.
    #[error("no objects to benchmark")]
    NoObjects,
    /// A bundled scene did not load.
    #[error("{0}")]
    Scene(#[from] crate::scene::SceneError),
    /// The world or renderer could not be set up.
    #[error("{0}")]
    Setup(#[from] crate::body::SetupError),
    /// A reconstruction failed to run.
    #[error("{0}")]
    Recon(#[from] crate::reconstruction::ReconError),
    /// The renderer failed.
    #[error("{0}")]
    Render(#[from] crate::render::RenderError),
    /// The world could not be built.
    #[error("{0}")]
    Sim(#[from] crate::sim::SimError),
    /// The one-thread pool could not be made.
    #[error("thread pool: {0}")]
    Pool(#[from] rayon::ThreadPoolBuildError),
}

/// The samples of every stage, one per object (or frame).
#[derive(Default)]
struct Samples {
    render_ms: Vec<f64>,
    klt: Vec<f64>,
    init: Vec<f64>,
    seq: Vec<f64>,
    global: Vec<f64>,
    sparse: Vec<f64>,
    patch_vote: Vec<f64>,
    thin_fill: Vec<f64>,
    /// Silhouettes, carving and the visual hull, ms.
    silhouette: Vec<f64>,
    observe: Vec<f64>,
    obs_plan: Vec<f64>,
    obs_capture: Vec<f64>,
    hier: Vec<f64>,
    flat: Vec<f64>,
    speedup: Vec<f64>,
    cand_per_s: Vec<f64>,
    hier3: Vec<f64>,
    flat3: Vec<f64>,
    surface5: Vec<f64>,
    /// Dense patches + voting of the first object on one thread, ms.
    patch_vote_1: Vec<f64>,
    /// The same on the default pool (all cores), ms.
    patch_vote_all: Vec<f64>,
    episode_s: f64,
    /// The texture-less first object's episodes with next-best views.
    nbv_episodes: Vec<NbvEpisode>,
}

/// One full episode with stations chosen by next-best view.
struct NbvEpisode {
    /// The station budget.
    budget: usize,
    /// Stations observed.
    observed: usize,
    /// Wall time, s.
    wall_s: f64,
    /// Lifted and held.
    lifted: bool,
    /// What the planner's model was built from (`photometric`,
    /// `silhouette_hull`, or `none`).
    model_source: String,
}

/// Runs the benchmarks on the paper scenes named (catalogue objects under
/// `scenes/paper/`, found from `scenes_dir`); `progress` gets a line per
/// step. One reconstruction per object (tracking and the sparse stage timed
/// as the fastest of five runs on the same frames), planning on the
/// oracle model with both searches, one full episode on the first object,
/// and one on its texture-less variant (`scenes_dir/../paper_plain/`, if
/// there) with stations chosen by next-best view for each station budget
/// in `nbv_stations`.
pub fn run_bench(
    scenes_dir: &std::path::Path,
    objects: &[&str],
    nbv_stations: &[usize],
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<BenchRow>, BenchError> {
    let load = |o: &str| {
        let p = scenes_dir.join(format!("{o}.toml"));
        crate::scene::load(&p)
    };
    let first = objects.first().ok_or(BenchError::NoObjects)?;
    let sc = load(first)?;
    let mut s = Samples {
        render_ms: render_frames(&sc)?,
        ..Default::default()
    };
    progress(&format!("render: {} frames", s.render_ms.len()));
    for o in objects {
        object_samples(&load(o)?, &mut s)?;
        progress(&format!("{o}: reconstructed and planned"));
    }
    dense_threads(&sc, &mut s)?;
    progress(&format!(
        "{first}: dense stage on 1 thread and on {} threads",
        rayon::current_num_threads()
    ));
    // One full episode on the robot's own model.
    let (out, episode_s) = reconstructed_episode(&sc);
    s.episode_s = episode_s;
    let stages: Vec<String> = out
        .stage_s
        .iter()
        .map(|(n, t)| format!("{n} {t:.2} s"))
        .collect();
    progress(&format!(
        "{first}: episode {} in {:.1} s ({})",
        if out.success { "succeeded" } else { "failed" },
        s.episode_s,
        stages.join(", ")
    ));
    let plain = scenes_dir
        .parent()
        .map(|d| d.join("paper_plain").join(format!("{first}.toml")))
        .filter(|p| p.is_file());
    if let Some(p) = plain {
        let plain = crate::scene::load(&p)?;
        for &n in nbv_stations {
            let e = nbv_episode(&plain, n);
            progress(&format!(
                "{first}, texture-less: next-best-view episode with a budget of {n} stations: {} observed, {}, {} in {:.1} s",
                e.observed,
                e.model_source,
                if e.lifted { "lifted" } else { "not lifted" },
                e.wall_s
            ));
            s.nbv_episodes.push(e);
        }
    }
    Ok(rows(s))
}

/// One trial of `sc` on the robot's own model, and its wall time, s.
fn reconstructed_episode(sc: &crate::scene::Scene) -> (crate::eval::outcome::Outcome, f64) {
    let t = Instant::now();
    let out = crate::trial::run_trial(
        sc,
        &crate::trial::TrialOptions {
            model: crate::trial::ModelSource::Reconstructed,
            ..Default::default()
        },
    );
    (out, t.elapsed().as_secs_f64())
}

/// One full episode on `sc` with next-best-view stations and a budget of
/// `stations`.
fn nbv_episode(sc: &crate::scene::Scene, stations: usize) -> NbvEpisode {
    let mut sc = sc.clone();
    sc.observation.stations = stations;
    sc.observation.station_choice = crate::planning::observe::StationChoice::NextBestView;
    let (out, wall_s) = reconstructed_episode(&sc);
    let r = out.reconstruction.as_ref();
    NbvEpisode {
        budget: stations,
        observed: r.map_or(0, |r| r.stations.stations),
        wall_s,
        lifted: out.success,
        model_source: r
            .and_then(|r| r.dense.model_source.clone())
            .unwrap_or_else(|| "none".into()),
    }
}

/// 20 wrist frames of `sc` (after one to warm up), ms each.
fn render_frames(sc: &crate::scene::Scene) -> Result<Vec<f64>, BenchError> {
    let mut renderer = Renderer::shared()?;
    let sim = crate::sim::SimWorld::new(sc)?;
    let poses = crate::render::BodyPoses::from_sim(&sim);
    let world = renderer.load_scene(sc)?;
    let mut render_ms = Vec::new();
    for i in 0..21 {
        let t = Instant::now();
        renderer.wrist_frame(&world, &poses, i)?;
        if i > 0 {
            render_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(render_ms)
}

/// One object's reconstruction and planner comparison into `s`.
fn object_samples(sc: &crate::scene::Scene, s: &mut Samples) -> Result<(), BenchError> {
    let opts = ReconOptions::default();
    let run = run_reconstruction(sc, &opts)?;
    let frames = run.observation.captures.len().max(1) as f64;
    // Tracking and the sparse reconstruction again on the same frames:
    // each figure is the fastest of five identical runs (the results are
    // deterministic; these machines are noisy).
    let robot = &sc.robot.model;
    let mut klt_ms = run.tracked.klt_ms;
    let mut rep = run.model.report.clone();
    for _ in 0..4 {
        let t = track_observation(&run.observation, robot, &opts.klt, opts.window_half());
        klt_ms = klt_ms.min(t.klt_ms);
        if let Some(input) = input_from_observation(&run.observation, robot, &t.tracker.tracks) {
            let r = reconstruct(&input, &opts.reconstruct).report;
            rep.init_ms = rep.init_ms.min(r.init_ms);
            rep.sequential_ms = rep.sequential_ms.min(r.sequential_ms);
            rep.global_ms = rep.global_ms.min(r.global_ms);
            rep.total_ms = rep.total_ms.min(r.total_ms);
        }
    }
    let r = &rep;
    s.klt.push(klt_ms / frames);
    s.init.push(r.init_ms);
    s.seq
        .push(r.sequential_ms / r.sequential_frames.max(1) as f64);
    s.global.push(r.global_ms);
    s.sparse.push(r.total_ms);
    s.observe.push(run.observe_s);
    s.obs_plan.push(run.observation.plan_s);
    s.obs_capture.push(run.observation.capture_s);
    if let Some(d) = &run.dense {
        s.patch_vote.push(d.report.patch_ms + d.report.vote_ms);
        s.thin_fill
            .push(d.report.thin_ms + d.report.fill_ms + d.report.hierarchy_ms);
    }
    if let Some(sil) = &run.silhouettes {
        s.silhouette.push(sil.ms);
    }
    // The target is for models of 800-1500 surface voxels: the 5 mm oracle
    // models (949-2271 voxels); the 3 mm ones (2663-6893) are reported
    // beside them.
    let cmp = crate::trial::compare_planners(sc, 0.005, &Default::default())?;
    s.hier.push(cmp.hierarchical.planning_ms);
    s.flat.push(cmp.flat.planning_ms);
    s.speedup
        .push(cmp.flat.planning_ms / cmp.hierarchical.planning_ms.max(1e-9));
    s.cand_per_s
        .push(cmp.flat.candidates as f64 / (cmp.flat.planning_ms * 1e-3).max(1e-9));
    s.surface5.push(cmp.model.surface.len() as f64);
    let cmp3 = crate::trial::compare_planners(sc, 0.003, &Default::default())?;
    s.hier3.push(cmp3.hierarchical.planning_ms);
    s.flat3.push(cmp3.flat.planning_ms);
    Ok(())
}

/// The first object's dense stage (patches + voting) on a one-thread pool
/// and on the default pool, three times each, alternating.
fn dense_threads(sc: &crate::scene::Scene, s: &mut Samples) -> Result<(), BenchError> {
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let opts = ReconOptions::default();
    let dense_ms = |run: &crate::reconstruction::ReconRun| {
        run.dense
            .as_ref()
            .map(|d| d.report.patch_ms + d.report.vote_ms)
    };
    for _ in 0..3 {
        let a = one.install(|| run_reconstruction(sc, &opts))?;
        let b = run_reconstruction(sc, &opts)?;
        if let (Some(x), Some(y)) = (dense_ms(&a), dense_ms(&b)) {
            s.patch_vote_1.push(x);
            s.patch_vote_all.push(y);
        }
    }
    Ok(())
}

/// The table's rows from the samples (long by its 21 rows of data, not by
/// its logic).
fn rows(s: Samples) -> Vec<BenchRow> {
    let threads = rayon::current_num_threads();
    let dense_speedup: Vec<f64> = s
        .patch_vote_1
        .iter()
        .zip(&s.patch_vote_all)
        .map(|(a, b)| a / b.max(1e-9))
        .collect();
    let mut rows = vec![
        row(
            "render wrist frame",
            "ms",
            s.render_ms,
            Some(15.0),
            None,
            "640x480 wrist frame incl. readback",
        ),
        row(
            "KLT per frame",
            "ms",
            s.klt,
            Some(1.5),
            None,
            "track + replenish, object window",
        ),
        row(
            "initial reconstruction",
            "ms",
            s.init,
            Some(10.0),
            Some(300.0),
            "factorisation + BA, 10 frames",
        ),
        row(
            "sequential per frame",
            "ms",
            s.seq,
            Some(2.0),
            Some(30.0),
            "pose + motion stereo + windowed BA",
        ),
        row(
            "global bundle adjustment",
            "ms",
            s.global,
            None,
            None,
            "keyframes + re-solve + retriangulate",
        ),
        row(
            "sparse reconstruction",
            "ms",
            s.sparse,
            Some(500.0),
            None,
            "initial + sequential + global + scale",
        ),
        row(
            "dense patches + voting",
            "ms",
            s.patch_vote,
            Some(250.0),
            Some(2400.0),
            "55 pairs, affine transfer, voting",
        ),
        row(
            "dense patches + voting, 1 thread",
            "ms",
            s.patch_vote_1,
            None,
            None,
            "first object, a one-thread pool",
        ),
        row(
            if threads == 2 {
                "dense speed-up, 2 threads"
            } else {
                "dense speed-up, all threads"
            },
            "x",
            dense_speedup,
            None,
            None,
            "first object: 1 thread / the default pool (pairs in parallel)",
        ),
        row(
            "thinning + solid + hierarchy",
            "ms",
            s.thin_fill,
            Some(50.0),
            None,
            "paper 5.1, 4.2, 5.2",
        ),
        row(
            "silhouettes + occupancy + hull",
            "ms",
            s.silhouette,
            None,
            None,
            "all stations: background learnt, every 2nd frame segmented and carved, hull",
        ),
        row(
            "model surface voxels, 5 mm",
            "",
            s.surface5,
            None,
            None,
            "oracle model planned on below (paper Fig. 9: 807-1531 points)",
        ),
        row(
            "planning, hierarchical",
            "ms",
            s.hier,
            Some(10.0),
            Some(960.0),
            "5 mm oracle model, F1+F2+F3 (paper: median of Fig. 9 A)",
        ),
        row(
            "planning, flat",
            "ms",
            s.flat,
            None,
            Some(7200.0),
            "5 mm oracle model, every level-A voxel (paper: median of Fig. 9 B)",
        ),
        row(
            "planning, hierarchical, 3 mm",
            "ms",
            s.hier3,
            None,
            None,
            "3 mm oracle model (2663-6893 voxels)",
        ),
        row(
            "planning, flat, 3 mm",
            "ms",
            s.flat3,
            None,
            None,
            "3 mm oracle model",
        ),
        row(
            "hierarchy speed-up",
            "x",
            s.speedup,
            None,
            Some(8.5),
            "flat / hierarchical time",
        ),
        row(
            "flat candidates per second",
            "1/s",
            s.cand_per_s,
            None,
            None,
            "evaluated candidates",
        ),
        row(
            "observation, all",
            "s",
            s.observe,
            None,
            None,
            "every station: localise + plan + capture, stow + drive between",
        ),
        row(
            "observation, path planning",
            "s",
            s.obs_plan,
            None,
            None,
            "first station: IK per view, up to 24 rolls each",
        ),
        row(
            "observation, capture",
            "s",
            s.obs_capture,
            None,
            None,
            "first station: arm motion + rendered frames",
        ),
        row(
            "full episode",
            "s",
            vec![s.episode_s],
            Some(10.0),
            None,
            "localise to judged lift, reconstructed model",
        ),
    ];
    for e in &s.nbv_episodes {
        rows.push(row(
            &format!(
                "full episode, texture-less, next-best view, {} stations",
                e.budget
            ),
            "s",
            vec![e.wall_s],
            Some(12.0),
            None,
            &format!(
                "model {}; stations observed: {}; {}",
                e.model_source,
                e.observed,
                if e.lifted { "lifted" } else { "not lifted" }
            ),
        ));
    }
    // The speed-up is a lower bound target on every object (at least 7x):
    // its worst object, the minimum, is what meets it or not.
    if let Some(r) = rows.iter_mut().find(|r| r.stage == "hierarchy speed-up") {
        r.target = Some(7.0);
        r.ratio_target = Some(7.0 / r.min);
        r.speedup_vs_paper = None;
    }
    rows
}

/// The table as text.
pub fn table(rows: &[BenchRow]) -> String {
    let f = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
    let mut s = format!(
        "{:<30} {:>5} {:>3} {:>10} {:>10} {:>10} {:>8} {:>9} {:>8} {:>9}\n",
        "stage", "unit", "n", "median", "min", "max", "target", "med/tgt", "paper", "paper/med"
    );
    for r in rows {
        s += &format!(
            "{:<30} {:>5} {:>3} {:>10.2} {:>10.2} {:>10.2} {:>8} {:>9} {:>8} {:>9}\n",
            r.stage,
            r.unit,
            r.n,
            r.median,
            r.min,
            r.max,
            f(r.target),
            f(r.ratio_target),
            f(r.paper),
            f(r.speedup_vs_paper)
        );
    }
    s
}

/// The table as Markdown (for `docs/RESULTS.md`): the same columns and
/// each row's note.
pub fn markdown(rows: &[BenchRow]) -> String {
    let f = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
    let mut s = String::from(
        "| stage | unit | n | median | min | max | target | median/target | paper | paper/median | what |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} | {} |\n",
            r.stage,
            r.unit,
            r.n,
            r.median,
            r.min,
            r.max,
            f(r.target),
            f(r.ratio_target),
            f(r.paper),
            f(r.speedup_vs_paper),
            r.note.replace('|', "/")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_take_the_median_and_compare_with_target_and_paper() {
        let r = row(
            "x",
            "ms",
            vec![3.0, 1.0, f64::NAN, 2.0],
            Some(4.0),
            Some(20.0),
            "",
        );
        assert_eq!((r.n, r.median, r.min, r.max), (3, 2.0, 1.0, 3.0));
        assert_eq!(r.ratio_target, Some(0.5));
        assert_eq!(r.speedup_vs_paper, Some(10.0));
        let t = table(std::slice::from_ref(&r));
        assert!(
            t.lines().count() == 2 && t.contains("20.00") && t.contains("0.50"),
            "{t}"
        );
        let m = markdown(&[r]);
        let lines: Vec<&str> = m.lines().collect();
        assert_eq!(lines.len(), 3, "{m}");
        assert!(lines[1].starts_with("|---|"), "{m}");
        assert!(
            lines[2]
                .starts_with("| x | ms | 3 | 2.00 | 1.00 | 3.00 | 4.00 | 0.50 | 20.00 | 10.00 |"),
            "{m}"
        );
    }
}
