//! The robot log: what a robot sensed and was commanded, in a documented,
//! versioned layout that a person can fill from a real robot's log. The
//! simulator writes it (`graspbed run --record DIR`), the replaying robot
//! reads it (`graspbed replay DIR`, [`crate::replay::ReplayRobot`]).
//!
//! # Layout (format `graspbed-robot-log`, version 1)
//!
//! ```text
//! DIR/
//!   log.json        the header (below)
//!   events.jsonl    one JSON object per line, in time order
//!   frames/         the wrist-camera images, frame_NNNNNN.png (8-bit RGB)
//! ```
//!
//! `log.json`:
//!
//! | field | meaning |
//! |---|---|
//! | `format` | `"graspbed-robot-log"` |
//! | `version` | 1 |
//! | `dt_s` | the control step, s: the brain steps the clock by it |
//! | `start_s` | the clock at the first event, s |
//! | `joint_names` | the arm joints, base to tip (the order of every `q_rad`) |
//! | `task` | what the robot was told ([`crate::task::TaskRecord`]: robot URDF, known map, target hint, configurations) |
//! | `brain` | settings of the brain's stages the run used (voxel size, planner) |
//!
//! `events.jsonl`, each line `{"t_s": time on the robot's clock (s),
//! "kind": ..., ...}`:
//!
//! | kind | fields | meaning |
//! |---|---|---|
//! | `joint_positions` | `q_rad` | arm encoder readings, rad |
//! | `odometry` | `x_m`, `y_m`, `yaw_rad` | `world_from_base` as the base estimates it (map frame, z up) |
//! | `scan` | `angle_min_rad`, `angle_step_rad`, `ranges_m` | one laser scan in the laser frame's x-y plane; beam i at `angle_min_rad + i * angle_step_rad` about the laser's +z; a range is `null` where the beam returned nothing |
//! | `frame` | `seq`, `image`, `intrinsics` (`fx`, `fy`, `cx`, `cy` in px, `width`, `height`) | one wrist-camera image (path relative to DIR), optical frame (+z forward, +x right, +y down) |
//! | `joint_targets` | `q_rad` | the arm position targets commanded, rad |
//! | `gripper` | `command` (`{"open": m}` or `"close"`) | the jaw command |
//! | `base_velocity` | `v_m_s`, `w_rad_s` | the base command |
//! | `phase` | `phase`, `done` | what the robot announced it was doing |
//!
//! Commands and phases are a record of what the brain did; replay checks
//! nothing against them. The laser's mounting (`base_from_laser`) and the
//! camera's (the URDF's camera link) come from the robot model.

use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::math::camera::Intrinsics;
use crate::robot::interface::{GripperCommand, LaserScan, Phase};

/// The log's format name.
pub const FORMAT: &str = "graspbed-robot-log";
/// The log layout's version.
pub const VERSION: u32 = 1;

/// Errors reading or writing a log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A file is not a valid log.
    #[error("{path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the line and field.
        reason: String,
    },
}

/// `log.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogHeader {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// Control step, s.
    pub dt_s: f64,
    /// Clock at the start, s.
    pub start_s: f64,
    /// Arm joint names, base to tip.
    pub joint_names: Vec<String>,
    /// What the robot was told (see [`crate::task::TaskRecord`]).
    pub task: serde_json::Value,
    /// The brain's stage settings of the run.
    pub brain: serde_json::Value,
}

/// One line of `events.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Time on the robot's clock, s.
    pub t_s: f64,
    /// What happened.
    #[serde(flatten)]
    pub kind: EventKind,
}

/// What an event holds (see the module doc's table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    /// Arm encoder readings.
    JointPositions {
        /// rad, in `joint_names` order.
        q_rad: Vec<f64>,
    },
    /// The base's pose estimate.
    Odometry {
        /// m, map frame.
        x_m: f64,
        /// m, map frame.
        y_m: f64,
        /// rad about +z.
        yaw_rad: f64,
    },
    /// One laser scan.
    Scan(LaserScan),
    /// One wrist-camera image.
    Frame {
        /// Sequence number.
        seq: u64,
        /// PNG file, relative to the log's folder.
        image: String,
        /// The camera model.
        intrinsics: Intrinsics,
    },
    /// Arm position targets.
    JointTargets {
        /// rad.
        q_rad: Vec<f64>,
    },
    /// Jaw command.
    Gripper {
        /// The command.
        command: GripperCommand,
    },
    /// Base command.
    BaseVelocity {
        /// m/s.
        v_m_s: f64,
        /// rad/s.
        w_rad_s: f64,
    },
    /// A phase announced.
    Phase {
        /// Which.
        phase: Phase,
        /// True when it ended, false when it began.
        done: bool,
    },
}

/// Writes a log as the robot runs.
pub struct LogWriter {
    dir: PathBuf,
    events: BufWriter<std::fs::File>,
    error: Option<LogError>,
    last_targets: Option<Vec<f64>>,
    last_velocity: Option<(f64, f64)>,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> LogError {
    LogError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

impl LogWriter {
    /// Creates `dir` (and `dir/frames`), writes `log.json` and opens
    /// `events.jsonl`.
    pub fn create(dir: &Path, header: &LogHeader) -> Result<LogWriter, LogError> {
        let frames = dir.join("frames");
        std::fs::create_dir_all(&frames).map_err(|e| io_err(&frames, e))?;
        let hp = dir.join("log.json");
        let text = serde_json::to_string_pretty(header).map_err(|e| io_err(&hp, e))?;
        std::fs::write(&hp, text).map_err(|e| io_err(&hp, e))?;
        let ep = dir.join("events.jsonl");
        let f = std::fs::File::create(&ep).map_err(|e| io_err(&ep, e))?;
        Ok(LogWriter {
            dir: dir.to_path_buf(),
            events: BufWriter::new(f),
            error: None,
            last_targets: None,
            last_velocity: None,
        })
    }

    /// Appends one event. A write error is kept and reported by
    /// [`LogWriter::finish`] (the robot goes on).
    pub fn push(&mut self, t_s: f64, kind: EventKind) {
        if self.error.is_some() {
            return;
        }
        // Commands held over many steps are written when they change.
        match &kind {
            EventKind::JointTargets { q_rad } => {
                if self.last_targets.as_ref() == Some(q_rad) {
                    return;
                }
                self.last_targets = Some(q_rad.clone());
            }
            EventKind::BaseVelocity { v_m_s, w_rad_s } => {
                if self.last_velocity == Some((*v_m_s, *w_rad_s)) {
                    return;
                }
                self.last_velocity = Some((*v_m_s, *w_rad_s));
            }
            _ => {}
        }
        let ev = Event { t_s, kind };
        let r = serde_json::to_string(&ev)
            .map_err(|e| e.to_string())
            .and_then(|l| writeln!(self.events, "{l}").map_err(|e| e.to_string()));
        if let Err(e) = r {
            self.error = Some(io_err(&self.dir.join("events.jsonl"), e));
        }
    }

    /// Writes one frame's image and its event.
    pub fn frame(&mut self, t_s: f64, seq: u64, image: &image::RgbImage, intrinsics: Intrinsics) {
        if self.error.is_some() {
            return;
        }
        let name = format!("frames/frame_{seq:06}.png");
        let p = self.dir.join(&name);
        if let Err(e) = image.save(&p) {
            self.error = Some(io_err(&p, e));
            return;
        }
        self.push(
            t_s,
            EventKind::Frame {
                seq,
                image: name,
                intrinsics,
            },
        );
    }

    /// Flushes the events; the first error met while writing, if any.
    pub fn finish(mut self) -> Result<(), LogError> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let ep = self.dir.join("events.jsonl");
        self.events.flush().map_err(|e| io_err(&ep, e))
    }
}

/// A log read back.
pub struct Log {
    /// Its folder.
    pub dir: PathBuf,
    /// `log.json`.
    pub header: LogHeader,
    /// `events.jsonl`, in order.
    pub events: Vec<Event>,
}

impl Log {
    /// Reads `dir/log.json` and `dir/events.jsonl`; errors name the file,
    /// the line and what is wrong.
    pub fn read(dir: &Path) -> Result<Log, LogError> {
        let hp = dir.join("log.json");
        let text = std::fs::read_to_string(&hp).map_err(|e| io_err(&hp, e))?;
        let header: LogHeader = serde_json::from_str(&text).map_err(|e| LogError::Invalid {
            path: hp.clone(),
            reason: e.to_string(),
        })?;
        if header.format != FORMAT || header.version != VERSION {
            return Err(LogError::Invalid {
                path: hp,
                reason: format!(
                    "format {:?} version {} (this build reads {FORMAT:?} version {VERSION})",
                    header.format, header.version
                ),
            });
        }
        if !(header.dt_s.is_finite() && header.dt_s > 0.0) {
            return Err(LogError::Invalid {
                path: hp,
                reason: format!("dt_s must be a positive number, got {}", header.dt_s),
            });
        }
        let ep = dir.join("events.jsonl");
        let f = std::fs::File::open(&ep).map_err(|e| io_err(&ep, e))?;
        let mut events = Vec::new();
        for (n, line) in std::io::BufReader::new(f).lines().enumerate() {
            let line = line.map_err(|e| io_err(&ep, e))?;
            if line.trim().is_empty() {
                continue;
            }
            let ev: Event = serde_json::from_str(&line).map_err(|e| LogError::Invalid {
                path: ep.clone(),
                reason: format!("line {}: {e}", n + 1),
            })?;
            if !ev.t_s.is_finite() {
                return Err(LogError::Invalid {
                    path: ep.clone(),
                    reason: format!("line {}: t_s is not a finite number", n + 1),
                });
            }
            events.push(ev);
        }
        Ok(Log {
            dir: dir.to_path_buf(),
            header,
            events,
        })
    }
}
