//! The generated object family: `graspbed objects generate` reproduces the
//! committed set byte for byte, every object loads as a valid scene with
//! its family and grade, and the unknown-objects suite covers them all.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Every file under `dir`, relative to it, sorted.
fn files_under(dir: &Path) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out
}

#[test]
fn regenerating_the_committed_set_gives_identical_bytes() {
    let committed = common::root().join("scenes/objects");
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"))
        .args([
            "objects", "generate", "--count", "64", "--seed", "2026", "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fresh = files_under(dir.path());
    assert_eq!(fresh, files_under(&committed), "the file lists differ");
    for f in &fresh {
        let a = std::fs::read(dir.path().join(f)).unwrap();
        let b = std::fs::read(committed.join(f)).unwrap();
        assert!(a == b, "{} differs from the committed one", f.display());
    }
    // Another seed gives another set.
    let other = tempfile::tempdir().unwrap();
    graspbed::scene::family::generate(other.path(), 4, 7).unwrap();
    let a = std::fs::read(other.path().join("meshes/box_00/box_00.obj")).unwrap();
    let b = std::fs::read(committed.join("meshes/box_00/box_00.obj")).unwrap();
    assert_ne!(a, b);
}

#[test]
fn every_generated_object_is_a_valid_scene_with_its_family_and_grade() {
    let scenes: Vec<PathBuf> = glob::glob(
        &common::root()
            .join("scenes/objects/scenes/*.toml")
            .display()
            .to_string(),
    )
    .unwrap()
    .map(|p| p.unwrap())
    .collect();
    assert!(scenes.len() >= 60, "{} objects", scenes.len());
    let mut families = BTreeSet::new();
    let (mut textured, mut plain) = (0, 0);
    for p in &scenes {
        let sc = graspbed::scene::load(p).unwrap_or_else(|e| panic!("{e}"));
        let o = &sc.objects[0];
        assert!(
            sc.warnings().is_empty(),
            "{}: {:?}",
            p.display(),
            sc.warnings()
        );
        let family = o
            .family
            .clone()
            .unwrap_or_else(|| panic!("{}: no family", p.display()));
        assert!(
            o.grade.is_some_and(|g| (1..=5).contains(&g)),
            "{}",
            p.display()
        );
        families.insert(family);
        if o.textured {
            assert!(
                o.texture.is_some(),
                "{}: textured without a texture",
                p.display()
            );
            textured += 1;
        } else {
            plain += 1;
        }
    }
    assert_eq!(
        families.len(),
        graspbed::scene::family::FAMILIES.len(),
        "{families:?}"
    );
    assert_eq!(textured, plain);
    // The suite takes every one of them, both models, two seeds.
    let suite = common::root().join("scenes/suites/unknown.toml");
    let text = std::fs::read_to_string(&suite).unwrap();
    assert!(text.contains("\"../objects/scenes/*.toml\"") && text.contains("seeds = [1, 2]"));
    assert!(text.contains("\"reconstructed\", \"oracle\"") && text.contains("[pose_jitter]"));
    // The grasp-ranks suite executes the same objects' oracle grasps at
    // five quantiles of their plans, with the same seeds and jitter.
    let unknown = graspbed::suite::load(&suite).unwrap();
    let ranks =
        graspbed::suite::load(&common::root().join("scenes/suites/grasp_ranks.toml")).unwrap();
    let oracle: Vec<_> = unknown
        .trials
        .iter()
        .filter(|t| t.model == graspbed::ModelSource::Oracle)
        .collect();
    assert_eq!(ranks.trials.len(), 5 * oracle.len());
    for t in &oracle {
        let same: Vec<_> = ranks
            .trials
            .iter()
            .filter(|r| r.scene == t.scene && r.seed == t.seed)
            .collect();
        assert_eq!(same.len(), 5, "{}", t.id());
        assert!(same
            .iter()
            .all(|r| r.jitter == t.jitter && r.model == t.model));
        let mut q: Vec<f64> = same.iter().map(|r| r.candidate_quantile.unwrap()).collect();
        q.sort_by(f64::total_cmp);
        assert_eq!(q, [0.0, 0.25, 0.5, 0.75, 1.0]);
    }
    // The heavy one runs the same trials at 0.5 kg and friction 0.4.
    let heavy = graspbed::suite::load(&common::root().join("scenes/suites/grasp_ranks_heavy.toml"))
        .unwrap();
    assert_eq!(heavy.trials.len(), ranks.trials.len());
    for (h, r) in heavy.trials.iter().zip(&ranks.trials) {
        assert_eq!((&h.scene, h.seed, h.jitter), (&r.scene, r.seed, r.jitter));
        assert_eq!(h.candidate_quantile, r.candidate_quantile);
        assert_eq!((h.friction, h.mass_kg), (Some(0.4), Some(0.5)));
    }
    // The heavy convergence suite runs the heavy suite's best grasps at
    // the scenes' step and at a quarter of it.
    let conv = graspbed::suite::load(&common::root().join("scenes/suites/convergence_heavy.toml"))
        .unwrap();
    let best: Vec<_> = heavy
        .trials
        .iter()
        .filter(|h| h.candidate_quantile == Some(0.0))
        .collect();
    assert_eq!(conv.trials.len(), 2 * best.len());
    for h in best {
        let mut steps: Vec<u32> = conv
            .trials
            .iter()
            .filter(|c| (&c.scene, c.seed, c.jitter) == (&h.scene, h.seed, h.jitter))
            .inspect(|c| {
                assert_eq!(
                    (c.friction, c.mass_kg, c.candidate_quantile),
                    (h.friction, h.mass_kg, h.candidate_quantile)
                )
            })
            .map(|c| c.dt_divisor.unwrap())
            .collect();
        steps.sort();
        assert_eq!(steps, [1, 4], "{}", h.id());
    }
    // The heavy suite on the robot's own models runs its trials at three
    // of its quantiles: the best, the median and the last grasp.
    let rec = graspbed::suite::load(
        &common::root().join("scenes/suites/grasp_ranks_heavy_reconstructed.toml"),
    )
    .unwrap();
    let kept: Vec<_> = heavy
        .trials
        .iter()
        .filter(|h| [Some(0.0), Some(0.5), Some(1.0)].contains(&h.candidate_quantile))
        .collect();
    assert_eq!(rec.trials.len(), kept.len());
    for (r, h) in rec.trials.iter().zip(kept) {
        assert_eq!((&r.scene, r.seed, r.jitter), (&h.scene, h.seed, h.jitter));
        assert_eq!(r.candidate_quantile, h.candidate_quantile);
        assert_eq!((r.friction, r.mass_kg), (h.friction, h.mass_kg));
        assert_eq!(r.model, graspbed::trial::ModelSource::Reconstructed);
    }
}
