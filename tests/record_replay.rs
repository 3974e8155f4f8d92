//! The brain runs on recorded data: a trial recorded with `--record`
//! replays through `ReplayRobot` to the same model and plan, bit for bit;
//! a broken log is refused naming the file and what is wrong.

mod common;

use graspbed::robot::log::{Log, LogHeader, LogWriter, FORMAT, VERSION};
use graspbed::scene;
use graspbed::{run_trial, ModelSource, TrialOptions};

#[test]
fn a_recorded_trial_replays_to_the_same_model_and_best_grasp() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log");
    let sc = scene::load(&common::paper_scene("bottle")).unwrap();
    let live = run_trial(
        &sc,
        &TrialOptions {
            model: ModelSource::Reconstructed,
            record: Some(log.clone()),
            ..Default::default()
        },
    );
    assert!(live.error.is_none(), "{:?}", live.error);
    let lp = live.plan.as_ref().expect("the live run planned");
    let lb = lp.best.as_ref().expect("a best grasp");

    // The layout: a header naming its format, every kind of reading, one
    // PNG per frame.
    let read = Log::read(&log).unwrap();
    assert_eq!(
        (read.header.format.as_str(), read.header.version),
        (FORMAT, VERSION)
    );
    let text = std::fs::read_to_string(log.join("events.jsonl")).unwrap();
    for kind in [
        "joint_positions",
        "odometry",
        "scan",
        "frame",
        "joint_targets",
        "gripper",
        "base_velocity",
        "phase",
    ] {
        assert!(
            text.contains(&format!("\"kind\":\"{kind}\"")),
            "no {kind} event in the log"
        );
    }
    let frames = std::fs::read_dir(log.join("frames")).unwrap().count();
    assert!(frames >= 3 * 60, "{frames} frames recorded");

    let r = graspbed::replay::replay(&log).unwrap();
    assert_eq!(r.held_reads, 0, "every read found its reading");
    let d = r.perceived.dense.as_ref().expect("a dense model");
    let plan = r.plan.as_ref().expect("the replay planned");
    let rp = graspbed::trial::plan_summary(plan, &d.model);
    assert_eq!(rp.model_digest, lp.model_digest, "the model differs");
    assert_eq!(rp.surface_voxels, lp.surface_voxels);
    assert_eq!(rp.candidates, lp.candidates);
    let rb = rp.best.as_ref().expect("a best grasp on replay");
    assert_eq!(
        rb.world_from_tcp, lb.world_from_tcp,
        "the best grasp differs"
    );
    assert_eq!(rb.f.to_bits(), lb.f.to_bits());
}

fn header() -> LogHeader {
    LogHeader {
        format: FORMAT.into(),
        version: VERSION,
        dt_s: 1.0 / 60.0,
        start_s: 0.0,
        joint_names: vec!["j1".into()],
        task: serde_json::Value::Null,
        brain: serde_json::Value::Null,
    }
}

#[test]
fn a_log_of_another_version_or_with_a_bad_line_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = header();
    h.version = VERSION + 1;
    LogWriter::create(dir.path(), &h).unwrap().finish().unwrap();
    let e = Log::read(dir.path()).err().expect("refused").to_string();
    assert!(e.contains("log.json") && e.contains("version"), "{e}");

    let dir = tempfile::tempdir().unwrap();
    LogWriter::create(dir.path(), &header())
        .unwrap()
        .finish()
        .unwrap();
    std::fs::write(
        dir.path().join("events.jsonl"),
        "{\"t_s\":0.0,\"kind\":\"odometry\",\"x_m\":0.0,\"y_m\":0.0,\"yaw_rad\":0.0}\n{\"t_s\":0.1,\"kind\":\"teleport\"}\n",
    )
    .unwrap();
    let e = Log::read(dir.path()).err().expect("refused").to_string();
    assert!(e.contains("events.jsonl") && e.contains("line 2"), "{e}");
}

#[test]
fn a_replay_whose_log_lacks_a_frame_names_the_missing_file() {
    use graspbed::robot::interface::WristCamera;
    let dir = tempfile::tempdir().unwrap();
    let mut w = LogWriter::create(dir.path(), &header()).unwrap();
    let img = image::RgbImage::new(4, 3);
    let k = graspbed::math::camera::Intrinsics {
        fx: 4.0,
        fy: 4.0,
        cx: 2.0,
        cy: 1.5,
        width: 4,
        height: 3,
    };
    w.frame(0.0, 0, &img, k);
    w.frame(1.0 / 60.0, 1, &img, k);
    w.finish().unwrap();
    std::fs::remove_file(dir.path().join("frames/frame_000001.png")).unwrap();
    let log = Log::read(dir.path()).unwrap();
    let model = graspbed::scene::load(&common::paper_scene("bottle"))
        .unwrap()
        .robot
        .model;
    let mut r = graspbed::replay::ReplayRobot::new(&log, (*model).clone());
    let f = r.capture().unwrap();
    assert_eq!((f.seq, f.image.rgb.width()), (0, 4));
    // The second frame is due one step later, not now.
    let e = r.capture().expect_err("no frame now").to_string();
    assert!(e.contains("no frame at t = 0.000"), "{e}");
    graspbed::robot::interface::Clock::step(&mut r).unwrap();
    let e = r.capture().expect_err("missing file").to_string();
    assert!(e.contains("frame_000001.png"), "{e}");
}
