//! Scenario suites: a suite file lists scenes (or globs) x seeds x variants
//! (model source, planner, texture, friction, mass, object pose jitter);
//! [`run_suite`] runs the trials in parallel, each isolated, appending
//! every result to `results.jsonl` the moment it finishes (flushed), with
//! `--resume` and `--shard I/N`; [`merge`] combines shards' results.
//!
//! A trial's result line: `{"suite", "suite_hash", "trial" (its id),
//! "index", "params" (everything resolved, the seed included),
//! "outcome" (the [`Outcome`] of `graspbed run`)}`.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::eval::Outcome;
use crate::planning::grasp_plan::Search;
use crate::trial::{run_trial, ModelSource, TrialOptions};

/// Uniform random change of the object's pose per trial (seeded by the
/// trial's seed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseJitter {
    /// Largest shift along world x and y, m.
    pub xy_m: f64,
    /// Largest turn about world z, degrees.
    pub yaw_deg: f64,
}

/// A suite file (TOML) as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteSpec {
    /// Name in results and reports.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: Option<String>,
    /// Scene files or globs (`*`, `?` in the file name), relative to the
    /// suite file.
    pub scenes: Vec<String>,
    /// Seeds; each trial uses one as the scene seed.
    pub seeds: Vec<u64>,
    /// Model sources. Default `["reconstructed"]`.
    #[serde(default = "default_models")]
    pub models: Vec<ModelSource>,
    /// Grasp searches. Default `["hierarchical"]`.
    #[serde(default = "default_planners")]
    pub planners: Vec<Search>,
    /// Texture on / off (empty: as the scene says).
    #[serde(default)]
    pub textured: Vec<bool>,
    /// Object friction coefficients to sweep (empty: the scene's).
    #[serde(default)]
    pub friction: Vec<f64>,
    /// Object masses to sweep, kg (empty: the scene's).
    #[serde(default)]
    pub mass_kg: Vec<f64>,
    /// Object pose randomisation.
    #[serde(default)]
    pub pose_jitter: PoseJitter,
    /// Physics time-step divisors to sweep (empty: the scene's `dt_s`):
    /// 4 runs the trial at dt / 4, a convergence check.
    #[serde(default)]
    pub dt_divisor: Vec<u32>,
    /// Solver-iteration factors to sweep (empty: the scene's): 2 runs the
    /// trial with twice the scene's `solver_iterations`.
    #[serde(default)]
    pub solver_iterations_factor: Vec<u32>,
    /// Quantiles of the ranked feasible candidates to execute instead of
    /// the planner's best (0 = the best, 1 = the last ranked; empty: the
    /// best). Executing grasps of every rank is how the suite's
    /// ROC-AUC of F measures whether F predicts the lift: the best
    /// grasps alone nearly all succeed.
    #[serde(default)]
    pub candidate_quantiles: Vec<f64>,
}

fn default_models() -> Vec<ModelSource> {
    vec![ModelSource::Reconstructed]
}

fn default_planners() -> Vec<Search> {
    vec![Search::Hierarchical]
}

/// Everything that defines one trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialParams {
    /// Scene file.
    pub scene: PathBuf,
    /// Scene seed.
    pub seed: u64,
    /// Model source.
    pub model: ModelSource,
    /// Grasp search.
    pub planner: Search,
    /// Texture override.
    pub textured: Option<bool>,
    /// Friction override.
    pub friction: Option<f64>,
    /// Mass override, kg.
    pub mass_kg: Option<f64>,
    /// The pose jitter drawn for this trial: dx, dy (m), dyaw (deg).
    pub jitter: [f64; 3],
    /// Physics time-step divisor, when the suite sweeps it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_divisor: Option<u32>,
    /// Solver-iteration factor, when the suite sweeps it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_iterations_factor: Option<u32>,
    /// The quantile of the ranked feasible candidates executed, when the
    /// suite sweeps it (None: the best).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub candidate_quantile: Option<f64>,
}

impl TrialParams {
    /// The trial's id: unique within a suite, stable across runs.
    pub fn id(&self) -> String {
        let mut s = format!(
            "{}|seed={}|model={}|planner={}",
            self.scene.display(),
            self.seed,
            self.model.name(),
            self.planner.name()
        );
        if let Some(t) = self.textured {
            s += &format!("|textured={t}");
        }
        if let Some(f) = self.friction {
            s += &format!("|friction={f}");
        }
        if let Some(m) = self.mass_kg {
            s += &format!("|mass_kg={m}");
        }
        if let Some(d) = self.dt_divisor {
            s += &format!("|dt_divisor={d}");
        }
        if let Some(f) = self.solver_iterations_factor {
            s += &format!("|solver_iterations_factor={f}");
        }
        if let Some(q) = self.candidate_quantile {
            s += &format!("|candidate_quantile={q}");
        }
        s
    }

    /// The id without the physics settings: the same trial at another
    /// time step or solver setting shares it.
    pub fn physics_free_id(&self) -> String {
        TrialParams {
            dt_divisor: None,
            solver_iterations_factor: None,
            ..self.clone()
        }
        .id()
    }
}

/// A loaded suite: its spec, trials, and a hash of the file.
#[derive(Clone, Debug)]
pub struct Suite {
    /// The file.
    pub path: PathBuf,
    /// As written.
    pub spec: SuiteSpec,
    /// Hash (FNV-1a, hex) of the file's text: results of different suite
    /// files are not merged.
    pub hash: String,
    /// All trials, in order.
    pub trials: Vec<TrialParams>,
}

fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

/// `a/b/../c` -> `a/c` (lexically; ids and reports read better).
fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir
                if matches!(
                    out.components().next_back(),
                    Some(std::path::Component::Normal(_))
                ) =>
            {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// Why a suite could not be loaded, run or merged; every message names
/// the file (and the field).
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// A file cannot be read, parsed, created or written, or does not hold
    /// what it should.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A field of the suite file is invalid.
    #[error("{path}: {field}: {reason}")]
    Field {
        /// The suite file.
        path: PathBuf,
        /// The field (`scenes[0]`, `pose_jitter.xy_m`, ...).
        field: String,
        /// Why.
        reason: String,
    },
    /// A trial's scene is invalid.
    #[error("{0}")]
    Scene(#[from] crate::scene::SceneError),
    /// The same trial is in two results files.
    #[error("trial '{trial}' is in both {first} and {second}")]
    Duplicate {
        /// The trial's id.
        trial: String,
        /// The first file.
        first: PathBuf,
        /// The second file.
        second: PathBuf,
    },
}

/// A [`SuiteError::File`].
fn file_err(path: &Path, reason: impl std::fmt::Display) -> SuiteError {
    SuiteError::File {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// The files a scene entry names, sorted: a path, or a glob pattern
/// (`*`, `?`, `[...]`, `**` for any depth of folders; the `glob` crate's
/// rules) relative to the suite file.
fn expand(base: &Path, entry: &str) -> Result<Vec<PathBuf>, String> {
    let p = normalise(&base.join(entry));
    let pattern = p
        .to_str()
        .ok_or_else(|| format!("'{entry}' is not valid UTF-8"))?;
    if !pattern.contains(['*', '?', '[']) {
        if !p.is_file() {
            return Err(format!("'{entry}': no such file ({})", p.display()));
        }
        return Ok(vec![p]);
    }
    let paths = glob::glob(pattern).map_err(|e| format!("'{entry}': not a valid pattern: {e}"))?;
    let mut out: Vec<PathBuf> = paths
        .filter_map(Result::ok)
        .filter(|q| q.is_file())
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(format!("'{entry}' matches no file"));
    }
    Ok(out)
}

/// Reads and checks a suite file; errors name the file and the field.
pub fn load(path: &Path) -> Result<Suite, SuiteError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| file_err(path, format!("cannot read: {e}")))?;
    let spec: SuiteSpec = toml::from_str(&text).map_err(|e| {
        let at = e
            .span()
            .map(|s| {
                let before = &text[..s.start.min(text.len())];
                format!("line {}: ", before.matches('\n').count() + 1)
            })
            .unwrap_or_default();
        file_err(path, format!("{at}{}", e.message().trim_end()))
    })?;
    let bad = |field: &str, why: String| SuiteError::Field {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: why,
    };
    if spec.scenes.is_empty() {
        return Err(bad("scenes", "lists no scene".into()));
    }
    if spec.seeds.is_empty() {
        return Err(bad("seeds", "lists no seed".into()));
    }
    if spec.models.is_empty() {
        return Err(bad("models", "lists no model source".into()));
    }
    if spec.planners.is_empty() {
        return Err(bad("planners", "lists no planner".into()));
    }
    for (i, f) in spec.friction.iter().enumerate() {
        if !(f.is_finite() && *f > 0.0) {
            return Err(bad(
                &format!("friction[{i}]"),
                format!("{f} is not a positive number"),
            ));
        }
    }
    for (i, m) in spec.mass_kg.iter().enumerate() {
        if !(m.is_finite() && *m > 0.0) {
            return Err(bad(
                &format!("mass_kg[{i}]"),
                format!("{m} is not a positive mass"),
            ));
        }
    }
    for (field, v) in [
        ("dt_divisor", &spec.dt_divisor),
        ("solver_iterations_factor", &spec.solver_iterations_factor),
    ] {
        if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !(1..=16).contains(*x)) {
            return Err(bad(&format!("{field}[{i}]"), format!("{x} is not in 1-16")));
        }
    }
    for (i, q) in spec.candidate_quantiles.iter().enumerate() {
        if !(q.is_finite() && (0.0..=1.0).contains(q)) {
            return Err(bad(
                &format!("candidate_quantiles[{i}]"),
                format!("{q} is not a quantile in 0-1"),
            ));
        }
    }
    let j = spec.pose_jitter;
    if !(j.xy_m.is_finite() && j.xy_m >= 0.0 && j.xy_m <= 0.1) {
        return Err(bad(
            "pose_jitter.xy_m",
            format!("{} is not in 0-0.1 m", j.xy_m),
        ));
    }
    if !(j.yaw_deg.is_finite() && j.yaw_deg >= 0.0 && j.yaw_deg <= 180.0) {
        return Err(bad(
            "pose_jitter.yaw_deg",
            format!("{} is not in 0-180 deg", j.yaw_deg),
        ));
    }
    let mut seen = BTreeSet::new();
    for (i, s) in spec.seeds.iter().enumerate() {
        if !seen.insert(*s) {
            return Err(bad(
                &format!("seeds[{i}]"),
                format!("seed {s} is listed twice"),
            ));
        }
    }
    let base = path.parent().unwrap_or(Path::new("."));
    let mut scenes = Vec::new();
    for (i, e) in spec.scenes.iter().enumerate() {
        for p in expand(base, e).map_err(|w| bad(&format!("scenes[{i}]"), w))? {
            // Every scene must load now, not halfway through the suite.
            crate::scene::load(&p).map_err(|e| bad(&format!("scenes[{i}]"), e.to_string()))?;
            if !scenes.contains(&p) {
                scenes.push(p);
            }
        }
    }
    let textured = each_or_scene(&spec.textured);
    // Physics settings, then the executed candidate's quantile.
    let mut variants: Vec<(Option<u32>, Option<u32>, Option<f64>)> = Vec::new();
    for d in each_or_scene(&spec.dt_divisor) {
        for f in each_or_scene(&spec.solver_iterations_factor) {
            for q in each_or_scene(&spec.candidate_quantiles) {
                variants.push((d, f, q));
            }
        }
    }
    let mut trials = Vec::new();
    for scene in &scenes {
        for &seed in &spec.seeds {
            for &model in &spec.models {
                for &planner in &spec.planners {
                    for &tex in &textured {
                        for fr in each_or_scene(&spec.friction) {
                            for mass in each_or_scene(&spec.mass_kg) {
                                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                                    seed ^ 0x6a17_7e5d_0000_0000,
                                );
                                let mut draw = |a: f64| {
                                    if a > 0.0 {
                                        rng.random_range(-a..=a)
                                    } else {
                                        0.0
                                    }
                                };
                                let jitter = [draw(j.xy_m), draw(j.xy_m), draw(j.yaw_deg)];
                                for &(dt_divisor, solver_iterations_factor, candidate_quantile) in
                                    &variants
                                {
                                    trials.push(TrialParams {
                                        scene: scene.clone(),
                                        seed,
                                        model,
                                        planner,
                                        textured: tex,
                                        friction: fr,
                                        mass_kg: mass,
                                        jitter,
                                        dt_divisor,
                                        solver_iterations_factor,
                                        candidate_quantile,
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(Suite {
        path: path.to_path_buf(),
        hash: fnv1a(&text),
        spec,
        trials,
    })
}

/// A sweep's values as overrides: each of `v`, or one `None` (the
/// scene's own) when it is empty.
fn each_or_scene<T: Copy>(v: &[T]) -> Vec<Option<T>> {
    if v.is_empty() {
        vec![None]
    } else {
        v.iter().copied().map(Some).collect()
    }
}

/// The scene of a trial: the file with the trial's variants applied.
pub fn trial_scene(p: &TrialParams) -> Result<crate::Scene, SuiteError> {
    let text = std::fs::read_to_string(&p.scene)
        .map_err(|e| file_err(&p.scene, format!("cannot read: {e}")))?;
    let mut spec: crate::scene::SceneSpec =
        toml::from_str(&text).map_err(|e| file_err(&p.scene, e.message()))?;
    spec.seed = p.seed;
    if let Some(o) = spec.objects.first_mut() {
        if let Some(t) = p.textured {
            o.textured = t;
        }
        if let Some(f) = p.friction {
            o.friction = Some(f);
        }
        if let Some(m) = p.mass_kg {
            o.mass_kg = Some(m);
            o.density_kg_m3 = None;
        }
        o.position[0] += p.jitter[0];
        o.position[1] += p.jitter[1];
        o.rpy_deg[2] += p.jitter[2];
    }
    if let Some(d) = p.dt_divisor {
        spec.physics.dt_s /= d as f64;
    }
    if let Some(f) = p.solver_iterations_factor {
        spec.physics.solver_iterations *= f as usize;
    }
    Ok(crate::scene::validate(&p.scene, spec)?)
}

/// One line of `results.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Suite name.
    pub suite: String,
    /// Suite file hash.
    pub suite_hash: String,
    /// Trial id.
    pub trial: String,
    /// Index in the suite's trial list.
    pub index: usize,
    /// Resolved parameters.
    pub params: TrialParams,
    /// The trial's outcome (as `graspbed run` prints it).
    pub outcome: serde_json::Value,
    /// Folder of the trial's report images, relative to the results
    /// file's folder (trials of the suite's first seed have them).
    #[serde(default)]
    pub artifacts: Option<String>,
}

/// Runs one trial, writing its report images into `artifacts` if given;
/// never panics (a scene that will not build is an error outcome).
pub fn run_one(p: &TrialParams, artifacts: Option<PathBuf>) -> Outcome {
    match trial_scene(p) {
        Ok(scene) => run_trial(
            &scene,
            &TrialOptions {
                model: p.model,
                seed: Some(p.seed),
                planner: p.planner,
                artifacts,
                candidate_quantile: p.candidate_quantile,
                ..Default::default()
            },
        ),
        Err(e) => Outcome {
            scene: p.scene.display().to_string(),
            seed: p.seed,
            model: p.model.name().into(),
            error: Some(e.to_string()),
            failure: Some(format!("error: {e}")),
            failure_stage: Some("error".into()),
            ..Default::default()
        },
    }
}

/// Options of [`run_suite`].
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    /// Worker threads (0: all cores).
    pub jobs: usize,
    /// Skip the trials already in `results.jsonl`.
    pub resume: bool,
    /// Run only trials whose index is `i mod n` (`(i, n)`, 0-based).
    pub shard: Option<(usize, usize)>,
    /// Replace an existing `results.jsonl` instead of refusing.
    pub overwrite: bool,
    /// Write report images for the trials of the suite's first seed.
    pub images: bool,
}

/// Reads complete result lines of `path` (a line cut by a kill is
/// dropped). Errors name the file and line.
pub fn read_results(path: &Path) -> Result<Vec<TrialRecord>, SuiteError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(file_err(path, format!("cannot read: {e}"))),
    };
    let complete = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        if l.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<TrialRecord>(l) {
            Ok(r) => out.push(r),
            // The last line of a killed run may be cut short.
            Err(_) if i + 1 == lines.len() && !complete => {}
            Err(e) => return Err(file_err(path, format!("line {}: {e}", i + 1))),
        }
    }
    Ok(out)
}

/// What a suite run did.
#[derive(Clone, Debug, Default)]
pub struct SuiteSummary {
    /// Trials in this shard.
    pub planned: usize,
    /// Skipped because already done (`--resume`).
    pub skipped: usize,
    /// Run now.
    pub ran: usize,
    /// Of those, successes.
    pub successes: usize,
    /// Of those, errors.
    pub errors: usize,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Runs `suite` into `out` (see the module doc). Checks that `out` is
/// writable before any work. `progress` gets, per finished trial, how
/// many have finished, how many this run has in all, and one line about
/// the trial.
pub fn run_suite(
    suite: &Suite,
    out: &Path,
    opts: RunOptions,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<SuiteSummary, SuiteError> {
    let t0 = Instant::now();
    std::fs::create_dir_all(out).map_err(|e| file_err(out, format!("cannot create: {e}")))?;
    let probe = out.join(".graspbed_write_test");
    std::fs::write(&probe, b"ok").map_err(|e| file_err(out, format!("not writable: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    let results = out.join("results.jsonl");
    let mut done = BTreeSet::new();
    if opts.resume {
        let old = read_results(&results)?;
        for r in &old {
            if r.suite != suite.spec.name || r.suite_hash != suite.hash {
                return Err(file_err(
                    &results,
                    format!(
                        "holds results of suite '{}' ({}), not of {} ('{}', {})",
                        r.suite,
                        r.suite_hash,
                        suite.path.display(),
                        suite.spec.name,
                        suite.hash
                    ),
                ));
            }
            done.insert(r.trial.clone());
        }
        // Rewrite without a cut last line before appending.
        let mut text = String::new();
        for r in &old {
            text += &serde_json::to_string(r).map_err(|e| file_err(&results, e))?;
            text.push('\n');
        }
        let tmp = out.join("results.jsonl.tmp");
        std::fs::write(&tmp, text).map_err(|e| file_err(&tmp, e))?;
        std::fs::rename(&tmp, &results).map_err(|e| file_err(&results, e))?;
    } else if results.exists() && opts.overwrite {
        std::fs::remove_file(&results).map_err(|e| file_err(&results, e))?;
    } else if results.exists() {
        return Err(file_err(
            &results,
            "exists: pass --resume to continue it, --overwrite to replace it, or choose another --out",
        ));
    }
    let mine: Vec<(usize, &TrialParams)> = suite
        .trials
        .iter()
        .enumerate()
        .filter(|(i, _)| opts.shard.is_none_or(|(k, n)| i % n == k))
        .collect();
    let todo: Vec<(usize, &TrialParams)> = mine
        .iter()
        .filter(|(_, p)| !done.contains(&p.id()))
        .copied()
        .collect();
    let mut summary = SuiteSummary {
        planned: mine.len(),
        skipped: mine.len() - todo.len(),
        ..Default::default()
    };
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&results)
        .map_err(|e| file_err(&results, e))?;
    let jobs = if opts.jobs == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        opts.jobs
    }
    .min(todo.len().max(1));
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<(usize, &TrialParams, Outcome)>();
    let mut write_err = None;
    std::thread::scope(|s| {
        for _ in 0..jobs {
            let tx = tx.clone();
            let (next, todo) = (&next, &todo);
            s.spawn(move || loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(i, p)) = todo.get(k) else { break };
                let art = (Some(&p.seed) == suite.spec.seeds.first() && opts.images)
                    .then(|| out.join(format!("trials/{i:05}")));
                let o = run_one(p, art);
                if tx.send((i, p, o)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        let n = todo.len();
        for (k, (i, p, o)) in rx.iter().enumerate() {
            let rec = TrialRecord {
                suite: suite.spec.name.clone(),
                suite_hash: suite.hash.clone(),
                trial: p.id(),
                index: i,
                params: p.clone(),
                artifacts: (!o.artifacts.is_empty()).then(|| format!("trials/{i:05}")),
                outcome: serde_json::to_value(&o).unwrap_or(serde_json::Value::Null),
            };
            let line = serde_json::to_string(&rec).unwrap_or_default();
            if let Err(e) = writeln!(file, "{line}").and_then(|_| file.flush()) {
                write_err.get_or_insert(file_err(&results, e));
            }
            summary.ran += 1;
            summary.successes += o.success as usize;
            summary.errors += o.error.is_some() as usize;
            let el = t0.elapsed().as_secs_f64();
            let eta = el / (k + 1) as f64 * (n - k - 1) as f64;
            progress(
                k + 1,
                n,
                &format!(
                    "[{}/{}] {} {} ({:.1} s; eta {:.0} s)",
                    k + 1,
                    n,
                    p.id(),
                    if o.success {
                        "success".to_string()
                    } else {
                        format!("failed: {}", o.failure.as_deref().unwrap_or("?"))
                    },
                    o.wall_s,
                    eta
                ),
            );
        }
    });
    if let Some(e) = write_err {
        return Err(e);
    }
    summary.wall_s = t0.elapsed().as_secs_f64();
    Ok(summary)
}

/// Combines shards' results files into `out`: every record must come from
/// the same suite (name and hash), and no trial may appear twice. Returns
/// the number of records written.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<usize, SuiteError> {
    let mut by_trial: BTreeMap<String, (PathBuf, TrialRecord)> = BTreeMap::new();
    let mut suite: Option<(String, String, PathBuf)> = None;
    for p in inputs {
        if !p.exists() {
            return Err(file_err(p, "no such file"));
        }
        for r in read_results(p)? {
            match &suite {
                None => suite = Some((r.suite.clone(), r.suite_hash.clone(), p.clone())),
                Some((n, h, first)) if *n != r.suite || *h != r.suite_hash => {
                    return Err(file_err(
                        p,
                        format!(
                            "results of suite '{}' ({}) do not match {} (suite '{n}', {h})",
                            r.suite,
                            r.suite_hash,
                            first.display()
                        ),
                    ))
                }
                _ => {}
            }
            if let Some((q, _)) = by_trial.get(&r.trial) {
                return Err(SuiteError::Duplicate {
                    trial: r.trial.clone(),
                    first: q.clone(),
                    second: p.clone(),
                });
            }
            by_trial.insert(r.trial.clone(), (p.clone(), r));
        }
    }
    let mut recs: Vec<&TrialRecord> = by_trial.values().map(|v| &v.1).collect();
    recs.sort_by_key(|r| r.index);
    let mut text = String::new();
    for r in &recs {
        text += &serde_json::to_string(r).map_err(|e| file_err(out, e))?;
        text.push('\n');
    }
    std::fs::write(out, text).map_err(|e| file_err(out, e))?;
    Ok(recs.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch folder named after `tag`, the path of a suite file in it,
    /// and the paper box's scene path (quoted for TOML).
    fn scratch_suite(tag: &str) -> (PathBuf, PathBuf, String) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let dir = std::env::temp_dir().join(format!("graspbed-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let suite = dir.join("s.toml");
        let scene = format!(
            "{:?}",
            root.join("scenes/paper/box.toml").display().to_string()
        );
        (dir, suite, scene)
    }

    #[test]
    fn physics_sweeps_multiply_the_trials_and_change_only_dt_and_iterations() {
        let (dir, suite, scene) = scratch_suite("physics");
        std::fs::write(
            &suite,
            format!(
                "name = \"p\"\nscenes = [{scene}]\nseeds = [1]\nmodels = [\"oracle\"]\ndt_divisor = [1, 4]\nsolver_iterations_factor = [1, 2]\n"
            ),
        )
        .unwrap();
        let s = load(&suite).unwrap();
        assert_eq!(s.trials.len(), 4);
        let ids: BTreeSet<String> = s.trials.iter().map(TrialParams::id).collect();
        assert_eq!(ids.len(), 4);
        let free: BTreeSet<String> = s.trials.iter().map(TrialParams::physics_free_id).collect();
        assert_eq!(free.len(), 1);
        let base = trial_scene(&s.trials[0]).unwrap();
        let fine = s
            .trials
            .iter()
            .find(|t| t.dt_divisor == Some(4) && t.solver_iterations_factor == Some(2))
            .unwrap();
        let fine = trial_scene(fine).unwrap();
        assert!((fine.physics.dt_s * 4.0 - base.physics.dt_s).abs() < 1e-12);
        assert_eq!(
            fine.physics.solver_iterations,
            2 * base.physics.solver_iterations
        );
        assert_eq!(
            fine.objects[0].world_from_object,
            base.objects[0].world_from_object
        );
        // Out of range is an error naming the field.
        std::fs::write(
            &suite,
            "name = \"p\"\nscenes = [\"x.toml\"]\nseeds = [1]\ndt_divisor = [0]\n",
        )
        .unwrap();
        let e = load(&suite).unwrap_err().to_string();
        assert!(e.contains("dt_divisor[0]"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn candidate_quantiles_multiply_the_trials_and_out_of_range_ones_are_named() {
        let (dir, suite, scene) = scratch_suite("ranks");
        let write = |q: &str| {
            std::fs::write(
                &suite,
                format!(
                    "name = \"r\"\nscenes = [{scene}]\nseeds = [1, 2]\nmodels = [\"oracle\"]\ncandidate_quantiles = {q}\n"
                ),
            )
            .unwrap()
        };
        write("[0.0, 0.5, 1.0]");
        let s = load(&suite).unwrap();
        assert_eq!(s.trials.len(), 6);
        let ids: BTreeSet<String> = s.trials.iter().map(TrialParams::id).collect();
        assert_eq!(ids.len(), 6);
        assert!(ids.iter().any(|i| i.ends_with("|candidate_quantile=0.5")));
        let qs: BTreeSet<String> = s
            .trials
            .iter()
            .map(|t| format!("{:?}", t.candidate_quantile))
            .collect();
        assert_eq!(qs.len(), 3);
        for (bad, field) in [
            ("[0.5, 1.5]", "candidate_quantiles[1]"),
            ("[nan]", "candidate_quantiles[0]"),
        ] {
            write(bad);
            let e = load(&suite).unwrap_err().to_string();
            assert!(e.contains(field) && e.contains("quantile"), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn scene_patterns_match_files_at_any_depth() {
        let dir = std::env::temp_dir().join(format!("graspbed-glob-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for f in ["a/box.toml", "a/bix.toml", "a/box.json", "b/c/cup.toml"] {
            let p = dir.join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(&p, "").unwrap();
        }
        let names = |entry: &str| -> Vec<String> {
            expand(&dir, entry)
                .unwrap()
                .iter()
                .map(|p| p.strip_prefix(&dir).unwrap().display().to_string())
                .collect()
        };
        assert_eq!(names("a/*.toml"), ["a/bix.toml", "a/box.toml"]);
        assert_eq!(names("a/b?x.toml"), ["a/bix.toml", "a/box.toml"]);
        assert_eq!(
            names("**/*.toml"),
            ["a/bix.toml", "a/box.toml", "b/c/cup.toml"]
        );
        assert_eq!(names("a/box.json"), ["a/box.json"]);
        assert!(expand(&dir, "a/*.obj")
            .unwrap_err()
            .contains("matches no file"));
        assert!(expand(&dir, "a/[.toml")
            .unwrap_err()
            .contains("not a valid pattern"));
        assert!(expand(&dir, "nope.toml")
            .unwrap_err()
            .contains("no such file"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
