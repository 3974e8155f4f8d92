//! The suite report: success rates (Wilson 95 % intervals) per object and
//! model, failure counts per stage and reason, the reconstructed - oracle
//! gap, the planner's score against the outcome (ROC-AUC of F), stage
//! timings (median, p90), reconstruction metrics per object and the paper's
//! Fig. 9 table. Written as `summary.json` and a self-contained
//! `index.html` (inline SVG plots drawn with `plotters`, no external files
//! or scripts).

use std::collections::BTreeMap;
use std::path::Path;

use maud::{Markup, PreEscaped};
use plotters::prelude::*;
use serde::Serialize;
use serde_json::Value;

use crate::eval::summary::ReconSummary;
use crate::suite::TrialRecord;

/// A success rate with its Wilson score interval (95 %).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Rate {
    /// Trials.
    pub n: usize,
    /// Successes.
    pub successes: usize,
    /// successes / n (NaN for n = 0).
    pub rate: f64,
    /// Lower end of the Wilson 95 % interval.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The results could not be read.
    #[error("{0}")]
    Results(#[from] crate::suite::SuiteError),
    /// A report file could not be written, or the results hold nothing.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        reason: String,
    },
    /// A plot could not be drawn.
    #[error("plot: {0}")]
    Plot(String),
}

fn file_err(path: &Path, reason: impl std::fmt::Display) -> ReportError {
    ReportError::File {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

fn plot_err(e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot(e.to_string())
}

/// A rate as "k/n = r % [lo, hi]" (Wilson 95 %).
pub fn rate_text(r: &Rate) -> String {
    if r.n == 0 {
        return "-".into();
    }
    format!(
        "{}/{} = {:.0} % [{:.0}, {:.0}]",
        r.successes,
        r.n,
        100.0 * r.rate,
        100.0 * r.lo,
        100.0 * r.hi
    )
}

/// The summary as Markdown (`summary.md`, for `docs/RESULTS.md`): success
/// per model and per object with Wilson 95 % intervals, failures per stage
/// and reason, ROC-AUC of F, stage timings and reconstruction metrics.
pub fn markdown(s: &Summary) -> String {
    use std::fmt::Write as _;
    let mut m = String::new();
    let models: Vec<&String> = s.by_model.keys().collect();
    let _ = writeln!(
        m,
        "Suite {}, {} trials.\n\n| model | success |\n|---|---|",
        s.suites.join(", "),
        s.trials
    );
    for (k, r) in &s.by_model {
        let _ = writeln!(m, "| {k} | {} |", rate_text(r));
    }
    let _ = writeln!(
        m,
        "\n| object | {} |\n|---|{}",
        models
            .iter()
            .map(|k| k.as_str())
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(models.len())
    );
    for (o, rates) in &s.by_object {
        let cells: Vec<String> = models
            .iter()
            .map(|k| rates.get(*k).map(rate_text).unwrap_or_else(|| "-".into()))
            .collect();
        let _ = writeln!(m, "| {o} | {} |", cells.join(" | "));
    }
    for (name, rows) in [
        ("family", &s.by_family),
        ("grade", &s.by_grade),
        ("texture", &s.by_texture),
        ("physics", &s.by_physics),
        ("candidate", &s.by_candidate),
    ] {
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(
            m,
            "\n| {name} | {} |\n|---|{}",
            models
                .iter()
                .map(|k| k.as_str())
                .collect::<Vec<_>>()
                .join(" | "),
            "---|".repeat(models.len())
        );
        for (k, rates) in rows {
            let cells: Vec<String> = models
                .iter()
                .map(|mk| rates.get(*mk).map(rate_text).unwrap_or_else(|| "-".into()))
                .collect();
            let _ = writeln!(m, "| {k} | {} |", cells.join(" | "));
        }
    }
    if !s.physics_agreement.is_empty() {
        let _ = writeln!(
            m,
            "\n| physics | model | same outcome as at the scene's settings |\n|---|---|---|"
        );
        for (label, per) in &s.physics_agreement {
            for (mk, (agree, n)) in per {
                let _ = writeln!(
                    m,
                    "| {label} | {mk} | {agree}/{n} = {:.0} % |",
                    100.0 * *agree as f64 / (*n).max(1) as f64
                );
            }
        }
    }
    let _ = writeln!(
        m,
        "\n| model | failures per stage | ROC-AUC of F [95 %] (grasps ranked, failed) | ROC-AUC of the load factor | ROC-AUC of the true lever |\n|---|---|---|---|---|"
    );
    for k in &models {
        let stages = s
            .failure_stages
            .get(*k)
            .map(|st| {
                st.iter()
                    .map(|(a, n)| format!("{a} {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default();
        let auc_of = |by_model: &BTreeMap<String, Option<f64>>| {
            auc_cell(by_model.get(*k).copied().flatten())
        };
        let (n, failed) = s.f_auc_counts.get(*k).copied().unwrap_or_default();
        let auc = auc_with_interval(s.f_auc.get(*k).copied().flatten(), n, failed);
        let load = auc_of(&s.load_factor_auc);
        let lever = auc_of(&s.true_lever_auc);
        let _ = writeln!(
            m,
            "| {k} | {stages} | {auc} ({n}, {failed}) | {load} | {lever} |"
        );
    }
    let _ = writeln!(m, "\n| failure reason | trials |\n|---|---|");
    for (r, n) in &s.failure_reasons {
        let text = s.failure_reason_text.get(r).unwrap_or(r);
        let _ = writeln!(m, "| {} | {n} |", text.replace('|', "/"));
    }
    let _ = writeln!(
        m,
        "\n| timing | unit | n | median | p90 |\n|---|---|---|---|---|"
    );
    for (k, t) in &s.timings {
        let (label, unit) = timing_label(k);
        let _ = writeln!(
            m,
            "| {label} | {} | {} | {:.3} | {:.3} |",
            unit.name(),
            t.n,
            t.median,
            t.p90
        );
    }
    let _ = writeln!(
        m,
        "\n| object | ATE mm | accuracy mm | completeness % | stations merged |\n|---|---|---|---|---|"
    );
    for (o, r) in &s.reconstruction {
        let _ = writeln!(
            m,
            "| {o} | {:.2} | {:.2} | {:.1} | {:.1} |",
            r.ate_mm, r.accuracy_mm, r.completeness_pct, r.stations_merged
        );
    }
    m
}

/// The Wilson score interval (z = 1.96) of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> Rate {
    if n == 0 {
        return Rate {
            rate: f64::NAN,
            lo: f64::NAN,
            hi: f64::NAN,
            ..Default::default()
        };
    }
    let z = 1.96f64;
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let den = 1.0 + z * z / nf;
    let centre = (p + z * z / (2.0 * nf)) / den;
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / den;
    Rate {
        n,
        successes: k,
        rate: p,
        lo: (centre - half).max(0.0),
        hi: (centre + half).min(1.0),
    }
}

/// A ROC-AUC for a table cell: two decimals, or "-" when undefined.
fn auc_cell(a: Option<f64>) -> String {
    a.map_or("-".to_string(), |a| format!("{a:.2}"))
}

/// A 95 % interval of a ROC-AUC `a` over `n_pos` successes and `n_neg`
/// failures: `a` +- 1.96 standard errors by Hanley and McNeil's
/// formula ("The meaning and use of the area under a receiver operating
/// characteristic (ROC) curve", Radiology 143, 1982, eq. 1: with
/// Q1 = a / (2 - a), Q2 = 2 a^2 / (1 + a), the variance is
/// (a (1 - a) + (n_pos - 1)(Q1 - a^2) + (n_neg - 1)(Q2 - a^2)) /
/// (n_pos n_neg)), clipped to [0, 1]. Written here: the statistics crates
/// kept give no AUC interval, and the formula is three lines. None
/// without both classes.
pub fn auc_interval(a: f64, n_pos: usize, n_neg: usize) -> Option<[f64; 2]> {
    if n_pos == 0 || n_neg == 0 || !a.is_finite() {
        return None;
    }
    let (p, n) = (n_pos as f64, n_neg as f64);
    let q1 = a / (2.0 - a);
    let q2 = 2.0 * a * a / (1.0 + a);
    let var = (a * (1.0 - a) + (p - 1.0) * (q1 - a * a) + (n - 1.0) * (q2 - a * a)) / (p * n);
    let half = 1.96 * var.max(0.0).sqrt();
    Some([(a - half).max(0.0), (a + half).min(1.0)])
}

/// A ROC-AUC with its 95 % interval ([`auc_interval`]) for a table cell:
/// "0.77 [0.64, 0.90]", or "-" when undefined.
fn auc_with_interval(a: Option<f64>, n: usize, failed: usize) -> String {
    match a {
        Some(a) => match auc_interval(a, n - failed, failed) {
            Some([lo, hi]) => format!("{a:.2} [{lo:.2}, {hi:.2}]"),
            None => format!("{a:.2}"),
        },
        None => "-".into(),
    }
}

/// ROC-AUC of a score where LOWER means "predicts success": the chance
/// that a random success scored lower than a random failure (ties half).
/// None without both classes.
pub fn auc_lower_is_better(scores: &[(f64, bool)]) -> Option<f64> {
    let pos: Vec<f64> = scores.iter().filter(|s| s.1).map(|s| s.0).collect();
    let neg: Vec<f64> = scores.iter().filter(|s| !s.1).map(|s| s.0).collect();
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    let mut acc = 0.0;
    for p in &pos {
        for n in &neg {
            acc += if p < n {
                1.0
            } else if p == n {
                0.5
            } else {
                0.0
            };
        }
    }
    Some(acc / (pos.len() * neg.len()) as f64)
}

/// Median and 90th percentile.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Spread {
    /// Samples.
    pub n: usize,
    /// Median.
    pub median: f64,
    /// 90th percentile.
    pub p90: f64,
}

fn spread(mut v: Vec<f64>) -> Spread {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return Spread {
            n: 0,
            median: f64::NAN,
            p90: f64::NAN,
        };
    }
    Spread {
        n: v.len(),
        median: crate::math::quantile(&mut v, 0.5),
        p90: crate::math::quantile(&mut v, 0.9),
    }
}

fn num(v: &Value, path: &[&str]) -> Option<f64> {
    let mut v = v;
    for k in path {
        v = v.get(k)?;
    }
    v.as_f64()
}

/// A failure reason with the numbers taken out, so that like failures
/// count together ("plan: no feasible grasp among # candidates ...").
pub fn reason_key(failure: &str) -> String {
    split_numbers(failure).0
}

/// A failure reason's head (the text before " (", trimmed) with each
/// number replaced by `#`, and the numbers in order. A point belongs to a
/// number only between digits ("0.5", not the "..=" of a range).
fn split_numbers(failure: &str) -> (String, Vec<f64>) {
    let head: Vec<char> = failure
        .split(" (")
        .next()
        .unwrap_or(failure)
        .chars()
        .collect();
    let mut key = String::new();
    let mut nums = Vec::new();
    let mut cur = String::new();
    for (i, &c) in head.iter().enumerate() {
        let decimal =
            c == '.' && !cur.is_empty() && head.get(i + 1).is_some_and(|d| d.is_ascii_digit());
        if c.is_ascii_digit() || decimal {
            if cur.is_empty() {
                key.push('#');
            }
            cur.push(c);
        } else {
            if !cur.is_empty() {
                nums.push(cur.parse().unwrap_or(f64::NAN));
                cur.clear();
            }
            key.push(c);
        }
    }
    if !cur.is_empty() {
        nums.push(cur.parse().unwrap_or(f64::NAN));
    }
    (key.trim().to_string(), nums)
}

/// Reconstruction metrics of one object (means over its reconstructed
/// trials that got that far).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReconRow {
    /// Trials with a reconstruction.
    pub n: usize,
    /// Mean ATE, mm.
    pub ate_mm: f64,
    /// Mean |scale error|, %.
    pub scale_error_pct: f64,
    /// Mean dense accuracy, mm.
    pub accuracy_mm: f64,
    /// Mean completeness, %.
    pub completeness_pct: f64,
    /// Mean completeness over the well-seen surface, %.
    pub completeness_well_seen_pct: f64,
    /// Mean completeness over the whole true surface, seen or not, %.
    pub completeness_whole_pct: f64,
    /// Mean completeness by the best view's angle (0-45, 45-60, 60-75,
    /// 75-90 deg), %.
    pub completeness_by_view_angle_pct: [f64; 4],
    /// Mean normal error, deg.
    pub normal_error_deg: f64,
    /// Mean reconstructed surface voxels.
    pub surface_voxels: f64,
    /// Mean observation stations merged into the model (of those
    /// observed).
    pub stations_merged: f64,
    /// Mean observation stations observed.
    pub stations: f64,
}

/// The paper's Fig. 9 row for one object, ours next to theirs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Fig9Row {
    /// Object.
    pub object: String,
    /// Model the row is from.
    pub model: String,
    /// Surface voxels of the model planned on (median).
    pub points: f64,
    /// Candidates evaluated by the hierarchical search (median).
    pub candidates: f64,
    /// Planning time with the hierarchy, ms (median).
    pub time_a_ms: f64,
    /// Planning time of the flat search, ms (median; NaN if the suite
    /// has no flat trials).
    pub time_b_ms: f64,
    /// The paper's points, candidates, time A (s) and time B (s).
    pub paper: Option<(u32, u32, f64, f64)>,
}

/// A trial's physics setting as a label: `dt/D, Fx iterations` (1 where
/// the suite does not sweep it).
fn physics_label(p: &crate::suite::TrialParams) -> String {
    format!(
        "dt/{}, {}x iterations",
        p.dt_divisor.unwrap_or(1),
        p.solver_iterations_factor.unwrap_or(1)
    )
}

/// One failed trial, for the report's list.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FailedTrial {
    /// Trial id.
    pub trial: String,
    /// Object.
    pub object: String,
    /// Model source.
    pub model: String,
    /// Seed.
    pub seed: u64,
    /// The stage that failed (`error` for a broken trial).
    pub stage: String,
    /// The failure or error, as the trial gave it.
    pub reason: String,
}

/// The numbers of a failure reason, in order (as [`reason_key`] takes
/// them out).
fn reason_numbers(failure: &str) -> Vec<f64> {
    split_numbers(failure).1
}

/// A reason key with each `#` replaced by the range its numbers took.
fn reason_with_ranges(key: &str, numbers: &[Vec<f64>]) -> String {
    let mut out = String::new();
    let mut k = 0;
    for c in key.chars() {
        if c != '#' {
            out.push(c);
            continue;
        }
        let v: Vec<f64> = numbers
            .iter()
            .filter_map(|n| n.get(k).copied())
            .filter(|x| x.is_finite())
            .collect();
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let fmt = |x: f64| {
            if x.fract() == 0.0 {
                format!("{x:.0}")
            } else if x.abs() < 1.0 {
                format!("{x:.3}")
            } else {
                format!("{x:.1}")
            }
        };
        out.push_str(&match v.len() {
            0 => "?".to_string(),
            _ if lo == hi => fmt(lo),
            _ => format!("{}-{}", fmt(lo), fmt(hi)),
        });
        k += 1;
    }
    out
}

/// Everything in the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    /// Suite name(s).
    pub suites: Vec<String>,
    /// Trials read.
    pub trials: usize,
    /// Success per model source, all objects.
    pub by_model: BTreeMap<String, Rate>,
    /// Success per object and model source.
    pub by_object: BTreeMap<String, BTreeMap<String, Rate>>,
    /// Success per object family and model source (objects whose scene
    /// names a `family`).
    pub by_family: BTreeMap<String, BTreeMap<String, Rate>>,
    /// Success per difficulty grade (`grade N`) and model source.
    pub by_grade: BTreeMap<String, BTreeMap<String, Rate>>,
    /// Success of textured and texture-less objects per model source.
    pub by_texture: BTreeMap<String, BTreeMap<String, Rate>>,
    /// Success per physics setting (`dt/4, 2x iterations`, ...) and model,
    /// when the suite sweeps them.
    pub by_physics: BTreeMap<String, BTreeMap<String, Rate>>,
    /// Success per executed candidate's quantile of the ranked feasible
    /// ones (`F rank quantile 0.50`) and model, when the suite sweeps it.
    pub by_candidate: BTreeMap<String, BTreeMap<String, Rate>>,
    /// Per physics setting other than the scene's own, and model: trials
    /// whose outcome (success or not) agrees with the same trial at the
    /// scene's settings, and trials compared.
    pub physics_agreement: BTreeMap<String, BTreeMap<String, (usize, usize)>>,
    /// Each object's family and grade, where its scene names them.
    pub object_class: BTreeMap<String, (String, Option<u32>)>,
    /// Every failed trial: id, object, model, seed, stage and reason.
    pub failed_trials: Vec<FailedTrial>,
    /// Reconstructed minus oracle success rate per object (what perception
    /// costs), where both ran.
    pub perception_gap: BTreeMap<String, f64>,
    /// Failures per stage, per model source.
    pub failure_stages: BTreeMap<String, BTreeMap<String, usize>>,
    /// Failures per reason (numbers taken out: [`reason_key`]).
    pub failure_reasons: BTreeMap<String, usize>,
    /// Each reason key with its numbers as the range they took
    /// ("slipped 11-23 mm in the hand"), for display.
    pub failure_reason_text: BTreeMap<String, String>,
    /// ROC-AUC of the executed candidate's F for success, per model
    /// source (0.5: F says nothing; 1: lower F always succeeded; None:
    /// no failure or no success to rank).
    pub f_auc: BTreeMap<String, Option<f64>>,
    /// Per model source: the executed grasps with an F that the AUC
    /// ranks, and how many of them failed.
    pub f_auc_counts: BTreeMap<String, (usize, usize)>,
    /// ROC-AUC of the executed candidate's load factor lambda (which F5
    /// penalises; lower predicting success) for success, per model source, over the
    /// executed grasps that record one.
    pub load_factor_auc: BTreeMap<String, Option<f64>>,
    /// ROC-AUC of the true centre of mass's lever about the executed
    /// closing axis (`grasp.true_lever_m`, the judge's; lower predicting
    /// success), per model source: how much of the outcome the weight's
    /// lever alone explains, against the model's own lever's.
    pub true_lever_auc: BTreeMap<String, Option<f64>>,
    /// Stage timings (median, p90): trial wall s, planning ms, observe s,
    /// reconstruction ms, dense ms.
    pub timings: BTreeMap<String, Spread>,
    /// Reconstruction metrics per object.
    pub reconstruction: BTreeMap<String, ReconRow>,
    /// The paper's Fig. 9, ours next to theirs.
    pub fig9: Vec<Fig9Row>,
}

fn paper_fig9(object: &str) -> Option<(u32, u32, f64, f64)> {
    match object {
        "box" => Some((807, 64, 0.96, 9.3)),
        "cup" => Some((986, 37, 1.01, 6.3)),
        "toy" => Some((966, 49, 0.94, 6.7)),
        "stapler" => Some((934, 48, 0.86, 7.2)),
        "ornament" => Some((1531, 58, 1.36, 16.3)),
        _ => None,
    }
}

/// Per (object, model): surface voxels, hierarchical candidates,
/// hierarchical planning ms, flat planning ms.
type Fig9Samples = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

/// Computes the summary of the result records.
pub fn summarise(records: &[TrialRecord]) -> Summary {
    let mut s = Summary {
        trials: records.len(),
        ..Default::default()
    };
    let mut suites: Vec<String> = records.iter().map(|r| r.suite.clone()).collect();
    suites.sort();
    suites.dedup();
    s.suites = suites;
    let obj = |r: &TrialRecord| {
        r.outcome["object"]
            .as_str()
            .filter(|o| !o.is_empty())
            .map(str::to_string)
            .unwrap_or_else(|| {
                r.params
                    .scene
                    .file_stem()
                    .map(|x| x.to_string_lossy().to_string())
                    .unwrap_or_default()
            })
    };
    let model = |r: &TrialRecord| r.params.model.name().to_string();
    let ok = |r: &TrialRecord| r.outcome["success"].as_bool().unwrap_or(false);
    let mut counts: BTreeMap<(String, String), (usize, usize)> = BTreeMap::new();
    let mut per_model: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut scores: BTreeMap<String, Vec<(f64, bool)>> = BTreeMap::new();
    let mut loads: BTreeMap<String, Vec<(f64, bool)>> = BTreeMap::new();
    let mut levers: BTreeMap<String, Vec<(f64, bool)>> = BTreeMap::new();
    let mut times: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    let mut recon: BTreeMap<String, Vec<ReconSummary>> = BTreeMap::new();
    let mut fig9: BTreeMap<(String, String), Fig9Samples> = BTreeMap::new();
    let mut classes: BTreeMap<(&'static str, String, String), (usize, usize)> = BTreeMap::new();
    let mut reason_nums: BTreeMap<String, Vec<Vec<f64>>> = BTreeMap::new();
    // (physics-free id) -> physics label -> (model, success).
    let mut by_setting: BTreeMap<String, BTreeMap<String, (String, bool)>> = BTreeMap::new();
    for r in records {
        let (o, m, success) = (obj(r), model(r), ok(r));
        let target = &r.outcome["target"];
        let family = target["family"].as_str().map(str::to_string);
        let grade = target["grade"].as_u64().map(|g| g as u32);
        let textured = target["textured"].as_bool();
        if let Some(f) = &family {
            s.object_class.insert(o.clone(), (f.clone(), grade));
        }
        if r.params.dt_divisor.is_some() || r.params.solver_iterations_factor.is_some() {
            let label = physics_label(&r.params);
            let c = classes
                .entry(("physics", label.clone(), m.clone()))
                .or_default();
            c.0 += 1;
            c.1 += success as usize;
            by_setting
                .entry(r.params.physics_free_id())
                .or_default()
                .insert(label, (m.clone(), success));
        }
        let class_keys = [
            ("family", family.clone()),
            ("grade", grade.map(|g| format!("grade {g}"))),
            (
                "texture",
                textured.map(|t| if t { "textured" } else { "texture-less" }.to_string()),
            ),
            (
                "candidate",
                r.params
                    .candidate_quantile
                    .map(|q| format!("F rank quantile {q:.2}")),
            ),
        ];
        for (kind, key) in class_keys {
            if let Some(key) = key {
                let c = classes.entry((kind, key, m.clone())).or_default();
                c.0 += 1;
                c.1 += success as usize;
            }
        }
        let c = counts.entry((o.clone(), m.clone())).or_default();
        c.0 += 1;
        c.1 += success as usize;
        let c = per_model.entry(m.clone()).or_default();
        c.0 += 1;
        c.1 += success as usize;
        if !success {
            let stage = r.outcome["failure_stage"].as_str().unwrap_or("unknown");
            *s.failure_stages
                .entry(m.clone())
                .or_default()
                .entry(stage.to_string())
                .or_default() += 1;
            let why = r.outcome["failure"]
                .as_str()
                .or_else(|| r.outcome["error"].as_str())
                .unwrap_or("unknown");
            *s.failure_reasons.entry(reason_key(why)).or_default() += 1;
            reason_nums
                .entry(reason_key(why))
                .or_default()
                .push(reason_numbers(why));
            s.failed_trials.push(FailedTrial {
                trial: r.trial.clone(),
                object: o.clone(),
                model: m.clone(),
                seed: r.params.seed,
                stage: stage.to_string(),
                reason: why.to_string(),
            });
        }
        let executed = r.outcome["grasp"].is_object()
            && !matches!(
                r.outcome["failure_stage"].as_str(),
                Some("reach") | Some("error")
            );
        // The executed candidate's F (records from before it was kept:
        // the best's, which fallbacks could differ from).
        let f = if r.outcome["plan"]["executed_rank"].is_u64() {
            num(&r.outcome, &["plan", "executed_f"])
        } else {
            num(&r.outcome, &["plan", "best", "f"])
        };
        if let (true, Some(f)) = (executed, f) {
            scores.entry(m.clone()).or_default().push((f, success));
        }
        let load = num(&r.outcome, &["plan", "executed_load_factor"]).filter(|l| l.is_finite());
        if let (true, Some(l)) = (executed, load) {
            loads.entry(m.clone()).or_default().push((l, success));
        }
        let lever = num(&r.outcome, &["grasp", "true_lever_m"]).filter(|l| l.is_finite());
        if let (true, Some(l)) = (executed, lever) {
            levers.entry(m.clone()).or_default().push((l, success));
        }
        trial_times(r, &mut times);
        // The typed reconstruction record (None: not reconstructed, or a
        // record this build cannot read).
        let rc: Option<ReconSummary> =
            serde_json::from_value(r.outcome["reconstruction"].clone()).unwrap_or(None);
        if let Some(rc) = rc {
            for (key, v) in [
                ("observe_s", Some(rc.sparse.observe_s)),
                ("sparse_ms", Some(rc.sparse.reconstruct_ms)),
                ("klt_ms_per_frame", Some(rc.sparse.klt_ms_per_frame)),
                ("dense_ms", rc.dense.dense_ms),
            ] {
                if let Some(v) = v {
                    times.entry(key).or_default().push(v);
                }
            }
            recon.entry(o.clone()).or_default().push(rc);
        }
        if let Some(plan) = r.outcome["plan"].as_object() {
            let e = fig9.entry((o.clone(), m.clone())).or_default();
            let pts = plan.get("surface_voxels").and_then(Value::as_f64);
            let cand = plan.get("candidates").and_then(Value::as_f64);
            let t = plan.get("planning_ms").and_then(Value::as_f64);
            if let (Some(pts), Some(cand), Some(t)) = (pts, cand, t) {
                e.0.push(pts);
                if r.params.planner == crate::planning::grasp_plan::Search::Hierarchical {
                    e.1.push(cand);
                    e.2.push(t);
                } else {
                    e.3.push(t);
                }
            }
        }
    }
    for ((o, m), (n, k)) in &counts {
        s.by_object
            .entry(o.clone())
            .or_default()
            .insert(m.clone(), wilson(*k, *n));
    }
    for (m, (n, k)) in &per_model {
        s.by_model.insert(m.clone(), wilson(*k, *n));
    }
    for ((kind, key, m), (n, k)) in classes {
        let table = match kind {
            "family" => &mut s.by_family,
            "grade" => &mut s.by_grade,
            "physics" => &mut s.by_physics,
            "candidate" => &mut s.by_candidate,
            _ => &mut s.by_texture,
        };
        table.entry(key).or_default().insert(m, wilson(k, n));
    }
    let base = physics_label(&crate::suite::TrialParams {
        dt_divisor: Some(1),
        solver_iterations_factor: Some(1),
        ..records[0].params.clone()
    });
    for settings in by_setting.values() {
        let Some((_, ok0)) = settings.get(&base) else {
            continue;
        };
        for (label, (m, ok)) in settings.iter().filter(|(l, _)| **l != base) {
            let e = s
                .physics_agreement
                .entry(label.clone())
                .or_default()
                .entry(m.clone())
                .or_default();
            e.0 += (ok == ok0) as usize;
            e.1 += 1;
        }
    }
    for (key, nums) in &reason_nums {
        s.failure_reason_text
            .insert(key.clone(), reason_with_ranges(key, nums));
    }
    for (o, rates) in &s.by_object {
        if let (Some(a), Some(b)) = (rates.get("reconstructed"), rates.get("oracle")) {
            s.perception_gap.insert(o.clone(), a.rate - b.rate);
        }
    }
    for (m, v) in &scores {
        s.f_auc.insert(m.clone(), auc_lower_is_better(v));
        let failed = v.iter().filter(|x| !x.1).count();
        s.f_auc_counts.insert(m.clone(), (v.len(), failed));
    }
    for (m, v) in &loads {
        s.load_factor_auc.insert(m.clone(), auc_lower_is_better(v));
    }
    for (m, v) in &levers {
        s.true_lever_auc.insert(m.clone(), auc_lower_is_better(v));
    }
    for (k, v) in times {
        s.timings.insert(k.to_string(), spread(v));
    }
    for (o, rows) in recon {
        s.reconstruction.insert(o, recon_row(&rows));
    }
    for ((o, m), (pts, cand, ta, tb)) in fig9 {
        s.fig9.push(Fig9Row {
            paper: paper_fig9(&o),
            object: o,
            model: m,
            points: spread(pts).median,
            candidates: spread(cand).median,
            time_a_ms: spread(ta).median,
            time_b_ms: spread(tb).median,
        });
    }
    s
}

/// The mean reconstruction metrics of one object's trials (NaN where none
/// has the figure).
fn recon_row(rows: &[ReconSummary]) -> ReconRow {
    let mean = |f: &dyn Fn(&ReconSummary) -> Option<f64>| {
        let v: Vec<f64> = rows
            .iter()
            .filter_map(f)
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    ReconRow {
        n: rows.len(),
        ate_mm: mean(&|r| r.sparse.ate_mm),
        scale_error_pct: mean(&|r| r.sparse.scale_error_pct.map(f64::abs)),
        accuracy_mm: mean(&|r| r.dense.accuracy_mm),
        completeness_pct: mean(&|r| r.dense.completeness_pct),
        completeness_well_seen_pct: mean(&|r| r.dense.completeness_well_seen_pct),
        completeness_whole_pct: mean(&|r| r.dense.completeness_whole_pct),
        completeness_by_view_angle_pct: [0, 1, 2, 3]
            .map(|b| mean(&|r| r.dense.completeness_by_view_angle_pct.and_then(|a| a[b]))),
        normal_error_deg: mean(&|r| r.dense.normal_error_deg),
        surface_voxels: mean(&|r| r.dense.surface_voxels.map(|n| n as f64)),
        stations_merged: mean(&|r| Some(r.stations.stations_merged as f64)),
        stations: mean(&|r| Some(r.stations.stations as f64)),
    }
}

/// A trial's wall time, planning time and per-stage wall times into
/// `times`.
fn trial_times(r: &TrialRecord, times: &mut BTreeMap<&'static str, Vec<f64>>) {
    if let Some(w) = num(&r.outcome, &["wall_s"]) {
        times.entry("trial_wall_s").or_default().push(w);
    }
    if let Some(p) = num(&r.outcome, &["plan", "planning_ms"]) {
        times.entry("planning_ms").or_default().push(p);
    }
    // Per-stage wall times of the trial (`stage_s`: [name, s] pairs).
    if let Some(st) = r.outcome["stage_s"].as_array() {
        for (name, key) in [
            ("settle", "stage_settle_s"),
            ("model", "stage_model_s"),
            ("plan", "stage_plan_s"),
            ("execute", "stage_execute_s"),
            ("deliver", "stage_deliver_s"),
        ] {
            if let Some(t) = st
                .iter()
                .find(|e| e[0].as_str() == Some(name))
                .and_then(|e| e[1].as_f64())
            {
                times.entry(key).or_default().push(t);
            }
        }
    }
}

fn f1(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "-".into()
    }
}

fn pct(r: &Rate) -> String {
    if r.n == 0 {
        "-".into()
    } else {
        format!(
            "{:.0} % [{:.0}, {:.0}] ({}/{})",
            r.rate * 100.0,
            r.lo * 100.0,
            r.hi * 100.0,
            r.successes,
            r.n
        )
    }
}

/// The category name whose bar is centred at `x` (bars span [i, i + 1)),
/// empty between them.
fn category_label(names: &[String], x: f64) -> String {
    let i = x.floor() as usize;
    if (x - i as f64 - 0.5).abs() < 0.01 {
        names.get(i).cloned().unwrap_or_default()
    } else {
        String::new()
    }
}

/// Bar chart of success rate per object and model (with the Wilson
/// intervals), as SVG text.
///
/// The bars are per family when the objects are classed (a chart of 60
/// objects is unreadable), else per object. The y axis runs to 1.3 so that
/// the legend sits above the tallest bar, never over one.
pub fn success_svg(s: &Summary) -> Result<String, ReportError> {
    let (by, what) = if s.by_family.is_empty() {
        (&s.by_object, "object")
    } else {
        (&s.by_family, "family")
    };
    let objects: Vec<&String> = by.keys().collect();
    let models: Vec<String> = s.by_model.keys().cloned().collect();
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (900, 380)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let n = objects.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Success rate by {what} (95 % Wilson interval)"),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..n as f64, 0f64..1.3)
            .map_err(plot_err)?;
        let names: Vec<String> = objects.iter().map(|o| o.to_string()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&|x| category_label(&names, *x))
            .y_desc("success rate")
            .y_label_formatter(&|y| {
                if *y <= 1.0 + 1e-9 {
                    format!("{y:.1}")
                } else {
                    String::new()
                }
            })
            .draw()
            .map_err(plot_err)?;
        let colours = [
            RGBColor(230, 120, 30),
            RGBColor(40, 110, 200),
            RGBColor(90, 160, 90),
        ];
        let w = 0.8 / models.len().max(1) as f64;
        for (mi, m) in models.iter().enumerate() {
            let c = colours[mi % colours.len()];
            let bars: Vec<(f64, Rate)> = objects
                .iter()
                .enumerate()
                .filter_map(|(i, o)| by[*o].get(m).map(|r| (i as f64, *r)))
                .collect();
            chart
                .draw_series(bars.iter().map(|(x, r)| {
                    let x0 = x + 0.1 + mi as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w * 0.9, r.rate.max(0.0))], c.filled())
                }))
                .map_err(plot_err)?
                .label(m.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], c.filled()));
            chart
                .draw_series(bars.iter().map(|(x, r)| {
                    let xm = x + 0.1 + mi as f64 * w + w * 0.45;
                    PathElement::new(vec![(xm, r.lo), (xm, r.hi)], BLACK.stroke_width(2))
                }))
                .map_err(plot_err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(out)
}

/// The unit a timing key is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeUnit {
    /// Seconds (`..._s`).
    Seconds,
    /// Milliseconds (`..._ms`, `..._ms_per_frame`).
    Milliseconds,
}

impl TimeUnit {
    /// `s` or `ms`.
    pub fn name(self) -> &'static str {
        match self {
            TimeUnit::Seconds => "s",
            TimeUnit::Milliseconds => "ms",
        }
    }
}

/// A timing key's label and unit (`stage_model_s` -> "model", s).
pub fn timing_label(key: &str) -> (String, TimeUnit) {
    let unit = if key.ends_with("_ms") || key.ends_with("_ms_per_frame") {
        TimeUnit::Milliseconds
    } else {
        TimeUnit::Seconds
    };
    let label = match key {
        "trial_wall_s" => "whole trial",
        "stage_settle_s" => "settle",
        "stage_model_s" => "model (localise, observe, reconstruct; or oracle)",
        "stage_plan_s" => "plan",
        "stage_execute_s" => "execute (drive, grasp, lift, hold, shake)",
        "stage_deliver_s" => "deliver",
        "observe_s" => "observe (all stations)",
        "planning_ms" => "grasp planning",
        "sparse_ms" => "sparse reconstruction",
        "dense_ms" => "dense stage",
        "klt_ms_per_frame" => "KLT tracking per frame",
        other => other,
    };
    (label.to_string(), unit)
}

fn f2(x: f64) -> String {
    if !x.is_finite() {
        "-".into()
    } else if x.abs() >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.2}")
    }
}

/// Bar chart of the median (bar) and p90 (line) time of the stages
/// measured in `unit`, on an axis of that unit, as SVG text.
pub fn timing_svg(s: &Summary, unit: TimeUnit) -> Result<String, ReportError> {
    let rows: Vec<(String, f64, f64)> = s
        .timings
        .iter()
        .filter(|(k, v)| v.n > 0 && timing_label(k).1 == unit)
        .map(|(k, v)| (timing_label(k).0, v.median, v.p90))
        .collect();
    let mut out = String::new();
    if rows.is_empty() {
        return Ok(out);
    }
    {
        let root = SVGBackend::with_string(&mut out, (900, 380)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let n = rows.len();
        let top = rows.iter().map(|r| r.2).fold(1e-3, f64::max) * 1.1;
        // Short labels under the bars: the text before any parenthesis.
        let names: Vec<String> = rows
            .iter()
            .map(|r| r.0.split(" (").next().unwrap_or(&r.0).to_string())
            .collect();
        let caption = format!("Time per stage, {}: median (bar), p90 (line)", unit.name());
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..n as f64, 0f64..top)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&|x| category_label(&names, *x))
            .y_desc(unit.name())
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(rows.iter().enumerate().map(|(i, r)| {
                Rectangle::new(
                    [(i as f64 + 0.2, 0.0), (i as f64 + 0.8, r.1)],
                    RGBColor(40, 110, 200).filled(),
                )
            }))
            .map_err(plot_err)?;
        chart
            .draw_series(rows.iter().enumerate().map(|(i, r)| {
                PathElement::new(
                    vec![(i as f64 + 0.15, r.2), (i as f64 + 0.85, r.2)],
                    BLACK.stroke_width(2),
                )
            }))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(out)
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(data: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(data)
}

/// What the report shows of one (object, model): the images of its first
/// trial that has them and the distribution of F over its candidates.
#[derive(Clone, Debug, Default)]
pub struct Showcase {
    /// Trial id.
    pub trial: String,
    /// (caption, PNG bytes).
    pub images: Vec<(String, Vec<u8>)>,
    /// F of the feasible candidates.
    pub f_values: Vec<f64>,
    /// Whether that trial succeeded.
    pub success: bool,
}

/// Histogram of F over the candidates (the paper's Fig. 11, right), SVG.
pub fn f_histogram_svg(title: &str, f: &[f64]) -> Result<String, ReportError> {
    let v: Vec<f64> = f.iter().copied().filter(|x| x.is_finite()).collect();
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (420, 260)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, x| {
            (a.0.min(*x), a.1.max(*x))
        });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (0.0, 1.0)
        };
        let bins = 20;
        let w = (hi - lo) / bins as f64;
        let mut counts = vec![0usize; bins];
        for x in &v {
            counts[(((x - lo) / w) as usize).min(bins - 1)] += 1;
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(lo..hi, 0f64..top)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("F (lower is better)")
            .y_desc("candidates")
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, c)| {
                let x0 = lo + i as f64 * w;
                Rectangle::new(
                    [(x0, 0.0), (x0 + w * 0.95, *c as f64)],
                    RGBColor(40, 110, 200).filled(),
                )
            }))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(out)
}

/// The page's style sheet.
const CSS: &str = "body{font-family:sans-serif;margin:2em;max-width:1100px}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}figure{display:inline-block;margin:4px}td.reason{text-align:left;max-width:640px;overflow-wrap:anywhere;font-size:90%}";

/// The self-contained HTML page.
pub fn html(s: &Summary) -> Result<String, ReportError> {
    html_with(s, &BTreeMap::new())
}

/// The page with the per-object showcases ((object, model) -> images and
/// F values) embedded. Built with maud: the markup is checked when the
/// crate compiles and every interpolated text is escaped.
pub fn html_with(
    s: &Summary,
    show: &BTreeMap<(String, String), Showcase>,
) -> Result<String, ReportError> {
    let title = format!("graspbed report: {}", s.suites.join(", "));
    let success_plot = PreEscaped(success_svg(s)?);
    let timing_plot_s = PreEscaped(timing_svg(s, TimeUnit::Seconds)?);
    let timing_plot_ms = PreEscaped(timing_svg(s, TimeUnit::Milliseconds)?);
    let showcases = showcases_html(show)?;
    let page = maud::html! {
        (maud::DOCTYPE)
        html {
            head {
                meta charset="utf-8";
                title { (title) }
                style { (PreEscaped(CSS)) }
            }
            body {
                h1 { (title) }
                p { (s.trials) " trials." }
                h2 { "Success rate (95 % Wilson interval)" }
                table {
                    tr { th { "model" } th { "success" } }
                    @for (m, r) in &s.by_model { tr { td { (m) } td { (pct(r)) } } }
                }
                (success_plot)
                (classes_html(s))
                h2 { "Success per object" }
                (success_table(s))
                (failures_html(s))
                h2 { "Stage timings" }
                table {
                    tr { th { "stage" } th { "unit" } th { "n" } th { "median" } th { "p90" } }
                    @for (k, v) in &s.timings {
                        @let (label, unit) = timing_label(k);
                        tr { td { (label) } td { (unit.name()) } td { (v.n) } td { (f2(v.median)) } td { (f2(v.p90)) } }
                    }
                }
                (timing_plot_s)
                (timing_plot_ms)
                (reconstruction_html(s))
                (fig9_html(s))
                (showcases)
            }
        }
    };
    Ok(page.into_string() + "\n")
}

/// Success per object and model (with the object's family and grade when
/// its scene names them), the perception gap, and the totals.
fn success_table(s: &Summary) -> Markup {
    let models: Vec<&String> = s.by_model.keys().collect();
    let classed = !s.object_class.is_empty();
    maud::html! {
        table {
            tr {
                th { "object" }
                @if classed { th { "family" } th { "grade" } }
                @for m in &models { th { (m) } }
                th { "reconstructed - oracle" }
            }
            @for (o, rates) in &s.by_object {
                tr {
                    td { (o) }
                    @if classed {
                        @let c = s.object_class.get(o);
                        td { (c.map(|c| c.0.as_str()).unwrap_or("-")) }
                        td { (c.and_then(|c| c.1).map(|g| g.to_string()).unwrap_or_else(|| "-".into())) }
                    }
                    @for m in &models {
                        td { (rates.get(*m).map(pct).unwrap_or_else(|| "-".into())) }
                    }
                    td {
                        (s.perception_gap
                            .get(o)
                            .map(|g| format!("{:+.0} %", g * 100.0))
                            .unwrap_or_else(|| "-".into()))
                    }
                }
            }
            tr {
                th { "all" }
                @if classed { th {} th {} }
                @for m in &models { th { (pct(&s.by_model[*m])) } }
                th {}
            }
        }
    }
}

/// Success per class (family, grade or texture) and model.
fn class_table(
    name: &str,
    rows: &BTreeMap<String, BTreeMap<String, Rate>>,
    models: &[&String],
) -> Markup {
    maud::html! {
        table {
            tr { th { (name) } @for m in models { th { (m) } } }
            @for (k, rates) in rows {
                tr {
                    td { (k) }
                    @for m in models { td { (rates.get(*m).map(pct).unwrap_or_else(|| "-".into())) } }
                }
            }
        }
    }
}

/// Success by family, grade and texture, when the objects are classed.
fn classes_html(s: &Summary) -> Markup {
    let models: Vec<&String> = s.by_model.keys().collect();
    maud::html! {
        @if !s.by_family.is_empty() {
            h2 { "Success by family, grade and texture (95 % Wilson interval)" }
            (class_table("family", &s.by_family, &models))
            (class_table("grade", &s.by_grade, &models))
            (class_table("texture", &s.by_texture, &models))
        }
        @if !s.by_physics.is_empty() {
            h2 { "Success by physics setting (convergence)" }
            (class_table("physics", &s.by_physics, &models))
            table {
                tr { th { "physics" } th { "model" } th { "same outcome as at the scene's settings" } }
                @for (label, per) in &s.physics_agreement {
                    @for (mk, (agree, n)) in per {
                        tr { td { (label) } td { (mk) } td { (agree) "/" (n) } }
                    }
                }
            }
        }
        @if !s.by_candidate.is_empty() {
            h2 { "Success by the executed candidate's rank (95 % Wilson interval)" }
            p { "Quantile of the plan's ranked feasible candidates that was executed: 0 is the best F, 1 the last ranked." }
            (class_table("candidate", &s.by_candidate, &models))
        }
    }
}

/// Failures per stage and per reason, and the planner score's AUC.
fn failures_html(s: &Summary) -> Markup {
    let mut reasons: Vec<(&String, &usize)> = s.failure_reasons.iter().collect();
    reasons.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
    maud::html! {
        h2 { "Failures per stage" }
        table {
            tr { th { "model" } th { "stage" } th { "trials" } }
            @for (m, st) in &s.failure_stages {
                @for (k, v) in st {
                    tr { td { (m) } td { (k) } td { (v) } }
                }
            }
        }
        h2 { "Failures per reason" }
        table {
            tr { th { "reason" } th { "trials" } }
            @for (k, v) in &reasons {
                tr { td { (s.failure_reason_text.get(*k).unwrap_or(k)) } td { (v) } }
            }
        }
        @if !s.failed_trials.is_empty() {
            h2 { "Failed trials (" (s.failed_trials.len()) ")" }
            table {
                tr { th { "object" } th { "model" } th { "seed" } th { "stage" } th { "reason" } }
                @for t in &s.failed_trials {
                    tr title=(t.trial) {
                        td { (t.object) } td { (t.model) } td { (t.seed) }
                        td { (t.stage) } td.reason { (t.reason) }
                    }
                }
            }
        }
        h2 { "Planner score against outcome" }
        p { "ROC-AUC of the executed grasp's F (lower F predicting success; 0.5 = no information), with its 95 % interval (Hanley and McNeil, 1982): a handful of failures leaves it wide. A suite that sweeps candidate_quantiles executes grasps of every rank, not only the best. The load factor lambda (which F5 penalises past 1.1) is the share of the pads' friction the object's weight takes per unit weight: lower predicting success. The true lever (the judge's) is the true centre of mass's horizontal distance from the vertical plane of the executed closing axis: what the weight turns the grasp with, which the load factor estimates from the model." }
        table {
            tr { th { "model" } th { "AUC of F [95 %]" } th { "grasps ranked" } th { "failed" } th { "AUC of the load factor" } th { "AUC of the true lever" } }
            @for (m, a) in &s.f_auc {
                @let (n, failed) = s.f_auc_counts.get(m).copied().unwrap_or_default();
                tr {
                    td { (m) }
                    td {
                        (a.map(|a| auc_with_interval(Some(a), n, failed))
                            .unwrap_or_else(|| "- (needs successes and failures)".into()))
                    }
                    td { (n) }
                    td { (failed) }
                    td { (auc_cell(s.load_factor_auc.get(m).copied().flatten())) }
                    td { (auc_cell(s.true_lever_auc.get(m).copied().flatten())) }
                }
            }
        }
    }
}

/// The reconstruction's quality per object.
fn reconstruction_html(s: &Summary) -> Markup {
    maud::html! {
        h2 { "Reconstruction per object" }
        table {
            tr {
                th { "object" } th { "n" } th { "ATE mm" } th { "|scale error| %" }
                th { "accuracy mm" } th { "completeness %" } th { "well-seen completeness %" }
                th { "whole-surface completeness %" }
                th { "completeness % by best view angle 0-45 / 45-60 / 60-75 / 75-90 deg" }
                th { "normal error deg" } th { "surface voxels" } th { "stations merged / observed" }
            }
            @for (o, r) in &s.reconstruction {
                tr {
                    td { (o) }
                    td { (r.n) }
                    td { (f1(r.ate_mm)) }
                    td { (f1(r.scale_error_pct)) }
                    td { (f1(r.accuracy_mm)) }
                    td { (f1(r.completeness_pct)) }
                    td { (f1(r.completeness_well_seen_pct)) }
                    td { (f1(r.completeness_whole_pct)) }
                    td { (r.completeness_by_view_angle_pct.map(f1).join(" / ")) }
                    td { (f1(r.normal_error_deg)) }
                    td { (f1(r.surface_voxels)) }
                    td { (f1(r.stations_merged)) " / " (f1(r.stations)) }
                }
            }
        }
    }
}

/// The paper's Fig. 9 figures next to ours.
fn fig9_html(s: &Summary) -> Markup {
    let or_dash = |v: Option<String>| v.unwrap_or_else(|| "-".into());
    maud::html! {
        h2 { "Paper Fig. 9, ours next to theirs" }
        p {
            "Points: surface voxels planned on; candidates: hierarchical search; time A: with \
             the hierarchy, B: without (flat). Paper: Pentium M 2.0 GHz, seconds."
        }
        table {
            tr {
                th { "object" } th { "model" } th { "points" } th { "candidates" } th { "A ms" }
                th { "B ms" } th { "paper points" } th { "paper candidates" } th { "paper A s" }
                th { "paper B s" }
            }
            @for r in &s.fig9 {
                tr {
                    td { (r.object) }
                    td { (r.model) }
                    td { (f1(r.points)) }
                    td { (f1(r.candidates)) }
                    td { (f1(r.time_a_ms)) }
                    td { (f1(r.time_b_ms)) }
                    td { (or_dash(r.paper.map(|p| p.0.to_string()))) }
                    td { (or_dash(r.paper.map(|p| p.1.to_string()))) }
                    td { (or_dash(r.paper.map(|p| format!("{:.2}", p.2)))) }
                    td { (or_dash(r.paper.map(|p| format!("{:.1}", p.3)))) }
                }
            }
        }
    }
}

/// The per-object showcases: images and the F histogram of each (object,
/// model)'s first trial; nothing when there are none.
fn showcases_html(show: &BTreeMap<(String, String), Showcase>) -> Result<Markup, ReportError> {
    if show.is_empty() {
        return Ok(maud::html! {});
    }
    let mut histograms = Vec::with_capacity(show.len());
    for sc in show.values() {
        histograms.push(if sc.f_values.is_empty() {
            None
        } else {
            Some(PreEscaped(f_histogram_svg(
                &format!("F over {} candidates", sc.f_values.len()),
                &sc.f_values,
            )?))
        });
    }
    Ok(maud::html! {
        h2 { "Per object" }
        p {
            "For each object and model source, the first seed's trial: a wrist frame with its \
             tracks (green trails, red: points with a 3-D position), the model planned on with \
             the best grasps' finger planes (paper Fig. 11, left; orange: reconstructed surface \
             voxels, grey: closure of the unseen side, blue: finger planes, the best filled), \
             the distribution of F over the candidates (Fig. 11, right) and the scene at the \
             end of the trial."
        }
        @for (((o, m), sc), hist) in show.iter().zip(histograms) {
            h3 { (o) " (" (m) "): " (if sc.success { "lifted" } else { "failed" }) }
            p { (sc.trial) }
            div {
                @for (cap, png) in &sc.images {
                    figure {
                        img width="320" alt=(cap) src={ "data:image/png;base64," (base64(png)) };
                        figcaption { (cap) }
                    }
                }
                @if let Some(h) = hist { (h) }
            }
        }
    })
}

/// Writes `summary.json` and `index.html` for the results in `results`
/// into `out`. Returns the summary.
pub fn write_report(results: &Path, out: &Path) -> Result<Summary, ReportError> {
    let records = crate::suite::read_results(results)?;
    if records.is_empty() {
        return Err(file_err(results, "holds no trial results"));
    }
    std::fs::create_dir_all(out).map_err(|e| file_err(out, format!("cannot create: {e}")))?;
    let s = summarise(&records);
    let sj = out.join("summary.json");
    std::fs::write(
        &sj,
        serde_json::to_string_pretty(&s).map_err(|e| file_err(&sj, e))?,
    )
    .map_err(|e| file_err(&sj, e))?;
    let sm = out.join("summary.md");
    std::fs::write(&sm, markdown(&s)).map_err(|e| file_err(&sm, e))?;
    // Per (object, model): the first trial (by index) with images.
    let base = results.parent().unwrap_or(Path::new("."));
    let mut show: BTreeMap<(String, String), Showcase> = BTreeMap::new();
    let mut sorted: Vec<&TrialRecord> = records.iter().collect();
    sorted.sort_by_key(|r| r.index);
    for r in sorted {
        let Some(a) = &r.artifacts else { continue };
        let object = r.outcome["object"].as_str().unwrap_or("?").to_string();
        let key = (object, r.params.model.name().to_string());
        if show.contains_key(&key) {
            continue;
        }
        let mut images = Vec::new();
        for (file, cap) in [
            ("tracks.png", "wrist frame with tracks"),
            ("model.png", "model and best grasps"),
            ("lift.png", "end of the trial"),
        ] {
            if let Ok(png) = std::fs::read(base.join(a).join(file)) {
                images.push((cap.to_string(), png));
            }
        }
        let f_values = r.outcome["plan"]["f_values"]
            .as_array()
            .map(|v| v.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        show.insert(
            key,
            Showcase {
                trial: r.trial.clone(),
                images,
                f_values,
                success: r.outcome["success"].as_bool().unwrap_or(false),
            },
        );
    }
    let ix = out.join("index.html");
    std::fs::write(&ix, html_with(&s, &show)?).map_err(|e| file_err(&ix, e))?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_markdown_summary_gives_each_rate_with_its_interval() {
        let mut s = Summary {
            suites: vec!["t".into()],
            trials: 12,
            ..Default::default()
        };
        s.by_model.insert("oracle".into(), wilson(9, 10));
        s.by_model.insert("reconstructed".into(), wilson(1, 2));
        let mut per = BTreeMap::new();
        per.insert("oracle".into(), wilson(9, 10));
        s.by_object.insert("cup".into(), per);
        s.failure_reasons
            .insert("slipped # mm in the hand".into(), 3);
        let m = markdown(&s);
        assert!(m.contains("| oracle | 9/10 = 90 % [60, 98] |"), "{m}");
        assert!(m.contains("| reconstructed | 1/2 = 50 % [9, 91] |"), "{m}");
        // The object table has a column per model, "-" where none ran.
        assert!(m.contains("| object | oracle | reconstructed |"), "{m}");
        assert!(m.contains("| cup | 9/10 = 90 % [60, 98] | - |"), "{m}");
        assert!(m.contains("| slipped # mm in the hand | 3 |"), "{m}");
    }

    #[test]
    fn wilson_intervals_match_known_values() {
        // 8 of 10: Wilson 95 % [0.490, 0.943].
        let r = wilson(8, 10);
        assert!(
            (r.lo - 0.490).abs() < 1e-3 && (r.hi - 0.943).abs() < 1e-3,
            "{r:?}"
        );
        let r = wilson(0, 5);
        assert_eq!(r.lo, 0.0);
        assert!((r.hi - 0.434).abs() < 1e-3, "{r:?}");
        assert!(wilson(0, 0).rate.is_nan());
    }

    #[test]
    fn auc_intervals_follow_hanley_and_mcneil() {
        // Their worked example: A = 0.893 over 51 abnormal and 58 normal
        // cases, standard error 0.0326 (variance by eq. 1).
        let [lo, hi] = auc_interval(0.893, 51, 58).unwrap();
        assert!(
            ((hi - lo) / (2.0 * 1.96) - 0.0326).abs() < 0.0005,
            "{lo} {hi}"
        );
        assert!((0.5 * (lo + hi) - 0.893).abs() < 1e-9);
        // Few failures: wide; clipped to [0, 1].
        let [lo9, hi9] = auc_interval(0.61, 113, 9).unwrap();
        assert!(hi9 - lo9 > 0.2 && lo9 > 0.0 && hi9 < 1.0, "{lo9} {hi9}");
        assert_eq!(auc_interval(1.0, 10, 10), Some([1.0, 1.0]));
        assert_eq!(auc_interval(0.7, 10, 0), None);
    }

    #[test]
    fn auc_ranks_lower_scores_as_success() {
        let s = [(1.0, true), (2.0, true), (3.0, false), (4.0, false)];
        assert_eq!(auc_lower_is_better(&s), Some(1.0));
        let s = [(3.0, true), (1.0, false)];
        assert_eq!(auc_lower_is_better(&s), Some(0.0));
        let s = [(1.0, true), (1.0, false)];
        assert_eq!(auc_lower_is_better(&s), Some(0.5));
        assert_eq!(auc_lower_is_better(&[(1.0, true)]), None);
    }

    /// A suite record of an oracle trial on `scene` at `quantile`, its
    /// plan's best F 2 and the executed candidate's F `f` (load factor 12 - `f`,
    /// the true lever `f` mm).
    fn ranked_record(scene: &str, quantile: f64, f: f64, success: bool) -> TrialRecord {
        let params = crate::suite::TrialParams {
            scene: scene.into(),
            seed: 1,
            model: crate::trial::ModelSource::Oracle,
            planner: crate::planning::grasp_plan::Search::Hierarchical,
            textured: None,
            friction: None,
            mass_kg: None,
            jitter: [0.0; 3],
            dt_divisor: None,
            solver_iterations_factor: None,
            candidate_quantile: Some(quantile),
        };
        TrialRecord {
            suite: "t".into(),
            suite_hash: "0".into(),
            trial: params.id(),
            index: 0,
            params,
            outcome: serde_json::json!({
                "success": success,
                "failure_stage": if success { Value::Null } else { "execute".into() },
                "failure": if success { Value::Null } else { "hand inside the object: 4 mm deep".into() },
                "grasp": {"width_m": 0.05, "true_lever_m": 0.001 * f},
                "plan": {"best": {"f": 2.0}, "executed_rank": 3, "executed_f": f, "executed_load_factor": 12.0 - f},
            }),
            artifacts: None,
        }
    }

    #[test]
    fn grasps_of_every_rank_are_scored_by_their_own_f_and_tabled_by_quantile() {
        // Every plan's best F is 2: only the executed candidates' F ranks
        // the failures (the worse-ranked, higher-F ones) below the rest.
        let records = [
            ranked_record("a.toml", 0.0, 2.0, true),
            ranked_record("b.toml", 0.0, 2.5, true),
            ranked_record("a.toml", 1.0, 9.0, false),
            ranked_record("b.toml", 1.0, 7.0, false),
            ranked_record("c.toml", 1.0, 3.0, true),
        ];
        let s = summarise(&records);
        assert_eq!(s.f_auc["oracle"], Some(1.0));
        assert_eq!(s.f_auc_counts["oracle"], (5, 2));
        let best = &s.by_candidate["F rank quantile 0.00"]["oracle"];
        let last = &s.by_candidate["F rank quantile 1.00"]["oracle"];
        assert_eq!((best.successes, best.n), (2, 2));
        assert_eq!((last.successes, last.n), (1, 3));
        let m = markdown(&s);
        assert!(m.contains("| F rank quantile 1.00 | 1/3 = 33 %"), "{m}");
        // The load factors (12 - F) rank every failure above the rest.
        assert_eq!(s.load_factor_auc["oracle"], Some(0.0));
        // The true levers (F mm) rank them as F does.
        assert_eq!(s.true_lever_auc["oracle"], Some(1.0));
        assert!(
            m.contains("| 1.00 [1.00, 1.00] (5, 2) | 0.00 | 1.00 |"),
            "{m}"
        );
    }

    #[test]
    fn base64_matches_the_rfc_examples() {
        for (a, b) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(a.as_bytes()), b);
        }
    }

    #[test]
    fn reasons_group_without_their_numbers() {
        assert_eq!(
            reason_key("plan: no feasible grasp among 6162 candidates (rejected: x 5)"),
            "plan: no feasible grasp among # candidates"
        );
        assert_eq!(
            reason_key("dropped at t = 23.38 s; lifted 0.000 m"),
            "dropped at t = # s; lifted # m"
        );
    }

    #[test]
    fn reasons_show_the_range_of_their_numbers() {
        let fails = [
            "slipped 11.2 mm in the hand",
            "slipped 23 mm in the hand",
            "slipped 14 mm in the hand (x 2)",
        ];
        let key = reason_key(fails[0]);
        let nums: Vec<Vec<f64>> = fails.iter().map(|f| reason_numbers(f)).collect();
        assert_eq!(nums[2], vec![14.0]);
        assert_eq!(
            reason_with_ranges(&key, &nums),
            "slipped 11.2-23 mm in the hand"
        );
        let range = "reconstruct: diverged: frames 14..=19: too few";
        assert_eq!(
            reason_key(range),
            "reconstruct: diverged: frames #..=#: too few"
        );
        assert_eq!(reason_numbers(range), vec![14.0, 19.0]);
        let one = reason_key("dropped at t = 23.38 s; lifted 0.000 m");
        let n = vec![reason_numbers("dropped at t = 23.38 s; lifted 0.000 m")];
        assert_eq!(
            reason_with_ranges(&one, &n),
            "dropped at t = 23.4 s; lifted 0 m"
        );
    }

    #[test]
    fn timing_keys_read_as_labels_in_their_own_units() {
        assert_eq!(
            timing_label("stage_plan_s"),
            ("plan".to_string(), TimeUnit::Seconds)
        );
        assert_eq!(timing_label("planning_ms").1, TimeUnit::Milliseconds);
        assert_eq!(timing_label("klt_ms_per_frame").1, TimeUnit::Milliseconds);
        let mut s = Summary::default();
        s.timings.insert(
            "planning_ms".into(),
            Spread {
                n: 3,
                median: 20.0,
                p90: 30.0,
            },
        );
        s.timings.insert(
            "stage_model_s".into(),
            Spread {
                n: 3,
                median: 9.0,
                p90: 12.0,
            },
        );
        let secs = timing_svg(&s, TimeUnit::Seconds).unwrap();
        let ms = timing_svg(&s, TimeUnit::Milliseconds).unwrap();
        assert!(
            secs.contains("model") && !secs.contains("grasp planning"),
            "{secs}"
        );
        assert!(ms.contains("grasp planning") && !ms.contains("model"));
    }
}
