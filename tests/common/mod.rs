//! Helpers shared by the integration tests: scenes written into a temp
//! folder, next to the small assets they reference.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The `graspbed` binary, with a runtime dir for the renderer.
pub fn graspbed() -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_graspbed"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// A paper scene by object name.
pub fn paper_scene(name: &str) -> PathBuf {
    root().join("scenes/paper").join(format!("{name}.toml"))
}

/// The standard table of the paper scenes, as TOML.
pub const TABLE: &str = r#"
[[environment.tables]]
name = "table"
size = [0.5, 0.8, 0.30]
position = [0.53, 0.0, 0.15]
"#;

/// Writes `text` as `scene.toml` into `dir` and returns its path.
pub fn write_scene(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The paper's box scene with the plain (texture-less) box, written into
/// `dir`.
pub fn textureless_box_scene(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(paper_scene("box"))
        .unwrap()
        .replace(
            "catalogue = \"box\"",
            "catalogue = \"box\"\ntextured = false",
        );
    write_scene(dir, &text)
}

/// The text of the paper's box scene with the base's wheels slipping by
/// `frac` (`odometry_slip_frac`).
pub fn slipping_box_text(frac: f64) -> String {
    std::fs::read_to_string(paper_scene("box"))
        .unwrap()
        .replace(
            "grip_force_n = 15.0",
            &format!("grip_force_n = 15.0\nodometry_slip_frac = {frac}"),
        )
}

/// Copies the bar test mesh into `dir`.
pub fn copy_bar(dir: &Path) {
    std::fs::copy(root().join("tests/data/bar.obj"), dir.join("bar.obj")).unwrap();
}

/// A scene holding the 30 cm test bar (user mesh) on the table.
pub fn bar_scene(dir: &Path, extra_object_fields: &str) -> PathBuf {
    copy_bar(dir);
    write_scene(
        dir,
        &format!(
            r#"seed = 3
{TABLE}
[[objects]]
name = "bar"
mesh = "bar.obj"
mass_kg = 0.4
position = [0.45, 0.0, 0.305]
rpy_deg = [0.0, 0.0, 90.0]
{extra_object_fields}
"#
        ),
    )
}
