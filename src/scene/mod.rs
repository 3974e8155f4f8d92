//! Scenes: TOML files ([`spec`]) validated into runtime [`Scene`]s, the
//! object catalogue ([`catalogue`]) with its procedural meshes
//! ([`shapes`]) and textures ([`texture`]), and the graded family of
//! unknown objects ([`family`]). Mesh files load through
//! [`crate::mesh::import`].
//!
//! Every problem found in a scene file is reported as a [`SceneError`]
//! naming the file, the field (a path such as `objects[1].mass_kg`) and why.

pub mod catalogue;
pub use crate::mesh::shapes;
pub mod family;
pub mod spec;
pub mod texture;

use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use crate::map::{Furniture, KnownMap};
pub use spec::{CollisionSpec, DeliverySpec, PhysicsSpec, SceneSpec, TrialSpec};

use crate::math::{iso_from_xyz_rpy, Iso3, Point3, Pose2, Vec3};
use crate::mesh::TriMesh;
use crate::robot::RobotModel;

/// A scene file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file cannot be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The scene file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema (unknown
    /// field, wrong type, missing field). The message names the field.
    #[error("{path}: {message}")]
    Parse {
        /// The scene file.
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A field holds a value that cannot work.
    #[error("{path}: {field}: {reason}")]
    Invalid {
        /// The scene file.
        path: PathBuf,
        /// The field, e.g. `objects[0].mass_kg`.
        field: String,
        /// Why it cannot work.
        reason: String,
    },
}

/// Where an object's mesh came from.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectSource {
    /// A catalogue object by name.
    Catalogue(String),
    /// A user mesh file.
    Mesh(PathBuf),
}

/// A validated object.
#[derive(Clone, Debug)]
pub struct ObjectDesc {
    /// Name from the scene.
    pub name: String,
    /// Catalogue entry or mesh file.
    pub source: ObjectSource,
    /// The mesh in the object frame, metres (scale applied).
    pub mesh: Arc<TriMesh>,
    /// The file the mesh was loaded from.
    pub mesh_path: PathBuf,
    /// Texture image, if textured.
    pub texture: Option<PathBuf>,
    /// Procedural texture seed for untextured meshes, if asked for.
    pub procedural_texture_seed: Option<u64>,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Friction coefficient.
    pub friction: f64,
    /// Release pose, `world_from_object`.
    pub world_from_object: Iso3,
    /// Collision shape construction.
    pub collision: CollisionSpec,
    /// Per-axis scale applied to the mesh file.
    pub scale: [f64; 3],
    /// The mesh file's up axis.
    pub up_axis: spec::UpAxis,
    /// Whether it is drawn textured.
    pub textured: bool,
    /// Family, for reports.
    pub family: Option<String>,
    /// Difficulty grade, for reports.
    pub grade: Option<u32>,
    /// What was wrong with the object's files but not fatal, each naming
    /// the file.
    pub warnings: Vec<String>,
}

/// The robot as a scene places it.
#[derive(Clone, Debug)]
pub struct RobotDesc {
    /// The kinematic model (from the URDF).
    pub model: Arc<RobotModel>,
    /// Base start pose on the floor.
    pub base_start: Pose2,
    /// Grip force per finger, N.
    pub grip_force_n: f64,
    /// Wheel slip noise, fraction of travel (1 sigma).
    pub odometry_slip_frac: f64,
    /// Encoder noise, rad (1 sigma).
    pub encoder_noise_rad: f64,
    /// Arm joint positions at the start, rad.
    pub initial_joints: Vec<f64>,
    /// The foam on the pads.
    pub pad_foam: crate::contact::PadFoam,
}

/// A validated scene, ready to simulate.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The scene file.
    pub path: PathBuf,
    /// Its name (file stem).
    pub name: String,
    /// Free text.
    pub description: Option<String>,
    /// Seed of the trial.
    pub seed: u64,
    /// The robot.
    pub robot: RobotDesc,
    /// Floor friction, if there is a floor.
    pub floor_friction: Option<f64>,
    /// Furniture.
    pub tables: Vec<Furniture>,
    /// The known map's extent and resolution.
    pub map: spec::MapSpec,
    /// Objects; the first is the target.
    pub objects: Vec<ObjectDesc>,
    /// Physics settings.
    pub physics: PhysicsSpec,
    /// Trial timing.
    pub trial: TrialSpec,
    /// Light, background and wrist camera.
    pub render: RenderSettings,
    /// The delivery task after the lift, if any (paper 6.4).
    pub delivery: Option<DeliverySpec>,
    /// The observation path (`[observation]`, validated).
    pub observation: crate::planning::observe::ObservationConfig,
    /// The silhouettes and the visual hull (`[silhouette]`, validated).
    pub silhouette: crate::perception::silhouette::SilhouetteConfig,
    /// An explicit rough target position for the robot, world x, y, m.
    pub target_hint: Option<[f64; 2]>,
    /// Noise of the default hint (1 sigma per axis, clipped at 3 sigma), m.
    pub target_hint_noise_m: f64,
}

impl Scene {
    /// What was wrong with the scene's files but not fatal (missing or
    /// unreadable material textures, open meshes), each naming the file.
    pub fn warnings(&self) -> Vec<String> {
        self.objects
            .iter()
            .flat_map(|o| o.warnings.iter().cloned())
            .collect()
    }

    /// The brain's brief: the known map, the robot model, the configs and
    /// the rough target hint (the scene's `target_hint`, or the placed
    /// target's bounding-box centre with seeded noise of
    /// `target_hint_noise_m`, from the scene's seed). Never the exact
    /// spawn pose.
    pub fn task(&self) -> crate::task::Task {
        crate::task::Task {
            name: self.name.clone(),
            map: self.known_map(),
            target_hint_xy: self.target_hint_xy(),
            robot: self.robot.model.clone(),
            observation: self.observation,
            silhouette: self.silhouette,
            trial: self.trial.clone(),
            delivery: self.delivery.clone(),
            pads: crate::contact::PadPress {
                foam: self.robot.pad_foam,
                grip_force_n: self.robot.grip_force_n,
            },
        }
    }

    /// The known map: the furniture boxes, the mapped area, the floor.
    pub fn known_map(&self) -> KnownMap {
        KnownMap {
            furniture: self.tables.clone(),
            bounds_m: self.map.bounds_m,
            cell_m: self.map.cell_m,
            floor: self.floor_friction.is_some(),
        }
    }

    /// The rough target position handed to the robot, world x, y, m (see
    /// [`Scene::task`]); the origin when there is no object.
    pub fn target_hint_xy(&self) -> [f64; 2] {
        use rand::SeedableRng;
        use rand_distr::Distribution;
        if let Some(h) = self.target_hint {
            return h;
        }
        let Some(o) = self.objects.first() else {
            return [0.0, 0.0];
        };
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for v in &o.mesh.positions {
            let w = o.world_from_object * v;
            for k in 0..2 {
                lo[k] = lo[k].min(w[k]);
                hi[k] = hi[k].max(w[k]);
            }
        }
        let centre = if lo[0].is_finite() {
            [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0]
        } else {
            let t = o.world_from_object.translation.vector;
            [t.x, t.y]
        };
        let sigma = self.target_hint_noise_m;
        let Ok(n) = rand_distr::Normal::new(0.0, sigma) else {
            return centre;
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed ^ TARGET_HINT_SEED_SALT);
        let mut d = || n.sample(&mut rng).clamp(-3.0 * sigma, 3.0 * sigma);
        [centre[0] + d(), centre[1] + d()]
    }
}

/// Mixed into the scene's seed for the target hint's noise (so that the
/// hint's draw is independent of the other seeded noise).
const TARGET_HINT_SEED_SALT: u64 = 0x7A26_E7F1_17C3_5D09;

/// Validated rendering settings of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    /// Unit vector towards the directional light, world frame.
    pub light_direction: Vec3,
    /// Light colour times intensity, linear RGB.
    pub light_colour: [f32; 3],
    /// Ambient light, linear RGB.
    pub ambient: [f32; 3],
    /// Background colour, linear RGB.
    pub background: [f32; 3],
    /// Floor checker colours, linear RGB.
    pub floor_colours: [[f32; 3]; 2],
    /// Floor checker square side, m.
    pub floor_tile_m: f64,
    /// Wrist-camera intrinsics.
    pub intrinsics: crate::math::camera::Intrinsics,
    /// Near clipping distance, m.
    pub near_m: f64,
    /// Gaussian pixel noise, 8-bit levels (0 = off).
    pub noise_std: f64,
    /// Exposure gain on linear radiance (1 = off).
    pub exposure_gain: f64,
}

impl Default for RenderSettings {
    fn default() -> Self {
        let spec = spec::RenderSpec::default();
        let cx = Ctx {
            path: Path::new("<default>"),
        };
        render_settings(&cx, &spec).unwrap_or_else(|e| unreachable!("defaults are valid: {e}"))
    }
}

fn render_settings(cx: &Ctx, r: &spec::RenderSpec) -> Result<RenderSettings, SceneError> {
    cx.finite("render.light_direction", &r.light_direction)?;
    let d = Vec3::new(
        r.light_direction[0],
        r.light_direction[1],
        r.light_direction[2],
    );
    if d.norm() < 1e-9 {
        return Err(cx.invalid("render.light_direction", "must not be the zero vector"));
    }
    let colours: [(&str, &[f32]); 5] = [
        ("render.light_colour", &r.light_colour),
        ("render.ambient", &r.ambient),
        ("render.background", &r.background),
        ("render.floor_colours[0]", &r.floor_colours[0]),
        ("render.floor_colours[1]", &r.floor_colours[1]),
    ];
    for (name, c) in colours {
        if let Some(v) = c.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(cx.invalid(
                name,
                format!("colour components must be finite and >= 0, got {v}"),
            ));
        }
    }
    cx.positive("render.floor_tile_m", r.floor_tile_m)?;
    let c = &r.camera;
    if c.width == 0 || c.height == 0 || c.width > 8192 || c.height > 8192 {
        return Err(cx.invalid(
            "render.camera.width",
            format!(
                "image size {}x{} must be within 1..=8192 on each side",
                c.width, c.height
            ),
        ));
    }
    let intrinsics = match (c.hfov_deg, c.fx, c.fy, c.cx, c.cy) {
        (Some(_), Some(_), ..) => {
            return Err(cx.invalid(
                "render.camera.hfov_deg",
                "give either `hfov_deg` or `fx`/`fy`/`cx`/`cy`, not both",
            ))
        }
        (h, None, None, None, None) => {
            let h = h.unwrap_or(60.0);
            cx.positive("render.camera.hfov_deg", h)?;
            if h >= 170.0 {
                return Err(cx.invalid(
                    "render.camera.hfov_deg",
                    format!("{h} deg is too wide for a pinhole camera (< 170)"),
                ));
            }
            crate::math::camera::Intrinsics::from_hfov(c.width, c.height, h.to_radians())
        }
        (None, Some(fx), fy, cxp, cyp) => {
            let missing: Vec<&str> = [("fy", fy), ("cx", cxp), ("cy", cyp)]
                .iter()
                .filter(|(_, v)| v.is_none())
                .map(|(n, _)| *n)
                .collect();
            if !missing.is_empty() {
                return Err(cx.invalid(
                    format!("render.camera.{}", missing[0]),
                    format!(
                        "explicit intrinsics need fx, fy, cx and cy; missing {}",
                        missing.join(", ")
                    ),
                ));
            }
            crate::math::camera::Intrinsics {
                fx,
                fy: fy.unwrap_or(fx),
                cx: cxp.unwrap_or(0.0),
                cy: cyp.unwrap_or(0.0),
                width: c.width,
                height: c.height,
            }
        }
        (_, None, ..) => {
            return Err(cx.invalid(
                "render.camera.fx",
                "explicit intrinsics need fx, fy, cx and cy; fx is missing",
            ))
        }
    };
    intrinsics
        .validate()
        .map_err(|e| cx.invalid("render.camera", e.to_string()))?;
    cx.positive("render.camera.near_m", c.near_m)?;
    cx.non_negative("render.camera.noise_std", c.noise_std)?;
    cx.positive("render.camera.exposure_gain", c.exposure_gain)?;
    Ok(RenderSettings {
        light_direction: d.normalize(),
        light_colour: r.light_colour,
        ambient: r.ambient,
        background: r.background,
        floor_colours: r.floor_colours,
        floor_tile_m: r.floor_tile_m,
        intrinsics,
        near_m: c.near_m,
        noise_std: c.noise_std,
        exposure_gain: c.exposure_gain,
    })
}

/// Checks `[observation]`: every field names itself in the error.
fn observation(
    cx: &Ctx,
    o: &crate::planning::observe::ObservationConfig,
) -> Result<crate::planning::observe::ObservationConfig, SceneError> {
    if !(2..=5000).contains(&o.frames) {
        return Err(cx.invalid(
            "observation.frames",
            format!("must be between 2 and 5000, got {}", o.frames),
        ));
    }
    cx.positive("observation.standoff_m", o.standoff_m)?;
    cx.positive("observation.frame_interval_s", o.frame_interval_s)?;
    cx.finite("observation.aim_height_m", &[o.aim_height_m])?;
    cx.non_negative("observation.arc_deg", o.arc_deg)?;
    if o.arc_deg > 360.0 {
        return Err(cx.invalid(
            "observation.arc_deg",
            format!("must be at most 360, got {}", o.arc_deg),
        ));
    }
    for (name, v) in [
        ("observation.elevation_low_deg", o.elevation_low_deg),
        ("observation.elevation_high_deg", o.elevation_high_deg),
    ] {
        cx.finite(name, &[v])?;
        // At +-90 deg the camera looks along world up, which is the top of
        // its image: the view has no defined roll.
        if !(-85.0..=89.0).contains(&v) {
            return Err(cx.invalid(name, format!("must be between -85 and 89 deg, got {v}")));
        }
    }
    if o.plan_stride == 0 {
        return Err(cx.invalid("observation.plan_stride", "must be at least 1"));
    }
    if !(1..=8).contains(&o.stations) {
        return Err(cx.invalid(
            "observation.stations",
            format!("must be between 1 and 8, got {}", o.stations),
        ));
    }
    cx.finite("observation.station_step_deg", &[o.station_step_deg])?;
    if !(o.station_step_deg > 0.0 && o.station_step_deg <= 90.0) {
        return Err(cx.invalid(
            "observation.station_step_deg",
            format!("must be in (0, 90] deg, got {}", o.station_step_deg),
        ));
    }
    for (field, v, lo, hi) in [
        ("observation.nbv_step_deg", o.nbv_step_deg, 5.0, 180.0),
        ("observation.nbv_backoff_m", o.nbv_backoff_m, 0.0, 1.0),
        ("observation.nbv_min_gain", o.nbv_min_gain, 0.0, 1.0),
        ("observation.nbv_voxel_m", o.nbv_voxel_m, 0.001, 0.02),
        (
            "observation.nbv_grasp_weight",
            o.nbv_grasp_weight,
            0.0,
            100.0,
        ),
        (
            "observation.nbv_grasp_radius_m",
            o.nbv_grasp_radius_m,
            0.0,
            0.2,
        ),
    ] {
        cx.finite(field, &[v])?;
        if !(lo..=hi).contains(&v) {
            return Err(cx.invalid(field, format!("must be in [{lo}, {hi}], got {v}")));
        }
    }
    if let Some(b) = o.nbv_time_budget_s {
        cx.finite("observation.nbv_time_budget_s", &[b])?;
        if b <= 0.0 {
            return Err(cx.invalid(
                "observation.nbv_time_budget_s",
                format!("must be positive (leave it out for no budget), got {b}"),
            ));
        }
    }
    if o.nbv_grasp_candidates > 1000 {
        return Err(cx.invalid(
            "observation.nbv_grasp_candidates",
            format!("must be at most 1000, got {}", o.nbv_grasp_candidates),
        ));
    }
    if !(1..=32).contains(&o.nbv_carve_every) {
        return Err(cx.invalid(
            "observation.nbv_carve_every",
            format!("must be between 1 and 32, got {}", o.nbv_carve_every),
        ));
    }
    cx.finite("observation.station_backoff_m", &[o.station_backoff_m])?;
    if !(0.0..=1.0).contains(&o.station_backoff_m) {
        return Err(cx.invalid(
            "observation.station_backoff_m",
            format!("must be in [0, 1] m, got {}", o.station_backoff_m),
        ));
    }
    Ok(*o)
}

struct Ctx<'a> {
    path: &'a Path,
}

impl Ctx<'_> {
    fn invalid(&self, field: impl Into<String>, reason: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            path: self.path.to_path_buf(),
            field: field.into(),
            reason: reason.into(),
        }
    }

    fn finite(&self, field: &str, v: &[f64]) -> Result<(), SceneError> {
        if let Some(x) = v.iter().find(|x| !x.is_finite()) {
            return Err(self.invalid(field, format!("must be a finite number, got {x}")));
        }
        Ok(())
    }

    fn positive(&self, field: &str, v: f64) -> Result<(), SceneError> {
        self.finite(field, &[v])?;
        if v <= 0.0 {
            return Err(self.invalid(field, format!("must be positive, got {v}")));
        }
        Ok(())
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<(), SceneError> {
        self.finite(field, &[v])?;
        if v < 0.0 {
            return Err(self.invalid(field, format!("must not be negative, got {v}")));
        }
        Ok(())
    }

    fn file(&self, field: &str, rel: &str) -> Result<PathBuf, SceneError> {
        let dir = self.path.parent().unwrap_or(Path::new("."));
        let p = dir.join(rel);
        if !p.is_file() {
            return Err(self.invalid(field, format!("file not found: {}", p.display())));
        }
        Ok(p)
    }
}

fn deg(v: [f64; 3]) -> [f64; 3] {
    [v[0].to_radians(), v[1].to_radians(), v[2].to_radians()]
}

/// Reads, parses and validates a scene file.
pub fn load(path: &Path) -> Result<Scene, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_str(path, &text)
}

/// Parses and validates scene text as if read from `path` (relative paths
/// resolve against its folder).
pub fn from_str(path: &Path, text: &str) -> Result<Scene, SceneError> {
    let spec: SceneSpec = toml::from_str(text).map_err(|e| {
        let at = e
            .span()
            .map(|s| {
                let before = &text[..s.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let col = before.len() - before.rfind('\n').map(|i| i + 1).unwrap_or(0) + 1;
                format!("line {line}, column {col}: ")
            })
            .unwrap_or_default();
        SceneError::Parse {
            path: path.to_path_buf(),
            message: format!("{at}{}", e.message().trim_end()),
        }
    })?;
    validate(path, spec)
}

/// Validates a parsed scene.
pub fn validate(path: &Path, spec: SceneSpec) -> Result<Scene, SceneError> {
    let cx = Ctx { path };
    let robot = robot_desc(&cx, &spec.robot)?;
    let target_hint = target_hint(&cx, &spec)?;
    // Environment.
    let env = &spec.environment;
    cx.non_negative("environment.floor_friction", env.floor_friction)?;
    let tables = tables(&cx, env, &robot.model, robot.base_start)?;
    map(&cx, &env.map)?;
    // Objects.
    if spec.objects.is_empty() {
        return Err(cx.invalid(
            "objects",
            "the scene has no object; add an [[objects]] table",
        ));
    }
    let mut objects: Vec<ObjectDesc> = Vec::new();
    for (i, o) in spec.objects.iter().enumerate() {
        let d = object(&cx, i, o, &objects, env.floor, &tables, &robot.model)?;
        objects.push(d);
    }
    physics_and_trial(&cx, &spec.physics, &spec.trial)?;
    let render = render_settings(&cx, &spec.render)?;
    delivery(&cx, &spec.delivery, &env.map)?;
    let delivery = spec.delivery.clone();
    let observation = observation(&cx, &spec.observation)?;
    spec.silhouette
        .validate()
        .map_err(|e| cx.invalid(format!("silhouette.{}", e.field), e.reason))?;
    Ok(Scene {
        path: path.to_path_buf(),
        name: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scene".into()),
        description: spec.description.clone(),
        seed: spec.seed,
        robot,
        floor_friction: env.floor.then_some(env.floor_friction),
        tables,
        map: env.map.clone(),
        objects,
        physics: spec.physics.clone(),
        trial: spec.trial.clone(),
        render,
        delivery,
        observation,
        silhouette: spec.silhouette,
        target_hint,
        target_hint_noise_m: spec.target_hint_noise_m,
    })
}

/// Checks `[robot]`: the URDF loads, the base pose, grip force, noise and
/// initial joints are valid.
fn robot_desc(cx: &Ctx, r: &spec::RobotSpec) -> Result<RobotDesc, SceneError> {
    let urdf = match &r.urdf {
        Some(u) => cx.file("robot.urdf", u)?,
        None => crate::robot::default_urdf_path(),
    };
    let model =
        RobotModel::load(&urdf, &r.names).map_err(|e| cx.invalid("robot.urdf", e.to_string()))?;
    cx.finite("robot.base_pose", &r.base_pose)?;
    cx.positive("robot.grip_force_n", r.grip_force_n)?;
    if r.grip_force_n > 500.0 {
        return Err(cx.invalid(
            "robot.grip_force_n",
            format!("{} N is beyond any jaw gripper (max 500)", r.grip_force_n),
        ));
    }
    pad_foam(cx, &r.pad_foam, model.gripper.pad_thickness_m)?;
    cx.non_negative("robot.odometry_slip_frac", r.odometry_slip_frac)?;
    cx.non_negative("robot.encoder_noise_rad", r.encoder_noise_rad)?;
    let initial_joints = match &r.initial_joints {
        Some(q) => {
            cx.finite("robot.initial_joints", q)?;
            if q.len() != model.dof() {
                return Err(cx.invalid(
                    "robot.initial_joints",
                    format!("has {} values; the arm has {} joints", q.len(), model.dof()),
                ));
            }
            for (i, (qi, l)) in q.iter().zip(&model.limits).enumerate() {
                if *qi < l.lower || *qi > l.upper {
                    return Err(cx.invalid(
                        format!("robot.initial_joints[{i}]"),
                        format!(
                            "{qi} rad is outside joint '{}' limits [{}, {}]",
                            model.arm_joints[i], l.lower, l.upper
                        ),
                    ));
                }
            }
            q.clone()
        }
        None => model.home(),
    };
    let base_start = Pose2 {
        x: r.base_pose[0],
        y: r.base_pose[1],
        yaw: r.base_pose[2].to_radians(),
    };
    Ok(RobotDesc {
        model: Arc::new(model),
        base_start,
        grip_force_n: r.grip_force_n,
        odometry_slip_frac: r.odometry_slip_frac,
        encoder_noise_rad: r.encoder_noise_rad,
        initial_joints,
        pad_foam: r.pad_foam,
    })
}

/// Checks `[robot.pad_foam]`: a foam's modulus, thinner than the pad,
/// a friction coefficient in range.
fn pad_foam(cx: &Ctx, f: &crate::contact::PadFoam, pad_thickness_m: f64) -> Result<(), SceneError> {
    use crate::contact::{FOAM_MAX_MODULUS_PA, FOAM_MIN_MODULUS_PA};
    cx.positive("robot.pad_foam.modulus_pa", f.modulus_pa)?;
    if !(FOAM_MIN_MODULUS_PA..=FOAM_MAX_MODULUS_PA).contains(&f.modulus_pa) {
        return Err(cx.invalid(
            "robot.pad_foam.modulus_pa",
            format!(
                "{} Pa is not a foam's modulus ({FOAM_MIN_MODULUS_PA}..{FOAM_MAX_MODULUS_PA} Pa)",
                f.modulus_pa
            ),
        ));
    }
    cx.positive("robot.pad_foam.thickness_m", f.thickness_m)?;
    if f.thickness_m >= pad_thickness_m - 1e-4 {
        return Err(cx.invalid(
            "robot.pad_foam.thickness_m",
            format!(
                "{:.1} mm of foam does not fit in the URDF's {:.1} mm pad (a backing must remain)",
                f.thickness_m * 1e3,
                pad_thickness_m * 1e3
            ),
        ));
    }
    cx.positive("robot.pad_foam.friction", f.friction)?;
    if f.friction > 3.0 {
        return Err(cx.invalid(
            "robot.pad_foam.friction",
            format!("{} is beyond any foam's friction (max 3)", f.friction),
        ));
    }
    Ok(())
}

/// Checks the target hint and its noise.
fn target_hint(cx: &Ctx, spec: &SceneSpec) -> Result<Option<[f64; 2]>, SceneError> {
    if let Some(h) = &spec.target_hint {
        cx.finite("target_hint", h)?;
    }
    cx.non_negative("target_hint_noise_m", spec.target_hint_noise_m)?;
    if spec.target_hint_noise_m > spec::MAX_TARGET_HINT_NOISE_M {
        return Err(cx.invalid(
            "target_hint_noise_m",
            format!(
                "{} m is beyond {} m (a third of the localiser's search radius)",
                spec.target_hint_noise_m,
                spec::MAX_TARGET_HINT_NOISE_M
            ),
        ));
    }
    Ok(spec.target_hint)
}

/// Checks `[[environment.tables]]`: sizes, poses, friction, colours, a
/// top the arm can reach, the base not starting inside one.
fn tables(
    cx: &Ctx,
    env: &spec::EnvironmentSpec,
    model: &RobotModel,
    base_start: Pose2,
) -> Result<Vec<Furniture>, SceneError> {
    let reach = model.max_reach_m();
    let shoulder = model.shoulder_in_base();
    let mut tables = Vec::new();
    for (i, t) in env.tables.iter().enumerate() {
        let f = |name: &str| format!("environment.tables[{i}].{name}");
        cx.finite(&f("size"), &t.size)?;
        if t.size.iter().any(|s| *s <= 0.0) {
            return Err(cx.invalid(
                f("size"),
                format!("extents must be positive, got {:?}", t.size),
            ));
        }
        cx.finite(&f("position"), &t.position)?;
        cx.finite(&f("rpy_deg"), &t.rpy_deg)?;
        cx.non_negative(&f("friction"), t.friction)?;
        if let Some(v) = t.colour.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(cx.invalid(
                f("colour"),
                format!("colour components must be finite and >= 0, got {v}"),
            ));
        }
        let fur = Furniture {
            name: t.name.clone(),
            half_extents: Vec3::new(t.size[0] / 2.0, t.size[1] / 2.0, t.size[2] / 2.0),
            world_from_box: iso_from_xyz_rpy(t.position, deg(t.rpy_deg)),
            friction: t.friction,
            colour: t.colour,
        };
        let top = fur.top_z();
        if top > shoulder.z + reach {
            return Err(cx.invalid(
                f("size"),
                format!(
                    "table '{}' has its top at {:.2} m, higher than the arm can reach ({:.2} m): unreachable table",
                    t.name,
                    top,
                    shoulder.z + reach
                ),
            ));
        }
        // The base footprint must not start inside furniture that reaches the floor.
        let b = base_start.to_iso3();
        let [hx, hy] = model.base_half_extents;
        let overlaps = (0..=8).any(|k| {
            let (sx, sy) = match k {
                8 => (0.0, 0.0),
                _ => ([-1.0, 0.0, 1.0][k % 3], [-1.0, 0.0, 1.0][k / 3 % 3]),
            };
            let p = b * Point3::new(sx * hx, sy * hy, 0.05);
            fur.contains(&p, 0.0)
        });
        if overlaps {
            return Err(cx.invalid(
                "robot.base_pose",
                format!("the base starts inside table '{}'", t.name),
            ));
        }
        tables.push(fur);
    }
    Ok(tables)
}

/// Checks `[environment.map]`.
fn map(cx: &Ctx, m: &spec::MapSpec) -> Result<(), SceneError> {
    cx.positive("environment.map.cell_m", m.cell_m)?;
    cx.finite("environment.map.bounds_m", &m.bounds_m)?;
    if m.bounds_m[2] <= m.bounds_m[0] || m.bounds_m[3] <= m.bounds_m[1] {
        return Err(cx.invalid(
            "environment.map.bounds_m",
            "must be [x_min, y_min, x_max, y_max] with min < max",
        ));
    }
    Ok(())
}

/// Checks `[[objects]]` entry `i` (`earlier`: the entries before it):
/// its source (catalogue or mesh), scale, texture, mass, friction and a
/// release pose above the floor, outside every table and reachable.
fn object(
    cx: &Ctx,
    i: usize,
    o: &spec::ObjectSpec,
    earlier: &[ObjectDesc],
    floor: bool,
    tables: &[Furniture],
    model: &RobotModel,
) -> Result<ObjectDesc, SceneError> {
    let f = |name: &str| format!("objects[{i}].{name}");
    if earlier.iter().any(|p| p.name == o.name) {
        return Err(cx.invalid(f("name"), format!("'{}' is used by two objects", o.name)));
    }
    let (source, mesh_path, entry) = match (&o.catalogue, &o.mesh) {
        (Some(_), Some(_)) => {
            return Err(cx.invalid(f("mesh"), "give either `catalogue` or `mesh`, not both"))
        }
        (None, None) => {
            return Err(cx.invalid(f("mesh"), "needs a `catalogue` name or a `mesh` file"))
        }
        (Some(c), None) => {
            let e = catalogue::entry(c).ok_or_else(|| {
                cx.invalid(
                    f("catalogue"),
                    format!(
                        "unknown catalogue object '{c}'; known: {}",
                        catalogue::names().join(", ")
                    ),
                )
            })?;
            let p = catalogue::obj_path(c, o.textured);
            if !p.is_file() {
                return Err(cx.invalid(
                    f("catalogue"),
                    format!(
                        "asset {} is missing; run `graspbed assets` to regenerate the catalogue",
                        p.display()
                    ),
                ));
            }
            (ObjectSource::Catalogue(c.clone()), p, Some(e))
        }
        (None, Some(mp)) => {
            let p = cx.file(&f("mesh"), mp)?;
            (ObjectSource::Mesh(p.clone()), p, None)
        }
    };
    let (mut mesh, closed, volume, file_warnings) = object_mesh(cx, i, o, &mesh_path)?;
    let (texture, procedural_texture_seed) = object_texture(cx, i, o, &mut mesh)?;
    if !o.textured {
        for part in &mut mesh.parts {
            part.texture = None;
            part.texture_missing = false;
        }
        mesh.texture = None;
    }
    let mass_kg = match (o.mass_kg, o.density_kg_m3) {
        (Some(_), Some(_)) => {
            return Err(cx.invalid(
                f("mass_kg"),
                "give either `mass_kg` or `density_kg_m3`, not both",
            ))
        }
        (Some(m), None) => {
            cx.positive(&f("mass_kg"), m)?;
            m
        }
        (None, Some(d)) => {
            cx.positive(&f("density_kg_m3"), d)?;
            d * volume
        }
        (None, None) => match entry {
            Some(e) => e.mass_kg,
            None => {
                return Err(cx.invalid(
                    f("mass_kg"),
                    "a mesh object needs `mass_kg` or `density_kg_m3`",
                ))
            }
        },
    };
    let (lo_kg, hi_kg) = OBJECT_MASS_RANGE_KG;
    if !(mass_kg.is_finite() && (lo_kg..=hi_kg).contains(&mass_kg)) {
        let field = if o.density_kg_m3.is_some() {
            "density_kg_m3"
        } else {
            "mass_kg"
        };
        return Err(cx.invalid(
            f(field),
            format!(
                "gives a mass of {mass_kg:.3e} kg; objects must weigh from {} g to {} kg",
                lo_kg * 1e3,
                hi_kg
            ),
        ));
    }
    let friction = o.friction.or(entry.map(|e| e.friction)).unwrap_or(0.8);
    cx.non_negative(&f("friction"), friction)?;
    cx.finite(&f("position"), &o.position)?;
    cx.finite(&f("rpy_deg"), &o.rpy_deg)?;
    let world_from_object = iso_from_xyz_rpy(o.position, deg(o.rpy_deg));
    placement(
        cx,
        i,
        &o.name,
        &mesh,
        &world_from_object,
        floor,
        tables,
        model,
    )?;
    let warnings = object_warnings(cx, i, o, &mesh_path, closed, file_warnings);
    Ok(ObjectDesc {
        name: o.name.clone(),
        source,
        mesh: Arc::new(mesh),
        mesh_path,
        texture,
        procedural_texture_seed,
        mass_kg,
        friction,
        world_from_object,
        collision: o.collision,
        scale: o.scale,
        up_axis: o.up_axis,
        textured: o.textured,
        family: o.family.clone(),
        grade: o.grade,
        warnings,
    })
}

/// Smallest and largest extent of an object's bounding box (after
/// `scale`), m: from a screw to a shoebox.
pub const OBJECT_SIZE_RANGE_M: (f64, f64) = (0.005, 0.5);
/// Thinnest an object may be along its thinnest axis, m (a sheet of card).
pub const OBJECT_MIN_THICKNESS_M: f64 = 0.0005;
/// Lightest and heaviest object, kg.
pub const OBJECT_MASS_RANGE_KG: (f64, f64) = (0.001, 5.0);
/// Least volume an object's mesh (or, when open, its convex hull) must
/// enclose, m^3 (a 1 mm cube).
pub const OBJECT_MIN_VOLUME_M3: f64 = 1e-9;

/// Loads object `i`'s mesh (OBJ, STL or PLY), scales and turns it into the
/// z-up object frame, and checks that its size lies in
/// [`OBJECT_SIZE_RANGE_M`] and that it encloses volume. Returns it,
/// whether its surface is closed, its volume (m^3; an open surface's is
/// its convex hull's) and the file's import warnings.
fn object_mesh(
    cx: &Ctx,
    i: usize,
    o: &spec::ObjectSpec,
    mesh_path: &Path,
) -> Result<(TriMesh, bool, f64, Vec<String>), SceneError> {
    let f = |name: &str| format!("objects[{i}].{name}");
    cx.finite(&f("scale"), &o.scale)?;
    if o.scale.iter().any(|s| *s <= 0.0) {
        return Err(cx.invalid(f("scale"), format!("must be positive, got {:?}", o.scale)));
    }
    let imported = crate::mesh::import::load_mesh(mesh_path)
        .map_err(|e| cx.invalid(f("mesh"), e.to_string()))?;
    let mut mesh = imported.mesh.scaled(o.scale);
    if o.up_axis == spec::UpAxis::Y {
        mesh = mesh.y_up_to_z_up();
    }
    let (lo, hi) = mesh.bounds();
    let ext = hi - lo;
    let (largest, smallest) = (ext.max(), ext.min());
    let (min_m, max_m) = OBJECT_SIZE_RANGE_M;
    if !(largest.is_finite() && (min_m..=max_m).contains(&largest)) {
        return Err(cx.invalid(
            f("scale"),
            format!(
                "makes {} {:.4} m across at its largest; objects must measure from {} mm to {} m (is the mesh in mm? then scale = [0.001, 0.001, 0.001])",
                mesh_path.display(),
                largest,
                min_m * 1e3,
                max_m
            ),
        ));
    }
    if smallest < OBJECT_MIN_THICKNESS_M {
        return Err(cx.invalid(
            f("mesh"),
            format!(
                "{} is {:.2} mm thin at its thinnest (at least {} mm): a flat sheet encloses no volume",
                mesh_path.display(),
                smallest * 1e3,
                OBJECT_MIN_THICKNESS_M * 1e3
            ),
        ));
    }
    let closed = mesh.is_closed();
    let volume = if closed {
        mesh.signed_volume().abs()
    } else {
        mesh.hull_volume()
    };
    if volume < OBJECT_MIN_VOLUME_M3 {
        return Err(cx.invalid(
            f("mesh"),
            format!(
                "{} encloses {volume:.2e} m^3; an object needs at least {OBJECT_MIN_VOLUME_M3:.0e} m^3",
                mesh_path.display()
            ),
        ));
    }
    Ok((mesh, closed, volume, imported.warnings))
}

/// Object `i`'s texture: the scene's own `texture` (an error when it is
/// missing or does not decode), or the mesh's single material texture;
/// and the procedural texture seed: the scene's, or one from the object's
/// name when a material's texture is missing or does not decode (such a
/// part is then marked missing).
fn object_texture(
    cx: &Ctx,
    i: usize,
    o: &spec::ObjectSpec,
    mesh: &mut TriMesh,
) -> Result<(Option<PathBuf>, Option<u64>), SceneError> {
    let f = |name: &str| format!("objects[{i}].{name}");
    let mut seed = o.procedural_texture_seed;
    let fallback_seed = || {
        // FNV-1a of the name: stable across runs and platforms.
        o.name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        })
    };
    if !o.textured {
        return Ok((None, seed));
    }
    if let Some(t) = &o.texture {
        let p = cx.file(&f("texture"), t)?;
        texture_decodes(&p).map_err(|why| cx.invalid(f("texture"), why))?;
        return Ok((Some(p), seed));
    }
    for part in &mut mesh.parts {
        if part
            .texture
            .as_ref()
            .is_some_and(|t| texture_decodes(t).is_err())
        {
            part.texture = None;
            part.texture_missing = true;
        }
    }
    let bad = mesh.parts.iter().any(|p| p.texture_missing);
    if bad && seed.is_none() {
        seed = Some(fallback_seed());
    }
    let single = match mesh.parts.as_slice() {
        [one] => one.texture.clone(),
        [] => mesh.texture.clone().filter(|t| texture_decodes(t).is_ok()),
        _ => None,
    };
    mesh.texture = single.clone();
    Ok((single, seed))
}

/// Whether `path` decodes as an image; Err: why not.
pub fn texture_decodes(path: &Path) -> Result<(), String> {
    image::ImageReader::open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .with_guessed_format()
        .map_err(|e| format!("{}: {e}", path.display()))?
        .decode()
        .map(|_| ())
        .map_err(|e| {
            format!(
                "{} is not a readable PNG or JPEG image: {e}",
                path.display()
            )
        })
}

/// The warnings of object `i`: its mesh file's (missing or unreadable
/// textures), and an open surface's when its mass comes from a density.
fn object_warnings(
    cx: &Ctx,
    i: usize,
    o: &spec::ObjectSpec,
    mesh_path: &Path,
    closed: bool,
    file_warnings: Vec<String>,
) -> Vec<String> {
    let mut w: Vec<String> = file_warnings
        .into_iter()
        .filter(|_| o.textured && o.texture.is_none())
        .map(|m| format!("{}: objects[{i}].mesh: {m}", cx.path.display()))
        .collect();
    if !closed && o.density_kg_m3.is_some() {
        w.push(format!(
            "{}: objects[{i}].mesh: {} is open or not manifold; its mass comes from its convex hull's volume",
            cx.path.display(),
            mesh_path.display()
        ));
    }
    w
}

/// Checks that object `i` (named `name`, `mesh` released at
/// `world_from_object`) starts above the floor, outside every table, and
/// where the arm can reach it from some side of its table.
#[allow(clippy::too_many_arguments)]
fn placement(
    cx: &Ctx,
    i: usize,
    name: &str,
    mesh: &TriMesh,
    world_from_object: &Iso3,
    floor: bool,
    tables: &[Furniture],
    model: &RobotModel,
) -> Result<(), SceneError> {
    let f = |field: &str| format!("objects[{i}].{field}");
    let reach = model.max_reach_m();
    let shoulder = model.shoulder_in_base();
    let world_pts: Vec<Point3> = mesh
        .positions
        .iter()
        .map(|p| world_from_object * p)
        .collect();
    let min_z = world_pts.iter().map(|p| p.z).fold(f64::MAX, f64::min);
    if floor && min_z < -1e-3 {
        return Err(cx.invalid(
            f("position"),
            format!("object '{}' starts {:.3} m below the floor", name, -min_z),
        ));
    }
    for t in tables {
        let inside = world_pts.iter().filter(|p| t.contains(p, 1e-3)).count();
        if inside > 0 {
            return Err(cx.invalid(
                f("position"),
                format!(
                    "object '{}' starts inside table '{}' ({inside} of its {} vertices are inside the box); raise it above the top at z = {:.3} m",
                    name,
                    t.name,
                    world_pts.len(),
                    t.top_z()
                ),
            ));
        }
        // Reachability: an object deep inside a big table cannot be reached from any side.
        let c = t
            .world_from_box
            .inverse_transform_point(&Point3::from(world_from_object.translation.vector));
        let (hx, hy) = (t.half_extents.x, t.half_extents.y);
        if c.x.abs() < hx && c.y.abs() < hy {
            let to_edge = (hx - c.x.abs()).min(hy - c.y.abs());
            let standoff = model.base_half_extents[0] - shoulder.x;
            if to_edge + standoff > reach {
                return Err(cx.invalid(
                    f("position"),
                    format!(
                        "object '{}' is {:.2} m from the nearest edge of table '{}'; the arm reaches {:.2} m from the base: unreachable from any base position",
                        name, to_edge, t.name, reach - standoff
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Checks `[physics]` and `[trial]`.
fn physics_and_trial(cx: &Ctx, ph: &PhysicsSpec, tr: &TrialSpec) -> Result<(), SceneError> {
    cx.positive("physics.dt_s", ph.dt_s)?;
    if ph.dt_s > 0.05 {
        return Err(cx.invalid(
            "physics.dt_s",
            format!("{} s is too coarse for grasping (max 0.05)", ph.dt_s),
        ));
    }
    if ph.solver_iterations == 0 || ph.solver_iterations > 200 {
        return Err(cx.invalid("physics.solver_iterations", "must be between 1 and 200"));
    }
    if ph.mass_matrix_substeps == 0 || ph.mass_matrix_substeps > 200 {
        return Err(cx.invalid("physics.mass_matrix_substeps", "must be between 1 and 200"));
    }
    cx.finite("physics.gravity", &ph.gravity)?;
    cx.non_negative("physics.settle_s", ph.settle_s)?;
    for (name, v) in [
        ("physics.length_unit_m", ph.length_unit_m),
        ("physics.arm_stiffness", ph.arm_stiffness),
        ("physics.arm_damping", ph.arm_damping),
        ("physics.pad_damping_n_s_m", ph.pad_damping_n_s_m),
        ("physics.contact_hz", ph.contact_hz),
        ("physics.contact_damping_ratio", ph.contact_damping_ratio),
        ("physics.contact_prediction_m", ph.contact_prediction_m),
    ] {
        cx.positive(name, v)?;
    }
    if ph.pad_cells.iter().any(|&n| n == 0 || n > 64) {
        return Err(cx.invalid("physics.pad_cells", "each count must be between 1 and 64"));
    }
    for (name, v) in [
        ("trial.approach_m", tr.approach_m),
        ("trial.approach_speed_m_s", tr.approach_speed_m_s),
        ("trial.close_s", tr.close_s),
        ("trial.lift_m", tr.lift_m),
        ("trial.lift_speed_m_s", tr.lift_speed_m_s),
        ("trial.shake_hz", tr.shake_hz),
    ] {
        cx.positive(name, v)?;
    }
    for (name, v) in [
        ("trial.hold_s", tr.hold_s),
        ("trial.shake_linear_m", tr.shake_linear_m),
        ("trial.shake_angle_deg", tr.shake_angle_deg),
        ("trial.shake_s", tr.shake_s),
    ] {
        cx.non_negative(name, v)?;
    }
    Ok(())
}

fn delivery(cx: &Ctx, d: &Option<DeliverySpec>, map: &spec::MapSpec) -> Result<(), SceneError> {
    let Some(d) = d else { return Ok(()) };
    let finite = d.person.iter().chain(&d.zone_centre).all(|v| v.is_finite());
    if !finite {
        return Err(cx.invalid("delivery", "person and zone_centre must be finite numbers"));
    }
    let b = map.bounds_m;
    let inside = |x: f64, y: f64| x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3];
    if !inside(d.person[0], d.person[1]) {
        return Err(cx.invalid(
            "delivery.person",
            format!("{:?} lies outside the map {b:?}", d.person),
        ));
    }
    if !inside(d.zone_centre[0], d.zone_centre[1]) {
        return Err(cx.invalid(
            "delivery.zone_centre",
            format!("{:?} lies outside the map {b:?}", d.zone_centre),
        ));
    }
    if !(d.zone_centre[2] >= 0.0 && d.zone_centre[2] <= 1.5) {
        return Err(cx.invalid("delivery.zone_centre", "height must be 0-1.5 m"));
    }
    if !(d.zone_radius_m > 0.0 && d.zone_radius_m <= 0.5) {
        return Err(cx.invalid(
            "delivery.zone_radius_m",
            format!("{} is not in (0, 0.5] m", d.zone_radius_m),
        ));
    }
    if !(d.standoff_m >= 0.2 && d.standoff_m <= 1.0) {
        return Err(cx.invalid(
            "delivery.standoff_m",
            format!("{} is not in [0.2, 1] m", d.standoff_m),
        ));
    }
    Ok(())
}
