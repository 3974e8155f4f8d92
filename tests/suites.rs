//! Suites: parallel runs independent of --jobs, kill + resume
//! loses and duplicates nothing, shards merge back, a blown-up trial is
//! an error and the suite goes on, bad suite files and unwritable output
//! get clear errors, the report is self-contained.

mod common;

use common::graspbed;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A suite of oracle trials on `scenes` (absolute paths) x `seeds`.
fn write_suite(dir: &Path, name: &str, scenes: &[PathBuf], seeds: &[u64], extra: &str) -> PathBuf {
    let list: Vec<String> = scenes
        .iter()
        .map(|p| format!("{:?}", p.display().to_string()))
        .collect();
    let text = format!(
        "name = \"{name}\"\nscenes = [{}]\nseeds = {seeds:?}\nmodels = [\"oracle\"]\n{extra}",
        list.join(", ")
    );
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn run_suite(suite: &Path, out: &Path, args: &[&str]) -> std::process::Output {
    graspbed()
        .arg("suite")
        .arg(suite)
        .arg("--out")
        .arg(out)
        .args(args)
        .output()
        .unwrap()
}

/// `graspbed merge a b --out out`.
fn merge(a: &Path, b: &Path, out: &Path) -> std::process::Output {
    graspbed()
        .arg("merge")
        .arg(a)
        .arg(b)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// trial id -> the outcome without its timings.
fn outcomes(results: &Path) -> BTreeMap<String, serde_json::Value> {
    let text = std::fs::read_to_string(results).unwrap();
    let mut m = BTreeMap::new();
    for l in text.lines() {
        let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
        let id = v["trial"].as_str().unwrap().to_string();
        let o = v["outcome"].as_object_mut().unwrap();
        o.remove("wall_s");
        o.remove("stage_s");
        if let Some(p) = o.get_mut("plan").and_then(|p| p.as_object_mut()) {
            p.remove("planning_ms");
        }
        assert!(
            m.insert(id.clone(), v["outcome"].clone()).is_none(),
            "{id} twice"
        );
    }
    m
}

fn scenes(names: &[&str]) -> Vec<PathBuf> {
    names.iter().map(|n| common::paper_scene(n)).collect()
}

#[test]
fn results_do_not_depend_on_jobs_and_shards_merge_back() {
    let dir = tempfile::tempdir().unwrap();
    let s = write_suite(dir.path(), "jobs", &scenes(&["box", "bottle"]), &[1, 2], "");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let o = run_suite(&s, &a, &["--jobs", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run_suite(&s, &b, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ra = outcomes(&a.join("results.jsonl"));
    assert_eq!(ra.len(), 4);
    assert_eq!(ra, outcomes(&b.join("results.jsonl")));
    // Two shards, merged, are the whole suite.
    let (s0, s1) = (dir.path().join("s0"), dir.path().join("s1"));
    for (d, sh) in [(&s0, "0/2"), (&s1, "1/2")] {
        let o = run_suite(&s, d, &["--shard", sh, "--no-report"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let n0 = outcomes(&s0.join("results.jsonl")).len();
    assert_eq!(n0, 2);
    let merged = dir.path().join("merged.jsonl");
    let o = merge(
        &s0.join("results.jsonl"),
        &s1.join("results.jsonl"),
        &merged,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(outcomes(&merged), ra);
    // The same shard twice is refused, naming the trial and both files.
    let o = merge(
        &s0.join("results.jsonl"),
        &a.join("results.jsonl"),
        &dir.path().join("dup.jsonl"),
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("is in both"), "{err}");
    // Results of another suite file are refused.
    let other = write_suite(dir.path(), "other", &scenes(&["box"]), &[1], "");
    let od = dir.path().join("other_out");
    assert!(run_suite(&other, &od, &["--no-report"]).status.success());
    let o = merge(
        &s1.join("results.jsonl"),
        &od.join("results.jsonl"),
        &dir.path().join("mixed.jsonl"),
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("do not match"), "{err}");
    // The report: self-contained page, plots, summary.
    let html = std::fs::read_to_string(a.join("report/index.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("Wilson"), "no plots");
    // Works offline: no scripts, nothing fetched.
    assert!(!html.contains("<script"), "script in the report");
    assert!(
        html.matches("src=\"").count() == html.matches("src=\"data:image/png;base64,").count()
            && !html.contains("href=\"http")
            && !html.contains("<link"),
        "external resource"
    );
    // The first seed's trials carry their images, embedded in the page.
    assert!(a.join("trials/00000/model.png").exists());
    assert!(a.join("trials/00000/lift.png").exists());
    assert!(
        html.contains("data:image/png;base64,"),
        "no embedded images"
    );
    assert!(html.contains("F over"), "no F distribution");
    let sum: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("report/summary.json")).unwrap())
            .unwrap();
    assert_eq!(sum["trials"], 4);
    assert_eq!(sum["by_model"]["oracle"]["n"], 4);
    assert!(sum["by_object"]["box"]["oracle"]["lo"].is_number());
}

#[test]
fn a_killed_suite_resumes_without_losing_or_repeating_a_trial() {
    let dir = tempfile::tempdir().unwrap();
    let s = write_suite(
        dir.path(),
        "kill",
        &scenes(&["box", "stapler"]),
        &[1, 2, 3],
        "",
    );
    let full = dir.path().join("full");
    assert!(run_suite(&s, &full, &["--jobs", "1", "--no-report"])
        .status
        .success());
    let want = outcomes(&full.join("results.jsonl"));
    assert_eq!(want.len(), 6);
    let out = dir.path().join("killed");
    let mut child = graspbed()
        .arg("suite")
        .arg(&s)
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "1", "--no-report"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let results = out.join("results.jsonl");
    let t0 = std::time::Instant::now();
    loop {
        let n = std::fs::read_to_string(&results)
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if n >= 2 || t0.elapsed().as_secs() > 300 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = std::fs::read_to_string(&results).unwrap().lines().count();
    assert!((2..6).contains(&before), "{before} results before the kill");
    // Without --resume the folder is not overwritten.
    let o = run_suite(&s, &out, &["--no-report"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
    let o = run_suite(&s, &out, &["--resume", "--no-report"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(outcomes(&results), want);
}

#[test]
fn a_blown_up_trial_is_an_error_and_the_suite_finishes() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::paper_scene("box")).unwrap();
    let bad = common::write_scene(
        dir.path(),
        &format!("{text}\n[physics]\ngravity = [0.0, 0.0, -1e37]\n"),
    );
    let s = write_suite(
        dir.path(),
        "blowup",
        &[bad, common::paper_scene("box")],
        &[1],
        "",
    );
    let out = dir.path().join("out");
    let o = run_suite(&s, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = outcomes(&out.join("results.jsonl"));
    assert_eq!(r.len(), 2);
    let errors: Vec<_> = r.values().filter(|o| o["error"].is_string()).collect();
    assert_eq!(errors.len(), 1, "{r:?}");
    assert_eq!(errors[0]["failure_stage"], "error");
    assert!(r.values().any(|o| o["success"] == true), "{r:?}");
    assert!(out.join("report/index.html").exists());
}

fn suite_error(dir: &Path, body: &str) -> String {
    let p = dir.join("bad.toml");
    std::fs::write(&p, body).unwrap();
    let o = run_suite(&p, &dir.join("o"), &[]);
    assert!(!o.status.success(), "{body}");
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn bad_suites_and_outputs_get_clear_errors_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let box_scene = format!("{:?}", common::paper_scene("box").display().to_string());
    let e = suite_error(
        d,
        &format!("name = \"x\"\nscenes = [{box_scene}]\nseeds = [1]\nbogus = 3\n"),
    );
    assert!(e.contains("bad.toml") && e.contains("bogus"), "{e}");
    let e = suite_error(
        d,
        &format!("name = \"x\"\nscenes = [{box_scene}]\nseeds = []\n"),
    );
    assert!(e.contains("bad.toml") && e.contains("seeds"), "{e}");
    let e = suite_error(
        d,
        "name = \"x\"\nscenes = [\"nowhere/*.toml\"]\nseeds = [1]\n",
    );
    assert!(
        e.contains("scenes[0]") && e.contains("matches no file"),
        "{e}"
    );
    let e = suite_error(
        d,
        &format!("name = \"x\"\nscenes = [{box_scene}]\nseeds = [1]\nmodels = [\"psychic\"]\n"),
    );
    assert!(e.contains("bad.toml") && e.contains("psychic"), "{e}");
    let e = suite_error(
        d,
        &format!("name = \"x\"\nscenes = [{box_scene}]\nseeds = [1]\nfriction = [-1.0]\n"),
    );
    assert!(e.contains("friction[0]"), "{e}");
    // A broken scene is named before anything runs.
    let broken = common::write_scene(d, "seed = 1\n[robot]\nnonsense = true\n");
    let e = suite_error(
        d,
        &format!(
            "name = \"x\"\nscenes = [{:?}]\nseeds = [1]\n",
            broken.display().to_string()
        ),
    );
    assert!(e.contains("scenes[0]") && e.contains("scene.toml"), "{e}");
    // An output folder that cannot be written: a file in the way.
    let good = write_suite(d, "good", &scenes(&["box"]), &[1], "");
    let blocker = d.join("blocker");
    std::fs::write(&blocker, "x").unwrap();
    let o = run_suite(&good, &blocker.join("out"), &[]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("cannot create"), "{e}");
    assert!(!blocker.join("out").exists());
}
