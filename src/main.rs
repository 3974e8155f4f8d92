//! The `graspbed` command line: thin wrapper over the library.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use graspbed::{run_trial, scene, ModelSource, TrialOptions};

#[derive(Parser)]
#[command(
    name = "graspbed",
    version,
    about = "Simulated testbed for autonomous modelling and grasping of unknown objects"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run one grasp trial per scene and print each outcome as one JSON line.
    Run(RunArgs),
    /// Run the brain (localise, observe, reconstruct, plan) on a recorded
    /// robot log (`graspbed run --record DIR`, or a real robot's log in the
    /// same layout) and print its model and plan as one JSON line.
    Replay(ReplayArgs),
    /// Run a scenario suite (scenes x seeds x variants) in parallel,
    /// appending each trial's result to DIR/results.jsonl as it finishes,
    /// then write the report to DIR/report.
    Suite(SuiteArgs),
    /// Combine shards' results files into one, refusing duplicates and
    /// results of different suites.
    Merge(MergeArgs),
    /// Write the report (index.html, summary.json) of a results file.
    Report(ReportArgs),
    /// Time every stage on the bundled objects and print one table: stage,
    /// median, target, the paper's figure, ratios.
    Bench(BenchArgs),
    /// Validate scene files without running them.
    Check(CheckArgs),
    /// Render a scene: an overview image and wrist-camera frames (PNG) while
    /// the arm sweeps the camera around the object, plus frames.json with
    /// each frame's intrinsics and true pose.
    Render(RenderArgs),
    /// Observe the target: localise it with the laser, plan the observation
    /// trajectory, move the arm along it and capture the wrist frames. Writes
    /// frame_NNN.png and observation.json (per frame: intrinsics, encoders,
    /// odometry, true world_from_cam) and prints one JSON summary line.
    Observe(ObserveArgs),
    /// Reconstruction (paper 3.3, 4.2, 5): localise with the laser, observe
    /// with the wrist camera, track (KLT), reconstruct (factorisation,
    /// bundle adjustment, sequential reconstruction, laser scale,
    /// registration), then the dense stage (affine triangle patches,
    /// oriented points, voxel voting, thinning, solid, hierarchy), and
    /// evaluate against the truth. Writes points.ply, cameras.json,
    /// oriented_points.ply, voxels.ply, evaluation.json, model.png and
    /// tracks_NNN.png; prints one JSON line per scene.
    Reconstruct(ReconstructArgs),
    /// Plan grasps on the oracle voxel model with the hierarchical and the
    /// flat search and print the paper's Fig. 9 table next to ours.
    Plan(PlanArgs),
    /// Regenerate the object catalogue (meshes, materials, textures) from its seeds.
    Assets(AssetsArgs),
    /// Generated object sets: `objects generate` writes a graded family of
    /// unknown objects (meshes, a scene per object and a suite).
    #[command(subcommand)]
    Objects(ObjectsCmd),
}

/// `graspbed objects ...`.
#[derive(clap::Subcommand)]
enum ObjectsCmd {
    /// Write COUNT objects (COUNT / 2 shapes over 7 families, each textured
    /// and texture-less) drawn from SEED: DIR/meshes/<shape>/ (OBJ + MTL +
    /// PNG), DIR/scenes/<object>.toml (with family and grade) and
    /// DIR/suite.toml. The same count and seed give the same bytes.
    Generate(GenerateArgs),
}

/// Arguments of `graspbed objects generate`.
#[derive(clap::Args)]
struct GenerateArgs {
    /// Number of objects.
    #[arg(long, default_value_t = 64)]
    count: usize,
    /// Seed every shape, mass, friction and texture is drawn from.
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `graspbed run`.
#[derive(clap::Args)]
struct RunArgs {
    /// Scene files (TOML).
    #[arg(required = true)]
    scenes: Vec<PathBuf>,
    /// Where the model comes from: `reconstructed` (the robot's own
    /// camera), `oracle` (the true mesh voxelised) or `oracle-direct`.
    #[arg(long, value_enum, default_value = "reconstructed")]
    model: ModelSource,
    /// Override the scene's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Grasp search.
    #[arg(long, value_enum, default_value = "hierarchical")]
    planner: graspbed::planning::grasp_plan::Search,
    /// Write the episode's images here (`tracks.png`, `model.png`,
    /// `lift.png`; one sub-folder per scene when several are given).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Record what the robot sensed and was commanded from the end of
    /// settling on (frames, encoders, odometry, scans, commands; the
    /// layout is `graspbed-robot-log` version 1, see the README) into
    /// DIR (one sub-folder per scene when several are given). Needs
    /// `--model reconstructed`.
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
}

/// Arguments of `graspbed replay`.
#[derive(clap::Args)]
struct ReplayArgs {
    /// The log's folder.
    dir: PathBuf,
}

/// Arguments of `graspbed suite`.
#[derive(clap::Args)]
struct SuiteArgs {
    /// Suite file (TOML).
    suite: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// Skip the trials already in DIR/results.jsonl and run the rest.
    #[arg(long, conflicts_with = "overwrite")]
    resume: bool,
    /// Replace DIR/results.jsonl if it exists.
    #[arg(long)]
    overwrite: bool,
    /// Run the I-th of N disjoint slices of the trials ("I/N", I from 0).
    #[arg(long)]
    shard: Option<String>,
    /// Do not write the report at the end.
    #[arg(long)]
    no_report: bool,
    /// Do not render report images (model, tracks, lift) for the trials
    /// of the first seed.
    #[arg(long)]
    no_images: bool,
}

/// Arguments of `graspbed merge`.
#[derive(clap::Args)]
struct MergeArgs {
    /// Results files (results.jsonl of each shard).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// The merged file.
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `graspbed report`.
#[derive(clap::Args)]
struct ReportArgs {
    /// results.jsonl of a suite run.
    results: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `graspbed bench`.
#[derive(clap::Args)]
struct BenchArgs {
    /// Print the rows as JSON lines instead of the table.
    #[arg(long, conflicts_with = "markdown")]
    json: bool,
    /// Print the table as Markdown (as in docs/RESULTS.md).
    #[arg(long)]
    markdown: bool,
    /// Objects (paper scenes) to run, comma-separated; the full episode
    /// runs on the first.
    #[arg(long, default_value = "bottle,box,cup,ornament,stapler,toy")]
    objects: String,
    /// Station budgets of the texture-less first object's next-best-view
    /// episodes, comma-separated (the stations-against-time trade-off;
    /// empty: none).
    #[arg(long, default_value = "3")]
    nbv_stations: String,
}

/// Arguments of `graspbed check`.
#[derive(clap::Args)]
struct CheckArgs {
    /// Scene files (TOML).
    #[arg(required = true)]
    files: Vec<PathBuf>,
}

/// Arguments of `graspbed render`.
#[derive(clap::Args)]
struct RenderArgs {
    /// Scene file (TOML).
    scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of wrist frames.
    #[arg(long, default_value_t = 24)]
    frames: usize,
    /// Do not write depth PNGs.
    #[arg(long)]
    no_depth: bool,
}

/// Arguments of `graspbed observe`.
#[derive(clap::Args)]
struct ObserveArgs {
    /// Scene file (TOML).
    scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Frames to capture (default: the scene's `observation.frames`,
    /// 67 per station).
    #[arg(long)]
    frames: Option<usize>,
}

/// Arguments of `graspbed reconstruct`.
#[derive(clap::Args)]
struct ReconstructArgs {
    /// Scene files (TOML).
    #[arg(required = true)]
    scenes: Vec<PathBuf>,
    /// Output folder (one sub-folder per scene when several are given).
    #[arg(long)]
    out: PathBuf,
    /// Frames to capture (default: the scene's `observation.frames`,
    /// 67 per station).
    #[arg(long)]
    frames: Option<usize>,
    /// Observation stations (default: the scene's
    /// `observation.stations`): the base drives around the object and
    /// observes again from each.
    #[arg(long)]
    stations: Option<usize>,
    /// Azimuth between stations, degrees (default: the scene's
    /// `observation.station_step_deg`, 24).
    #[arg(long)]
    station_step_deg: Option<f64>,
    /// How far a blocked station may back off from the object, m
    /// (default 0.12).
    #[arg(long)]
    station_backoff_m: Option<f64>,
    /// How the further stations are chosen: `fixed`, `next_best_view`, or
    /// `auto` (next-best view when the first station's tracks fail; the
    /// scene's `observation.station_choice`, default auto).
    #[arg(long)]
    station_choice: Option<String>,
    /// Skip the final global bundle adjustment.
    #[arg(long)]
    no_global_ba: bool,
    /// Do not write the per-frame track images and the model image.
    #[arg(long)]
    no_images: bool,
    /// Stop after the sparse reconstruction.
    #[arg(long)]
    sparse_only: bool,
    /// No silhouettes: no occupancy grid (`occupancy.ply`) and no visual
    /// hull standing in for a photometric model that failed (texture-less
    /// objects then get no model).
    #[arg(long)]
    no_silhouettes: bool,
    /// Voxel size of the dense model, mm.
    #[arg(long, default_value_t = 3.0)]
    voxel_mm: f64,
    /// Scale the vote threshold per voxel by how well the pairs saw it,
    /// never below this fraction (0-1]; 1 is one threshold for all (the
    /// paper's). Default 0.25 (see DenseConfig).
    #[arg(long)]
    vote_visibility_floor: Option<f32>,
    /// Frame pairs of the dense stage, over all stations (default 55,
    /// the paper's).
    #[arg(long)]
    pairs: Option<usize>,
    /// Extra patch vertices per pair: corners of the pair's first frame
    /// tracked into its second (default 250, see
    /// DenseConfig::pair_corners); 0 uses the sparse features only, as
    /// the paper does.
    #[arg(long)]
    pair_corners: Option<usize>,
    /// Register each further station's oriented points onto the
    /// first's (planar ICP) before the vote: for odometry that slips
    /// between stations (see DenseConfig::register_sequences).
    #[arg(long)]
    register_stations: bool,
    /// Where the metric scale comes from: `kinematic` (camera centres
    /// fitted to the arm's own FK path) or `laser` (the paper's LRF
    /// outline fit).
    #[arg(long, value_enum)]
    scale: Option<graspbed::perception::reconstruct::ScaleMode>,
    /// Tie every camera centre to the arm's own FK camera centre with
    /// this standard deviation, mm (default 2; 0: vision only, as in
    /// the paper).
    #[arg(long)]
    kinematic_prior_mm: Option<f64>,
    /// The same prior on the camera rotations, degrees (default 0.5;
    /// 0: centres only).
    #[arg(long)]
    kinematic_prior_deg: Option<f64>,
}

/// Arguments of `graspbed plan`.
#[derive(clap::Args)]
struct PlanArgs {
    /// Scene files (TOML).
    #[arg(required = true)]
    scenes: Vec<PathBuf>,
    /// Voxel size, mm.
    #[arg(long, default_value_t = 3.0)]
    voxel_mm: f64,
    /// Print the ranked candidates of the hierarchical search (top N).
    #[arg(long, default_value_t = 0)]
    top: usize,
    /// List the flat search's candidates (feasible and rejected, with the
    /// reason) whose tcp lies within 8 mm of this world point "x,y,z".
    #[arg(long)]
    probe: Option<String>,
}

/// Arguments of `graspbed assets`.
#[derive(clap::Args)]
struct AssetsArgs {
    /// Output folder (default: the catalogue folder, assets/objects).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Texture size in pixels.
    #[arg(long, default_value_t = 512)]
    texture_size: u32,
}

fn main() -> ExitCode {
    match real_main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn real_main() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run(a) => run_cmd(a),
        Cmd::Suite(a) => suite_cmd(a),
        Cmd::Bench(a) => bench_cmd(a),
        Cmd::Merge(a) => merge_cmd(a),
        Cmd::Report(a) => report_cmd(a),
        Cmd::Replay(a) => replay_cmd(a),
        Cmd::Check(a) => check_cmd(a),
        Cmd::Render(a) => render_cmd(a),
        Cmd::Observe(a) => observe_cmd(a),
        Cmd::Reconstruct(a) => reconstruct_cmd(a),
        Cmd::Plan(a) => plan_cmd(a),
        Cmd::Assets(a) => assets_cmd(a),
        Cmd::Objects(ObjectsCmd::Generate(a)) => objects_generate_cmd(a),
    }
}

/// `graspbed run`.
fn run_cmd(a: RunArgs) -> anyhow::Result<ExitCode> {
    let RunArgs {
        scenes,
        model,
        seed,
        planner,
        out,
        record,
    } = a;
    if record.is_some() && model != ModelSource::Reconstructed {
        anyhow::bail!(
            "--record needs --model reconstructed (a replay runs the robot's own perception)"
        );
    }
    let mut failed = false;
    let several = scenes.len() > 1;
    if let Some(dir) = &out {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("--out {}: cannot create it", dir.display()))?;
    }
    for path in scenes {
        let artifacts = out.as_ref().map(|d| {
            if several {
                d.join(path.file_stem().unwrap_or_default())
            } else {
                d.clone()
            }
        });
        let record = record.as_ref().map(|d| {
            if several {
                d.join(path.file_stem().unwrap_or_default())
            } else {
                d.clone()
            }
        });
        let sc = match scene::load(&path) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: {e}");
                failed = true;
                continue;
            }
        };
        let out = run_trial(
            &sc,
            &TrialOptions {
                model,
                seed,
                planner,
                artifacts,
                record,
                ..Default::default()
            },
        );
        println!("{}", out.to_json_line());
    }
    Ok(if failed {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

/// `graspbed suite`.
fn suite_cmd(a: SuiteArgs) -> anyhow::Result<ExitCode> {
    let SuiteArgs {
        suite,
        out,
        jobs,
        resume,
        overwrite,
        shard,
        no_report,
        no_images,
    } = a;
    let shard = shard
        .map(|s| -> anyhow::Result<(usize, usize)> {
            let (i, n) = s
                .split_once('/')
                .ok_or_else(|| anyhow::anyhow!("--shard {s}: expected I/N, e.g. 0/4"))?;
            let (i, n): (usize, usize) = (
                i.trim()
                    .parse()
                    .map_err(|e| anyhow::anyhow!("--shard {s}: I: {e}"))?,
                n.trim()
                    .parse()
                    .map_err(|e| anyhow::anyhow!("--shard {s}: N: {e}"))?,
            );
            if n == 0 || i >= n {
                anyhow::bail!("--shard {s}: need 0 <= I < N");
            }
            Ok((i, n))
        })
        .transpose()?;
    let su = graspbed::suite::load(&suite).map_err(|e| anyhow::anyhow!(e))?;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    eprintln!(
        "suite '{}': {} trials{}",
        su.spec.name,
        su.trials.len(),
        shard
            .map(|(i, n)| format!(", shard {i}/{n}"))
            .unwrap_or_default()
    );
    // A bar on a terminal (indicatif), one log line per trial otherwise.
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} trials, {elapsed} (eta {eta}) {wide_msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut progress = |done: usize, total: usize, line: &str| {
        if tty {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            // The bar shows the count; the message the trial.
            let trial = line.split_once("] ").map_or(line, |(_, t)| t);
            bar.set_message(trial.to_string());
        } else {
            eprintln!("{line}");
        }
    };
    let sum = graspbed::suite::run_suite(
        &su,
        &out,
        graspbed::suite::RunOptions {
            jobs,
            resume,
            shard,
            overwrite,
            images: !no_images,
        },
        &mut progress,
    )
    .map_err(|e| anyhow::anyhow!(e))?;
    if tty {
        bar.finish_and_clear();
    }
    eprintln!(
        "ran {} trials ({} skipped as done): {} successes, {} errors, {:.1} s",
        sum.ran, sum.skipped, sum.successes, sum.errors, sum.wall_s
    );
    if !no_report {
        let dir = out.join("report");
        let s = graspbed::report::write_report(&out.join("results.jsonl"), &dir)
            .map_err(|e| anyhow::anyhow!(e))?;
        for (m, r) in &s.by_model {
            eprintln!(
                "{m}: {}/{} = {:.0} % [{:.0}, {:.0}]",
                r.successes,
                r.n,
                r.rate * 100.0,
                r.lo * 100.0,
                r.hi * 100.0
            );
        }
        eprintln!("report: {}", dir.join("index.html").display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `graspbed bench`.
fn bench_cmd(a: BenchArgs) -> anyhow::Result<ExitCode> {
    let BenchArgs {
        json,
        markdown,
        objects,
        nbv_stations,
    } = a;
    let nbv: Vec<usize> = nbv_stations
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| match s.parse::<usize>() {
            Ok(n) if (1..=8).contains(&n) => Ok(n),
            _ => Err(anyhow::anyhow!(
                "--nbv-stations: {s:?} is not a station budget between 1 and 8"
            )),
        })
        .collect::<anyhow::Result<_>>()?;
    let objs: Vec<&str> = objects
        .split(',')
        .map(str::trim)
        .filter(|o| !o.is_empty())
        .collect();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/paper");
    let dir = if dir.is_dir() {
        dir
    } else {
        PathBuf::from("scenes/paper")
    };
    let rows = graspbed::bench::run_bench(&dir, &objs, &nbv, &mut |l| eprintln!("{l}"))
        .map_err(|e| anyhow::anyhow!(e))?;
    if json {
        for r in &rows {
            println!("{}", serde_json::to_string(r).unwrap_or_default());
        }
    } else if markdown {
        print!("{}", graspbed::bench::markdown(&rows));
    } else {
        print!("{}", graspbed::bench::table(&rows));
    }
    Ok(ExitCode::SUCCESS)
}

/// `graspbed merge`.
fn merge_cmd(a: MergeArgs) -> anyhow::Result<ExitCode> {
    let MergeArgs { inputs, out } = a;
    let n = graspbed::suite::merge(&inputs, &out).map_err(|e| anyhow::anyhow!(e))?;
    eprintln!("merged {n} trials into {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// `graspbed report`.
fn report_cmd(a: ReportArgs) -> anyhow::Result<ExitCode> {
    let ReportArgs { results, out } = a;
    let s = graspbed::report::write_report(&results, &out).map_err(|e| anyhow::anyhow!(e))?;
    println!("{}", serde_json::to_string(&s).unwrap_or_default());
    eprintln!("report: {}", out.join("index.html").display());
    Ok(ExitCode::SUCCESS)
}

/// `graspbed replay`.
fn replay_cmd(a: ReplayArgs) -> anyhow::Result<ExitCode> {
    let ReplayArgs { dir } = a;
    let t0 = std::time::Instant::now();
    let r = graspbed::replay::replay(&dir).map_err(|e| anyhow::anyhow!(e))?;
    let p = &r.perceived;
    let dense = p.dense.as_ref();
    let plan = match (&r.plan, dense) {
        (Some(plan), Some(d)) => Some(graspbed::trial::plan_summary(plan, &d.model)),
        _ => None,
    };
    let line = serde_json::json!({
        "log": dir.display().to_string(),
        "task": r.task.name,
        "status": p.model.status.name(),
        "frames": p.observation.captures.len()
            + p.stations.iter().map(|s| s.observation.captures.len()).sum::<usize>(),
        "stations_merged": 1 + p.stations.iter().filter(|s| s.merged_from.is_some()).count(),
        "dense_status": dense.map(|d| match &d.status {
            graspbed::perception::dense::DenseStatus::Ok => "ok".to_string(),
            graspbed::perception::dense::DenseStatus::Failed(r) => format!("failed: {r}"),
        }),
        "plan": plan,
        "held_reads": r.held_reads,
        "wall_s": t0.elapsed().as_secs_f64(),
    });
    println!("{line}");
    Ok(if plan.is_some() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `graspbed check`.
fn check_cmd(a: CheckArgs) -> anyhow::Result<ExitCode> {
    let CheckArgs { files } = a;
    let mut bad = 0;
    for f in &files {
        match scene::load(f) {
            Ok(s) => {
                for w in s.warnings() {
                    println!("warning: {w}");
                }
                println!(
                    "ok: {} ({} objects, robot {})",
                    f.display(),
                    s.objects.len(),
                    s.robot.model.path.display()
                )
            }
            Err(e) => {
                println!("error: {e}");
                bad += 1;
            }
        }
    }
    Ok(if bad > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `graspbed render`.
fn render_cmd(a: RenderArgs) -> anyhow::Result<ExitCode> {
    let RenderArgs {
        scene: path,
        out,
        frames,
        no_depth,
    } = a;
    let sc = scene::load(&path)?;
    let t0 = std::time::Instant::now();
    let opts = graspbed::sweep::SweepOptions {
        observation: graspbed::planning::observe::ObservationConfig {
            frames,
            // The whole path takes as long as the scene's full
            // observation.
            frame_interval_s: (sc.observation.frames as f64 * sc.observation.frame_interval_s
                / frames.max(1) as f64)
                .max(0.1),
            ..sc.observation
        },
        depth: !no_depth,
        ..Default::default()
    };
    let rep = graspbed::sweep::render_sweep(&sc, &out, &opts)
        .with_context(|| format!("rendering {}", path.display()))?;
    eprintln!(
        "{}: overview + {} wrist frames in {} ({:.1} s) on {} ({})",
        path.display(),
        rep.frames.len(),
        out.display(),
        t0.elapsed().as_secs_f64(),
        rep.adapter.name,
        rep.adapter.backend
    );
    Ok(ExitCode::SUCCESS)
}

/// `graspbed observe`.
fn observe_cmd(a: ObserveArgs) -> anyhow::Result<ExitCode> {
    let ObserveArgs {
        scene: path,
        out,
        frames,
    } = a;
    let t0 = std::time::Instant::now();
    let sc = scene::load(&path)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let cfg = graspbed::planning::observe::ObservationConfig {
        frames: frames.unwrap_or(sc.observation.frames),
        ..sc.observation
    };
    let (robot, o) = graspbed::body::observe_scene(&sc, &cfg)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let truths = robot
        .frame_truths(o.captures.iter().map(|c| c.seq))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut records = Vec::new();
    for (c, t) in o.captures.iter().zip(&truths) {
        let name = format!("frame_{:03}.png", c.index);
        let p = out.join(&name);
        c.image
            .rgb
            .save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        let cam = graspbed::render::ViewCamera {
            intrinsics: c.image.intrinsics,
            world_from_cam: t.frame.world_from_cam,
            near_m: sc.render.near_m,
        };
        let rec = graspbed::sweep::pose_record(
            c.index,
            name,
            None,
            c.time_s,
            &cam,
            o.plan.views[c.index].status,
        );
        records.push(serde_json::json!({
            "frame": rec,
            "encoders_rad": c.encoders,
            "odometry": [c.odometry.x, c.odometry.y, c.odometry.yaw],
        }));
    }
    let summary = serde_json::json!({
        "scene": sc.name,
        "status": "ok",
        "frames": o.captures.len(),
        "localised": o.localised,
        "target": [o.plan.target.x, o.plan.target.y, o.plan.target.z],
        "adapter": graspbed::render::Gpu::shared()?.summary.name.clone(),
        "wall_s": t0.elapsed().as_secs_f64(),
    });
    let jp = out.join("observation.json");
    std::fs::write(
        &jp,
        serde_json::to_string_pretty(&serde_json::json!({"summary": summary, "frames": records}))?,
    )
    .with_context(|| format!("writing {}", jp.display()))?;
    println!("{summary}");
    Ok(ExitCode::SUCCESS)
}

/// `graspbed reconstruct`.
fn reconstruct_cmd(a: ReconstructArgs) -> anyhow::Result<ExitCode> {
    let ReconstructArgs {
        scenes,
        out,
        frames,
        stations,
        station_step_deg,
        station_backoff_m,
        station_choice,
        no_global_ba,
        no_images,
        sparse_only,
        no_silhouettes,
        voxel_mm,
        vote_visibility_floor,
        pairs,
        pair_corners,
        register_stations,
        scale,
        kinematic_prior_mm,
        kinematic_prior_deg,
    } = a;
    let mut failed = false;
    for path in &scenes {
        let t0 = std::time::Instant::now();
        let dir = if scenes.len() > 1 {
            out.join(path.file_stem().unwrap_or_default())
        } else {
            out.clone()
        };
        let sc = match scene::load(path) {
            Ok(s) => s,
            Err(e) => {
                failed = true;
                println!(
                    "{}",
                    serde_json::json!({"scene": path.display().to_string(), "status": "error", "reason": e.to_string()})
                );
                continue;
            }
        };
        let mut opts = graspbed::reconstruction::ReconOptions {
            observation: sc.observation,
            silhouette: sc.silhouette,
            ..Default::default()
        };
        if let Some(f) = frames {
            opts.observation.frames = f;
        }
        if let Some(n) = stations {
            if !(1..=8).contains(&n) {
                anyhow::bail!("--stations: must be between 1 and 8, got {n}");
            }
            opts.observation.stations = n;
        }
        if let Some(c) = &station_choice {
            use graspbed::planning::observe::StationChoice;
            opts.observation.station_choice = match c.as_str() {
                "fixed" => StationChoice::Fixed,
                "next_best_view" => StationChoice::NextBestView,
                "auto" => StationChoice::Auto,
                other => anyhow::bail!(
                    "--station-choice: must be fixed, next_best_view or auto, got {other}"
                ),
            };
        }
        if let Some(b) = station_backoff_m {
            if !(b.is_finite() && (0.0..=1.0).contains(&b)) {
                anyhow::bail!("--station-backoff-m: must be in [0, 1] m, got {b}");
            }
            opts.observation.station_backoff_m = b;
        }
        if let Some(d) = station_step_deg {
            if !(d.is_finite() && d > 0.0 && d <= 90.0) {
                anyhow::bail!("--station-step-deg: must be in (0, 90] deg, got {d}");
            }
            opts.observation.station_step_deg = d;
        }
        opts.reconstruct.global_ba = !no_global_ba;
        if let Some(s) = scale {
            opts.reconstruct.scale.source = s;
        }
        for (name, v, slot) in [
            (
                "--kinematic-prior-mm",
                kinematic_prior_mm,
                &mut opts.reconstruct.kinematic_prior_mm,
            ),
            (
                "--kinematic-prior-deg",
                kinematic_prior_deg,
                &mut opts.reconstruct.kinematic_prior_deg,
            ),
        ] {
            if let Some(x) = v {
                if !(x.is_finite() && x >= 0.0) {
                    anyhow::bail!("{name}: must be a finite number >= 0, got {x}");
                }
                *slot = x;
            }
        }
        opts.sparse_only = sparse_only;
        if no_silhouettes {
            opts.silhouette.enabled = false;
        }
        opts.dense.voxel_m = voxel_mm * 1e-3;
        opts.dense
            .validate()
            .map_err(|e| anyhow::anyhow!("--voxel-mm: {e}"))?;
        if let Some(v) = vote_visibility_floor {
            opts.dense.vote_visibility_floor = v;
        }
        opts.dense.register_sequences = register_stations;
        if let Some(n) = pair_corners {
            opts.dense.pair_corners = n;
        }
        if let Some(p) = pairs {
            opts.dense.pairs = p;
            opts.dense
                .validate()
                .map_err(|e| anyhow::anyhow!("--pairs: {e}"))?;
        }
        opts.dense
            .validate()
            .map_err(|e| anyhow::anyhow!("--vote-visibility-floor: {e}"))?;
        match graspbed::reconstruction::run_reconstruction(&sc, &opts) {
            Ok(run) => {
                let summary = run.summary(&sc.name, t0.elapsed().as_secs_f64());
                if no_images {
                    run.write_data(&dir, &summary)
                } else {
                    run.write(&dir, &summary)
                }
                .map_err(|e| anyhow::anyhow!(e))?;
                if !no_images {
                    let mut cam = graspbed::body::SimCamera::new(&sc)?;
                    type Render =
                        fn(
                            &graspbed::scene::Scene,
                            &mut graspbed::render::Renderer,
                            &graspbed::render::WorldAssets,
                            &graspbed::reconstruction::ReconRun,
                        )
                            -> Result<Option<image::RgbImage>, graspbed::render::RenderError>;
                    let images: [(&str, &str, Render); 2] = [
                        (
                            "model",
                            "model.png",
                            graspbed::reconstruction::render_model_image,
                        ),
                        (
                            "observation",
                            "observation.png",
                            graspbed::reconstruction::render_observation_image,
                        ),
                    ];
                    for (what, file, render) in images {
                        let img = render(&sc, &mut cam.renderer, &cam.world, &run)
                            .map_err(|e| anyhow::anyhow!("rendering the {what}: {e}"))?;
                        if let Some(img) = img {
                            let p = dir.join(file);
                            img.save(&p)
                                .with_context(|| format!("writing {}", p.display()))?;
                        }
                    }
                }
                // A scene reconstructed when it has the model asked for:
                // the sparse one, or a dense one (photometric or hull).
                failed |= if sparse_only {
                    run.model.status != graspbed::perception::reconstruct::ReconStatus::Ok
                } else {
                    run.dense
                        .as_ref()
                        .is_none_or(|d| d.status != graspbed::perception::dense::DenseStatus::Ok)
                };
                println!("{}", serde_json::to_string(&summary)?);
            }
            Err(e) => {
                failed = true;
                println!(
                    "{}",
                    serde_json::json!({"scene": sc.name, "status": "error", "reason": format!("{}: {e}", path.display())})
                );
            }
        }
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `graspbed plan`.
fn plan_cmd(a: PlanArgs) -> anyhow::Result<ExitCode> {
    let PlanArgs {
        scenes,
        voxel_mm,
        top,
        probe,
    } = a;
    let probe: Option<Vec<f64>> = probe
        .map(|p| {
            p.split(',')
                .map(|v| v.trim().parse::<f64>())
                .collect::<Result<Vec<_>, _>>()
        })
        .transpose()
        .map_err(|e| anyhow::anyhow!("--probe must be x,y,z in metres: {e}"))?;
    let paper: std::collections::BTreeMap<&str, (u32, u32, f64, f64)> = [
        ("box", (807, 64, 0.96, 9.3)),
        ("cup", (986, 37, 1.01, 6.3)),
        ("toy", (966, 49, 0.94, 6.7)),
        ("stapler", (934, 48, 0.86, 7.2)),
        ("ornament", (1531, 58, 1.36, 16.3)),
    ]
    .into_iter()
    .collect();
    println!(
        "{:<10} {:>7} {:>10} {:>9} {:>9} {:>8} {:>8} {:>8} | paper: {:>6} {:>10} {:>7} {:>7}",
        "object",
        "points",
        "candidates",
        "A [ms]",
        "B [ms]",
        "speedup",
        "F(A)",
        "F(B)",
        "points",
        "candidates",
        "A [s]",
        "B [s]"
    );
    let cfg = graspbed::planning::grasp_plan::PlannerConfig::default();
    for path in scenes {
        let sc = scene::load(&path)?;
        let c = graspbed::trial::compare_planners(&sc, voxel_mm / 1000.0, &cfg)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let name = sc.objects[0].name.clone();
        let f = |p: &graspbed::planning::grasp_plan::Plan| {
            p.best()
                .and_then(|b| b.f)
                .map(|v| format!("{v:.3}"))
                .unwrap_or("-".into())
        };
        let pp = paper
            .get(name.as_str())
            .map(|p| format!("{:>6} {:>10} {:>7.2} {:>7.1}", p.0, p.1, p.2, p.3))
            .unwrap_or_else(|| format!("{:>6} {:>10} {:>7} {:>7}", "-", "-", "-", "-"));
        println!(
            "{:<10} {:>7} {:>10} {:>9.2} {:>9.2} {:>7.1}x {:>8} {:>8} | paper: {pp}",
            name,
            c.model.surface.len(),
            c.hierarchical.feasible(),
            c.hierarchical.planning_ms,
            c.flat.planning_ms,
            c.flat.planning_ms / c.hierarchical.planning_ms.max(1e-9),
            f(&c.hierarchical),
            f(&c.flat),
        );
        let sol = c.model.solid_centres();
        let com =
            sol.iter().map(|p| p.coords).sum::<graspbed::math::Vec3>() / sol.len().max(1) as f64;
        eprintln!(
            "  {name}: {} solid voxels, centre of mass ({:.3}, {:.3}, {:.3}) m, levels B {} C {}",
            sol.len(),
            com.x,
            com.y,
            com.z,
            c.model.level_b.len(),
            c.model.level_c.len()
        );
        eprintln!(
                "  {name}: hierarchical visited {} P1, {} candidates ({:.1} ms), {} IK checks ({:.1} ms), rejected {:?}; flat visited {} P1, {} candidates, {} IK checks",
                c.hierarchical.p1_visited,
                c.hierarchical.candidates,
                c.hierarchical.search_ms,
                c.hierarchical.ik_checks,
                c.hierarchical.reach_ms,
                c.hierarchical.rejected,
                c.flat.p1_visited,
                c.flat.candidates,
                c.flat.ik_checks
            );
        for cand in c.hierarchical.ranked.iter().take(top) {
            eprintln!("    {}", serde_json::to_string(cand).unwrap_or_default());
        }
        if let Some(p) = probe.as_ref().filter(|p| p.len() == 3) {
            for cand in c.flat.ranked.iter().chain(&c.flat.rejected_candidates) {
                let d = (cand.position_m[0] - p[0])
                    .hypot(cand.position_m[1] - p[1])
                    .hypot(cand.position_m[2] - p[2]);
                if d < 0.008 {
                    eprintln!(
                        "    probe: {}",
                        serde_json::to_string(cand).unwrap_or_default()
                    );
                }
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `graspbed objects generate`.
fn objects_generate_cmd(a: GenerateArgs) -> anyhow::Result<ExitCode> {
    let GenerateArgs { count, seed, out } = a;
    if count == 0 {
        anyhow::bail!("--count must be at least 1");
    }
    let set = scene::family::generate(&out, count, seed)
        .with_context(|| format!("writing the object set to {}", out.display()))?;
    println!(
        "wrote {} objects ({} files) to {}; suite: {}",
        set.scenes.len(),
        set.files.len(),
        out.display(),
        set.suite.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `graspbed assets`.
fn assets_cmd(a: AssetsArgs) -> anyhow::Result<ExitCode> {
    let AssetsArgs { out, texture_size } = a;
    let dir = out.unwrap_or_else(scene::catalogue::objects_dir);
    let files = scene::catalogue::generate_all(&dir, texture_size)
        .with_context(|| format!("writing the catalogue to {}", dir.display()))?;
    for f in files {
        println!("{}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}
