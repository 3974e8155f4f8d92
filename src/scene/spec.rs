//! Scene files as plain serde data (TOML). Every table rejects unknown
//! fields; defaults are documented on each field. Validation into the
//! runtime [`crate::scene::Scene`] happens in [`crate::scene::load`].

use serde::{Deserialize, Serialize};

fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}

pub use crate::planning::deliver::DeliverySpec;
pub use crate::planning::motion::TrialSpec;

/// A whole scene file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    /// Free text shown in reports.
    #[serde(default)]
    pub description: Option<String>,
    /// Seed for every random choice of a trial (noise, sampling). Default 0.
    #[serde(default)]
    pub seed: u64,
    /// The rough target position the robot is given, world `[x, y]`, m.
    /// Default: the placed target's bounding-box centre plus seeded noise
    /// of `target_hint_noise_m`.
    #[serde(default)]
    pub target_hint: Option<[f64; 2]>,
    /// Noise of the default target hint, m: each of x and y gets a seeded
    /// Gaussian offset with this standard deviation, clipped at 3 sigma.
    /// Default 0.03. Ignored when `target_hint` is given.
    #[serde(default = "default_hint_noise")]
    pub target_hint_noise_m: f64,
    /// The robot.
    #[serde(default)]
    pub robot: RobotSpec,
    /// Floor, tables and the map.
    #[serde(default)]
    pub environment: EnvironmentSpec,
    /// Objects; the first is the grasp target.
    #[serde(default)]
    pub objects: Vec<ObjectSpec>,
    /// Physics settings.
    #[serde(default)]
    pub physics: PhysicsSpec,
    /// Grasp trial timing (lift, hold, shake).
    #[serde(default)]
    pub trial: TrialSpec,
    /// Rendering: light, background and the wrist camera.
    #[serde(default)]
    pub render: RenderSpec,
    /// A delivery task after the lift (paper 6.4); none by default.
    #[serde(default)]
    pub delivery: Option<DeliverySpec>,
    /// The wrist camera's observation path (frames, standoff, arc,
    /// elevations) for the reconstructed model; the defaults suit the
    /// bundled arm.
    #[serde(default)]
    pub observation: crate::planning::observe::ObservationConfig,
    /// The silhouettes, the occupancy grid and the visual hull of the
    /// reconstructed model (background learning, carving, the hull's
    /// stand-in and keep-out rules, unknown space as occupied); the
    /// defaults suit the bundled camera and objects.
    #[serde(default)]
    pub silhouette: crate::perception::silhouette::SilhouetteConfig,
}

fn default_hint_noise() -> f64 {
    DEFAULT_TARGET_HINT_NOISE_M
}

/// Default `target_hint_noise_m`, m.
pub const DEFAULT_TARGET_HINT_NOISE_M: f64 = 0.03;
/// Largest `target_hint_noise_m`, m: a third of the localiser's default
/// search radius (0.15 m), so that the 3-sigma hint still finds the object.
pub const MAX_TARGET_HINT_NOISE_M: f64 = 0.05;

/// The robot: which URDF, where it starts, how hard it grips.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// URDF file, relative to the scene file. Default: the bundled
    /// `assets/robots/yamabico_katana.urdf`.
    #[serde(default)]
    pub urdf: Option<String>,
    /// Base start pose on the floor: `[x_m, y_m, yaw_deg]`. Default `[0, 0, 0]`.
    #[serde(default)]
    pub base_pose: [f64; 3],
    /// Force each finger closes with, N. Default 15 (holds a 0.5 kg object).
    #[serde(default = "default_grip")]
    pub grip_force_n: f64,
    /// Odometry noise: wheel slip as a fraction of each wheel's travel (1 sigma).
    #[serde(default)]
    pub odometry_slip_frac: f64,
    /// Joint encoder noise, rad (1 sigma). Default 0.
    #[serde(default)]
    pub encoder_noise_rad: f64,
    /// Initial arm joint positions, rad. Default: the model's home pose.
    #[serde(default)]
    pub initial_joints: Option<Vec<f64>>,
    /// Link and joint names, for robots other than the bundled one.
    #[serde(default)]
    pub names: crate::robot::RobotNames,
    /// The foam on the pads' faces: `modulus_pa`, `thickness_m`,
    /// `friction` (see [`crate::contact::PadFoam`]).
    #[serde(default)]
    pub pad_foam: crate::contact::PadFoam,
}

fn default_grip() -> f64 {
    15.0
}

impl Default for RobotSpec {
    fn default() -> Self {
        Self {
            urdf: None,
            base_pose: [0.0; 3],
            grip_force_n: default_grip(),
            odometry_slip_frac: 0.0,
            encoder_noise_rad: 0.0,
            initial_joints: None,
            names: Default::default(),
            pad_foam: Default::default(),
        }
    }
}

/// The static environment.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentSpec {
    /// Whether there is a floor at z = 0. Default true.
    #[serde(default = "yes")]
    pub floor: bool,
    /// Floor friction coefficient. Default 0.8.
    #[serde(default = "default_friction")]
    pub floor_friction: f64,
    /// Tables and other furniture, as boxes.
    #[serde(default)]
    pub tables: Vec<BoxSpec>,
    /// The known 2-D map the base plans on.
    #[serde(default)]
    pub map: MapSpec,
}

fn default_friction() -> f64 {
    0.8
}

impl Default for EnvironmentSpec {
    fn default() -> Self {
        Self {
            floor: true,
            floor_friction: default_friction(),
            tables: Vec::new(),
            map: MapSpec::default(),
        }
    }
}

/// A box of furniture.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Name used in messages and reports.
    pub name: String,
    /// Full extents `[x, y, z]`, m.
    pub size: [f64; 3],
    /// Centre of the box, world frame, m.
    pub position: [f64; 3],
    /// Orientation as roll, pitch, yaw in degrees. Default `[0, 0, 0]`.
    #[serde(default)]
    pub rpy_deg: [f64; 3],
    /// Friction coefficient. Default 0.8.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Colour for rendering, linear RGB in 0..1. Default light wood
    /// `[0.62, 0.48, 0.32]`.
    #[serde(default = "default_table_colour")]
    pub colour: [f32; 3],
}

fn default_table_colour() -> [f32; 3] {
    [0.62, 0.48, 0.32]
}

/// The known occupancy map (built from the furniture boxes).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapSpec {
    /// `[x_min, y_min, x_max, y_max]` of the mapped floor area, m.
    #[serde(default = "default_bounds")]
    pub bounds_m: [f64; 4],
    /// Cell size of the occupancy grid, m. Default 0.05.
    #[serde(default = "default_cell")]
    pub cell_m: f64,
}

fn default_bounds() -> [f64; 4] {
    [-1.5, -1.5, 2.5, 1.5]
}
fn default_cell() -> f64 {
    0.05
}

impl Default for MapSpec {
    fn default() -> Self {
        Self {
            bounds_m: default_bounds(),
            cell_m: default_cell(),
        }
    }
}

/// How an object's collision shape is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CollisionSpec {
    /// Convex hull if the mesh is nearly convex, else convex decomposition.
    #[default]
    Auto,
    /// Convex hull (fills cavities).
    ConvexHull,
    /// VHACD convex decomposition (keeps cavities and handles).
    Decomposition,
}

/// The up axis of a mesh file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum UpAxis {
    /// z up, the project's convention.
    #[default]
    Z,
    /// y up (z towards the viewer).
    Y,
}

/// One object: from the catalogue or from a mesh file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Name used in messages and reports.
    pub name: String,
    /// A catalogue object (`box`, `cup`, `toy`, `stapler`, `ornament`, `bottle`).
    #[serde(default)]
    pub catalogue: Option<String>,
    /// A mesh file (OBJ with its MTL and textures, STL or PLY), relative to
    /// the scene file.
    #[serde(default)]
    pub mesh: Option<String>,
    /// Which axis of the mesh file points up: `z` (default) or `y` (most
    /// glTF-era exports); a y-up mesh is turned +90 deg about x after
    /// `scale`.
    #[serde(default)]
    pub up_axis: UpAxis,
    /// The object's family, for reports (e.g. `box`, `mug`); free text.
    #[serde(default)]
    pub family: Option<String>,
    /// The object's difficulty grade for reports, 1 (easiest) to 5.
    #[serde(default)]
    pub grade: Option<u32>,
    /// Use the textured variant (catalogue) or the texture (mesh). Default true.
    #[serde(default = "yes")]
    pub textured: bool,
    /// Per-axis scale applied to the mesh. Default `[1, 1, 1]`.
    #[serde(default = "unit_scale")]
    pub scale: [f64; 3],
    /// Texture image (PNG or JPEG), relative to the scene file; overrides the MTL's `map_Kd`.
    #[serde(default)]
    pub texture: Option<String>,
    /// Seed of a procedural texture, used when the mesh has no texture.
    #[serde(default)]
    pub procedural_texture_seed: Option<u64>,
    /// Mass, kg (exclusive with `density_kg_m3`). Catalogue default applies if neither.
    #[serde(default)]
    pub mass_kg: Option<f64>,
    /// Density, kg/m^3 (exclusive with `mass_kg`).
    #[serde(default)]
    pub density_kg_m3: Option<f64>,
    /// Friction coefficient. Default: catalogue value, else 0.8.
    #[serde(default)]
    pub friction: Option<f64>,
    /// Where the object is released, world frame, m (it then drops and settles).
    pub position: [f64; 3],
    /// Orientation as roll, pitch, yaw in degrees. Default `[0, 0, 0]`.
    #[serde(default)]
    pub rpy_deg: [f64; 3],
    /// Collision shape construction. Default `auto`.
    #[serde(default)]
    pub collision: CollisionSpec,
}

fn unit_scale() -> [f64; 3] {
    [1.0; 3]
}

/// Physics settings. The defaults are those measured to make grasps
/// behave (see the project's NOTES and docs/PIPELINE.md, "Physics
/// notes"): 60 Hz, 16 solver iterations.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSpec {
    /// Time step, s. Default 1/60.
    #[serde(default = "default_dt")]
    pub dt_s: f64,
    /// Solver iterations. Default 16: at 8 the hand sank up to 5 mm into
    /// held objects (docs/PIPELINE.md, "Physics notes").
    #[serde(default = "default_iters")]
    pub solver_iterations: usize,
    /// How many consecutive solver iterations (rapier's substeps) share the
    /// arm's multibody mass matrix: it is rebuilt at the start of each step
    /// and then every this many substeps. Default 8: twice a step at 16
    /// iterations, every 8.3 ms at 60 Hz (MuJoCo builds it once a step).
    /// 1 rebuilds it before every substep, as upstream rapier does, and a
    /// direct box trial takes 2.3x as long; 8 changed 4 of the heavy
    /// suite's 640 outcomes (2 either way) and none of the unknown suite's
    /// 128 oracle trials (docs/RESULTS.md). Must be 1 to 200.
    #[serde(default = "default_mass_matrix_substeps")]
    pub mass_matrix_substeps: usize,
    /// Gravity, m/s^2, world frame. Default `[0, 0, -9.81]`.
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
    /// Longest time objects are given to settle before a trial, s. Default
    /// 3: an object nudged off its balance has time to fall and rest.
    #[serde(default = "default_settle")]
    pub settle_s: f64,
    /// Characteristic length of the scene, m: rapier's contact tolerances
    /// scale with it (allowed penetration = 0.005 x this). Default 0.1.
    #[serde(default = "default_length_unit")]
    pub length_unit_m: f64,
    /// Arm joint motor stiffness (acceleration-based). Default 1e5.
    #[serde(default = "default_arm_k")]
    pub arm_stiffness: f64,
    /// Arm joint motor damping. Default 630.
    #[serde(default = "default_arm_d")]
    pub arm_damping: f64,
    /// Pad damping, N s/m. Default 50. The pad's spring stiffness is the
    /// foam's on a flat face, E A / h (`robot.pad_foam`).
    #[serde(default = "default_pad_d")]
    pub pad_damping_n_s_m: f64,
    /// Foam cells of each pad in the simulator, across the pad's width
    /// (tcp x) and along its length (tcp z): each is a Winkler spring whose
    /// compression a ray measures every step ([`crate::contact`]). Default
    /// `[10, 14]`: 2.6 mm cells on the bundled 26 x 36 mm pad; halving
    /// them changes a patch's area and torsion by under 10 %
    /// (`tests/pad_foam.rs`).
    #[serde(default = "default_pad_cells")]
    pub pad_cells: [usize; 2],
    /// Natural frequency of rapier's soft contacts, Hz. Default 120. A
    /// contact's steady penetration under a load F is about
    /// F / (m_eff (2 pi f)^2): at 60 Hz a 0.1 kg pad's corner sank 2.6 mm
    /// into a held toy under the 15 N grip (by that estimate, a quarter of
    /// that at 120 Hz; measured at 120 Hz, the toy's direct grasp reads 0.0 mm
    /// past the foam).
    #[serde(default = "default_contact_hz")]
    pub contact_hz: f64,
    /// Damping ratio of rapier's soft contacts. Default 10 (no bounce).
    #[serde(default = "default_contact_damping")]
    pub contact_damping_ratio: f64,
    /// How far apart rapier already makes (speculative) contacts, m.
    /// Default 0.005. Measured with 120 Hz contacts on 76 quick oracle
    /// trials: 72 lifted at dt and 72 at dt/4 with 5 mm, against 66 and
    /// 72 with rapier's default (2 mm at the default length unit). Why it
    /// helps at dt is not established.
    #[serde(default = "default_prediction")]
    pub contact_prediction_m: f64,
    /// How the simulator moves the base: `planar` (a link of the arm's
    /// multibody on x, y, yaw joints driven by servos: the contact solver
    /// knows its velocity, so a held object is carried), `kinematic` (the
    /// multibody's kinematic root, moved by setting its pose: zero velocity
    /// to the contact solver) or `auto` (default: `planar` when the scene
    /// has a `[delivery]`, else `kinematic`). Measured: `kinematic` drops
    /// the carried bottle within 10-20 cm of driving; `planar` delivers it,
    /// but its oracle grasps of the stapler and the toy rotate in the pads
    /// (tilt 84-104 deg against 7-10 deg), for a reason not yet found.
    #[serde(default)]
    pub base_joints: BaseJoints,
}

/// See [`PhysicsSpec::base_joints`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseJoints {
    /// `planar` with a delivery task, else `kinematic`.
    #[default]
    Auto,
    /// x, y, yaw joints with servos.
    Planar,
    /// A kinematic root moved by pose.
    Kinematic,
}

fn default_dt() -> f64 {
    1.0 / 60.0
}
fn default_iters() -> usize {
    16
}
fn default_mass_matrix_substeps() -> usize {
    8
}
fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}
fn default_settle() -> f64 {
    3.0
}
fn default_length_unit() -> f64 {
    0.1
}
fn default_arm_k() -> f64 {
    1e5
}
fn default_arm_d() -> f64 {
    630.0
}
fn default_pad_d() -> f64 {
    50.0
}
fn default_pad_cells() -> [usize; 2] {
    [10, 14]
}
fn default_contact_hz() -> f64 {
    120.0
}
fn default_contact_damping() -> f64 {
    10.0
}
fn default_prediction() -> f64 {
    0.005
}

impl Default for PhysicsSpec {
    fn default() -> Self {
        Self {
            dt_s: default_dt(),
            solver_iterations: default_iters(),
            mass_matrix_substeps: default_mass_matrix_substeps(),
            gravity: default_gravity(),
            settle_s: default_settle(),
            length_unit_m: default_length_unit(),
            arm_stiffness: default_arm_k(),
            arm_damping: default_arm_d(),
            pad_damping_n_s_m: default_pad_d(),
            pad_cells: default_pad_cells(),
            contact_hz: default_contact_hz(),
            contact_damping_ratio: default_contact_damping(),
            contact_prediction_m: default_prediction(),
            base_joints: BaseJoints::Auto,
        }
    }
}

/// How scenes are rendered (wrist camera and report views).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderSpec {
    /// Direction *towards* the directional light, world frame (need not be
    /// unit length). Default `[0.4, -0.3, 1.0]`: high, slightly to the side.
    #[serde(default = "default_light_dir")]
    pub light_direction: [f64; 3],
    /// Light colour times intensity, linear RGB. Default `[0.85, 0.85, 0.82]`.
    #[serde(default = "default_light_colour")]
    pub light_colour: [f32; 3],
    /// Ambient light, linear RGB. Default `[0.30, 0.30, 0.32]`.
    #[serde(default = "default_ambient")]
    pub ambient: [f32; 3],
    /// Background (sky) colour, linear RGB. Default `[0.55, 0.62, 0.70]`.
    #[serde(default = "default_background")]
    pub background: [f32; 3],
    /// Floor colours of the checker pattern, linear RGB.
    #[serde(default = "default_floor_colours")]
    pub floor_colours: [[f32; 3]; 2],
    /// Side of one floor checker square, m. Default 0.5.
    #[serde(default = "default_floor_tile")]
    pub floor_tile_m: f64,
    /// The wrist camera.
    #[serde(default)]
    pub camera: CameraSpec,
}

fn default_light_dir() -> [f64; 3] {
    [0.4, -0.3, 1.0]
}
fn default_light_colour() -> [f32; 3] {
    [0.85, 0.85, 0.82]
}
fn default_ambient() -> [f32; 3] {
    [0.30, 0.30, 0.32]
}
fn default_background() -> [f32; 3] {
    [0.55, 0.62, 0.70]
}
fn default_floor_colours() -> [[f32; 3]; 2] {
    [[0.42, 0.42, 0.42], [0.30, 0.30, 0.30]]
}
fn default_floor_tile() -> f64 {
    0.5
}

impl Default for RenderSpec {
    fn default() -> Self {
        Self {
            light_direction: default_light_dir(),
            light_colour: default_light_colour(),
            ambient: default_ambient(),
            background: default_background(),
            floor_colours: default_floor_colours(),
            floor_tile_m: default_floor_tile(),
            camera: CameraSpec::default(),
        }
    }
}

/// The wrist camera: intrinsics and optional sensor effects. Intrinsics are
/// either `hfov_deg` (square pixels, centred principal point) or all of
/// `fx`, `fy`, `cx`, `cy` (pixels, pixel-centre convention of
/// [`crate::math::camera`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Image width, pixels. Default 640.
    #[serde(default = "default_width")]
    pub width: u32,
    /// Image height, pixels. Default 480.
    #[serde(default = "default_height")]
    pub height: u32,
    /// Horizontal field of view, degrees. Default 60 (when no `fx` is given).
    #[serde(default)]
    pub hfov_deg: Option<f64>,
    /// Focal length along u, pixels.
    #[serde(default)]
    pub fx: Option<f64>,
    /// Focal length along v, pixels.
    #[serde(default)]
    pub fy: Option<f64>,
    /// Principal point u, pixels.
    #[serde(default)]
    pub cx: Option<f64>,
    /// Principal point v, pixels.
    #[serde(default)]
    pub cy: Option<f64>,
    /// Near clipping distance, m. Default 0.01.
    #[serde(default = "default_near")]
    pub near_m: f64,
    /// Gaussian pixel noise, standard deviation in 8-bit levels (0-255),
    /// added per channel after exposure. Default 0 (off).
    #[serde(default)]
    pub noise_std: f64,
    /// Exposure gain applied to linear radiance before sRGB encoding.
    /// Default 1 (off).
    #[serde(default = "one")]
    pub exposure_gain: f64,
}

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_near() -> f64 {
    0.01
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            width: default_width(),
            height: default_height(),
            hfov_deg: None,
            fx: None,
            fy: None,
            cx: None,
            cy: None,
            near_m: default_near(),
            noise_std: 0.0,
            exposure_gain: 1.0,
        }
    }
}
