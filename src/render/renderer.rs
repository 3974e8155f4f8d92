//! The renderer proper: pipelines, uploaded scene assets, per-view drawing
//! and readback.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use image::RgbaImage;

use super::frame::{linear_to_srgb8, srgb8_to_linear, to_gray};
use super::geometry::{self, RenderMesh, Vertex};
use super::overlay::{Overlay, OverlayVertex};
use super::{CameraImage, FrameTruth, Gpu, RenderError, RenderedFrame, SensorEffects, ViewCamera};
use crate::math::Iso3;
use crate::robot::urdf_rs;
use crate::scene::{RenderSettings, Scene};

const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Stride of per-draw uniforms (the largest minimum offset alignment).
const DRAW_STRIDE: u64 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ViewUniform {
    clip_from_world: [[f32; 4]; 4],
    light_dir: [f32; 4],
    light_rgb: [f32; 4],
    ambient_rgb: [f32; 4],
    eye: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DrawUniform {
    world_from_model: [[f32; 4]; 4],
    colour: [f32; 4],
    colour2: [f32; 4],
    params: [f32; 4],
}

/// How a material maps its texture.
#[derive(Clone, Copy, Debug, PartialEq)]
enum TexMode {
    None = 0,
    Uv = 1,
    Checker = 2,
    Triplanar = 3,
}

impl TexMode {
    /// Every mapping, in the order of their values (the index of each one's
    /// mesh pipeline).
    const ALL: [TexMode; 4] = [
        TexMode::None,
        TexMode::Uv,
        TexMode::Checker,
        TexMode::Triplanar,
    ];
}

struct Material {
    bind_group: wgpu::BindGroup,
    colour: [f32; 3],
    colour2: [f32; 3],
    mode: TexMode,
    repeat_per_m: f32,
}

struct GpuMesh {
    buffer: wgpu::Buffer,
    vertices: u32,
}

/// Where a drawable's pose comes from at render time.
#[derive(Clone, Debug)]
enum Attach {
    /// A robot link: `world_from_link * link_from_visual`.
    Link(String, Iso3),
    /// Scene object `i`.
    Object(usize),
    /// Fixed in the world.
    Fixed(Iso3),
}

struct Drawable {
    mesh: usize,
    material: usize,
    attach: Attach,
}

/// A scene's render assets on the GPU (meshes, textures, materials) and
/// its lighting. Built once per scene by [`Renderer::load_scene`].
pub struct WorldAssets {
    meshes: Vec<GpuMesh>,
    materials: Vec<Material>,
    drawables: Vec<Drawable>,
    /// The scene's render settings (light, camera, sensor effects).
    pub settings: RenderSettings,
    /// Name of the wrist-camera link.
    pub camera_link: String,
    /// Sensor effects of the wrist camera (seeded from the scene seed).
    pub effects: SensorEffects,
}

impl WorldAssets {
    /// Number of things drawn per view.
    pub fn drawables(&self) -> usize {
        self.drawables.len()
    }

    /// The wrist camera for the given poses.
    pub fn wrist_camera(&self, poses: &BodyPoses) -> Result<ViewCamera, RenderError> {
        let w = poses.links.get(&self.camera_link).ok_or_else(|| {
            RenderError::Config(format!(
                "the robot has no link '{}' for the wrist camera",
                self.camera_link
            ))
        })?;
        Ok(ViewCamera {
            intrinsics: self.settings.intrinsics,
            world_from_cam: *w,
            near_m: self.settings.near_m,
        })
    }
}

/// Every body's pose at one instant, as the renderer needs it.
#[derive(Clone, Debug, Default)]
pub struct BodyPoses {
    /// `world_from_link` by URDF link name.
    pub links: BTreeMap<String, Iso3>,
    /// `world_from_object` per scene object.
    pub objects: Vec<Iso3>,
}

impl BodyPoses {
    /// Reads the simulator's current state (ground truth: rendering only).
    pub fn from_sim(sim: &crate::sim::SimWorld) -> BodyPoses {
        BodyPoses {
            links: sim.truth_link_poses().into_iter().collect(),
            objects: (0..sim.objects.len())
                .map(|i| sim.truth_object_pose(i))
                .collect(),
        }
    }
}

struct Targets {
    width: u32,
    height: u32,
    colour: wgpu::Texture,
    depth: wgpu::Texture,
    depth_linear: wgpu::Buffer,
    colour_read: wgpu::Buffer,
    depth_read: wgpu::Buffer,
    depth_bind: wgpu::BindGroup,
    params: wgpu::Buffer,
    padded_row: u32,
    /// Depth is copied straight to the readback buffer (Vulkan) instead of
    /// through the compute pass (GL cannot copy depth textures).
    depth_direct: bool,
}

/// Draws scenes. One per thread of work; many can share one [`Gpu`].
pub struct Renderer {
    gpu: Arc<Gpu>,
    /// One mesh pipeline per [`TexMode`] (indexed by it): the shader's
    /// `TEX_MODE` is a pipeline constant, so the software rasteriser
    /// compiles only the mapping in use. Measured on the texture-less
    /// bottle's episode (Vulkan/lavapipe): with the mode a uniform, the
    /// untaken tri-planar branch alone cost 5.8 of 15.1 ms per wrist frame.
    mesh_pipelines: [wgpu::RenderPipeline; 4],
    overlay_pipeline: wgpu::RenderPipeline,
    depth_pipeline: wgpu::ComputePipeline,
    tex_layout: wgpu::BindGroupLayout,
    depth_layout: wgpu::BindGroupLayout,
    view_buf: wgpu::Buffer,
    view_bind: wgpu::BindGroup,
    draw_buf: wgpu::Buffer,
    draw_bind: wgpu::BindGroup,
    draw_capacity: u64,
    draw_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    targets: Option<Targets>,
}

fn shader(device: &wgpu::Device, label: &str, src: &str) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(std::borrow::Cow::Owned(src.to_string())),
    })
}

fn uniform_entry(
    binding: u32,
    vis: wgpu::ShaderStages,
    dynamic: bool,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: vis,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: dynamic,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A render pipeline drawing into the colour + depth targets (reversed Z,
/// depth test GreaterEqual) with one vertex buffer; `constants` are the
/// fragment shader's pipeline-overridable constants.
#[allow(clippy::too_many_arguments)]
fn scene_pipeline(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    stride: u64,
    attributes: &[wgpu::VertexAttribute],
    depth_write: bool,
    blend: wgpu::BlendState,
    constants: &[(&str, f64)],
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: stride,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes,
            })],
        },
        primitive: wgpu::PrimitiveState::default(),
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(depth_write),
            depth_compare: Some(wgpu::CompareFunction::GreaterEqual),
            stencil: wgpu::StencilState::default(),
            bias: wgpu::DepthBiasState::default(),
        }),
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module,
            entry_point: Some("fs_main"),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants,
                ..Default::default()
            },
            targets: &[Some(wgpu::ColorTargetState {
                format: COLOUR_FORMAT,
                blend: Some(blend),
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

fn mat4(m: &nalgebra::Matrix4<f64>) -> [[f32; 4]; 4] {
    let mut out = [[0f32; 4]; 4];
    for (c, col) in out.iter_mut().enumerate() {
        for (r, v) in col.iter_mut().enumerate() {
            *v = m[(r, c)] as f32;
        }
    }
    out
}

fn gpu_scope<T>(gpu: &Gpu, f: impl FnOnce() -> T) -> Result<T, RenderError> {
    let scope = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);
    let out = f();
    match pollster::block_on(scope.pop()) {
        Some(e) => Err(RenderError::Gpu(e.to_string())),
        None => Ok(out),
    }
}

impl Renderer {
    /// Builds the pipelines on a device.
    pub fn new(gpu: Arc<Gpu>) -> Result<Renderer, RenderError> {
        let g = gpu.clone();
        gpu_scope(&g, move || Self::build(gpu))
    }

    /// A renderer on the process-wide shared device.
    pub fn shared() -> Result<Renderer, RenderError> {
        Renderer::new(Gpu::shared()?)
    }

    /// The device this renderer draws with.
    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    fn build(gpu: Arc<Gpu>) -> Renderer {
        let device = &gpu.device;
        let vf = wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT;
        let view_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view"),
            entries: &[uniform_entry(0, vf, false)],
        });
        let draw_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("draw"),
            entries: &[uniform_entry(0, vf, true)],
        });
        let tex_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("texture"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let depth_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("depth copy"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: false },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                uniform_entry(2, wgpu::ShaderStages::COMPUTE, false),
            ],
        });
        let (mesh_pipelines, overlay_pipeline, depth_pipeline) = Self::pipelines(
            device,
            &view_layout,
            &draw_layout,
            &tex_layout,
            &depth_layout,
        );
        let view_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view"),
            size: std::mem::size_of::<ViewUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let view_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view"),
            layout: &view_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: view_buf.as_entire_binding(),
            }],
        });
        let draw_capacity = 64;
        let (draw_buf, draw_bind) = Self::draw_buffer(device, &draw_layout, draw_capacity);
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("repeat, trilinear"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            address_mode_w: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Linear,
            // Trilinear only: anisotropic filtering doubles to triples the
            // frame time on software rasterisers (measured on llvmpipe).
            anisotropy_clamp: 1,
            ..Default::default()
        });
        Renderer {
            gpu: gpu.clone(),
            mesh_pipelines,
            overlay_pipeline,
            depth_pipeline,
            tex_layout,
            depth_layout,
            view_buf,
            view_bind,
            draw_buf,
            draw_bind,
            draw_capacity,
            draw_layout,
            sampler,
            targets: None,
        }
    }

    /// The scene's mesh and overlay render pipelines and the depth-copy
    /// compute pipeline, from the shaders in `shaders/`.
    fn pipelines(
        device: &wgpu::Device,
        view_layout: &wgpu::BindGroupLayout,
        draw_layout: &wgpu::BindGroupLayout,
        tex_layout: &wgpu::BindGroupLayout,
        depth_layout: &wgpu::BindGroupLayout,
    ) -> (
        [wgpu::RenderPipeline; 4],
        wgpu::RenderPipeline,
        wgpu::ComputePipeline,
    ) {
        const VIEW: &str = include_str!("../../shaders/view.wgsl");
        let mesh_src = shader(
            device,
            "mesh.wgsl",
            &format!("{VIEW}{}", include_str!("../../shaders/mesh.wgsl")),
        );
        let overlay_src = shader(
            device,
            "overlay.wgsl",
            &format!("{VIEW}{}", include_str!("../../shaders/overlay.wgsl")),
        );
        let depth_src = shader(
            device,
            "depth.wgsl",
            include_str!("../../shaders/depth.wgsl"),
        );
        let mesh_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("mesh"),
            bind_group_layouts: &[Some(view_layout), Some(draw_layout), Some(tex_layout)],
            immediate_size: 0,
        });
        let overlay_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("overlay"),
            bind_group_layouts: &[Some(view_layout)],
            immediate_size: 0,
        });
        let depth_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("depth copy"),
            bind_group_layouts: &[Some(depth_layout)],
            immediate_size: 0,
        });
        let mesh_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];
        let mesh_pipelines = TexMode::ALL.map(|mode| {
            scene_pipeline(
                device,
                &format!("mesh ({mode:?})"),
                &mesh_layout,
                &mesh_src,
                std::mem::size_of::<Vertex>() as u64,
                &mesh_attrs,
                true,
                wgpu::BlendState::REPLACE,
                &[("TEX_MODE", mode as u32 as f64)],
            )
        });
        let overlay_attrs =
            wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4];
        let overlay_pipeline = scene_pipeline(
            device,
            "overlay",
            &overlay_layout,
            &overlay_src,
            std::mem::size_of::<OverlayVertex>() as u64,
            &overlay_attrs,
            false,
            wgpu::BlendState::ALPHA_BLENDING,
            &[],
        );
        let depth_pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("depth copy"),
            layout: Some(&depth_pl),
            module: &depth_src,
            entry_point: Some("cs_main"),
            compilation_options: Default::default(),
            cache: None,
        });
        (mesh_pipelines, overlay_pipeline, depth_pipeline)
    }

    fn draw_buffer(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        capacity: u64,
    ) -> (wgpu::Buffer, wgpu::BindGroup) {
        let buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("draws"),
            size: capacity * DRAW_STRIDE,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("draws"),
            layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &buf,
                    offset: 0,
                    size: std::num::NonZeroU64::new(std::mem::size_of::<DrawUniform>() as u64),
                }),
            }],
        });
        (buf, bind)
    }

    /// Uploads an RGBA8 sRGB image of any size with a full mip chain
    /// (averaged in linear light; level sizes halve rounding down, as wgpu
    /// sizes them). An image larger than the device allows is halved first.
    fn texture(&self, img: &RgbaImage, label: &str) -> wgpu::BindGroup {
        let device = &self.gpu.device;
        let max_dim = device.limits().max_texture_dimension_2d.max(1);
        let mut top = std::borrow::Cow::Borrowed(img);
        while top.width() > max_dim || top.height() > max_dim {
            top = std::borrow::Cow::Owned(downsample_linear(&top));
        }
        let img = top.as_ref();
        let (w, h) = img.dimensions();
        let levels = 32 - w.max(h).leading_zeros();
        let tex = device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
            mip_level_count: levels,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8UnormSrgb,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        let mut level = img.clone();
        for mip in 0..levels {
            let (lw, lh) = level.dimensions();
            self.gpu.queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &tex,
                    mip_level: mip,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                level.as_raw(),
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(4 * lw),
                    rows_per_image: Some(lh),
                },
                wgpu::Extent3d {
                    width: lw,
                    height: lh,
                    depth_or_array_layers: 1,
                },
            );
            if mip + 1 < levels {
                level = downsample_linear(&level);
            }
        }
        let view = tex.create_view(&wgpu::TextureViewDescriptor::default());
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout: &self.tex_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        })
    }

    fn upload_mesh(&self, m: &RenderMesh, label: &str) -> GpuMesh {
        let bytes: &[u8] = bytemuck::cast_slice(&m.vertices);
        let buffer = self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (bytes.len() as u64).max(16),
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if !bytes.is_empty() {
            self.gpu.queue.write_buffer(&buffer, 0, bytes);
        }
        GpuMesh {
            buffer,
            vertices: m.vertices.len() as u32,
        }
    }

    /// Uploads a scene's geometry and textures: the robot's URDF visuals,
    /// the objects' meshes and textures, the furniture and the floor.
    pub fn load_scene(&mut self, scene: &Scene) -> Result<WorldAssets, RenderError> {
        let g = self.gpu.clone();
        gpu_scope(&g, || self.load_scene_inner(scene))?
    }

    fn load_scene_inner(&mut self, scene: &Scene) -> Result<WorldAssets, RenderError> {
        let settings = scene.render.clone();
        let mut meshes = Vec::new();
        let mut materials: Vec<Material> = Vec::new();
        let mut drawables = Vec::new();
        let white = self.texture(&RgbaImage::from_pixel(1, 1, image::Rgba([255; 4])), "white");
        let mut textures: BTreeMap<PathBuf, usize> = BTreeMap::new();
        let plain = |materials: &mut Vec<Material>, colour: [f32; 3]| {
            materials.push(Material {
                bind_group: white.clone(),
                colour,
                colour2: colour,
                mode: TexMode::None,
                repeat_per_m: 1.0,
            });
            materials.len() - 1
        };
        // Floor.
        if scene.floor_friction.is_some() {
            let [a, b] = settings.floor_colours;
            materials.push(Material {
                bind_group: white.clone(),
                colour: a,
                colour2: b,
                mode: TexMode::Checker,
                repeat_per_m: (1.0 / settings.floor_tile_m) as f32,
            });
            meshes.push(self.upload_mesh(&geometry::plane(40.0), "floor"));
            drawables.push(Drawable {
                mesh: meshes.len() - 1,
                material: materials.len() - 1,
                attach: Attach::Fixed(Iso3::identity()),
            });
        }
        // Furniture.
        for t in &scene.tables {
            let h = t.half_extents;
            meshes.push(self.upload_mesh(
                &geometry::cuboid([h.x * 2.0, h.y * 2.0, h.z * 2.0]),
                &t.name,
            ));
            let m = plain(&mut materials, t.colour);
            drawables.push(Drawable {
                mesh: meshes.len() - 1,
                material: m,
                attach: Attach::Fixed(t.world_from_box),
            });
        }
        // Objects.
        for (i, o) in scene.objects.iter().enumerate() {
            if o.texture.is_none() && o.mesh.parts.len() > 1 {
                // One drawable per material part.
                for (k, part) in o.mesh.parts.iter().enumerate() {
                    let range = part.first_triangle..part.first_triangle + part.triangles;
                    let rm = RenderMesh::from_trimesh_triangles(&o.mesh, range);
                    meshes.push(self.upload_mesh(&rm, &format!("{}#{k}", o.name)));
                    let tex = match (&part.texture, part.texture_missing) {
                        (Some(p), _) => Some(TextureSource::File(p)),
                        (None, true) => Some(TextureSource::Procedural(
                            o.procedural_texture_seed.unwrap_or_default(),
                        )),
                        (None, false) => o.procedural_texture_seed.map(TextureSource::Procedural),
                    };
                    let material = match tex {
                        Some(t) => self.textured_material(o, t, &mut textures, &mut materials)?,
                        None => plain(&mut materials, part.diffuse),
                    };
                    drawables.push(Drawable {
                        mesh: meshes.len() - 1,
                        material,
                        attach: Attach::Object(i),
                    });
                }
                continue;
            }
            let rm = RenderMesh::from_trimesh(&o.mesh);
            meshes.push(self.upload_mesh(&rm, &o.name));
            let tex = match (&o.texture, o.procedural_texture_seed) {
                (Some(p), _) => Some(TextureSource::File(p)),
                (None, Some(seed)) => Some(TextureSource::Procedural(seed)),
                (None, None) => None,
            };
            let material = match tex {
                Some(t) => self.textured_material(o, t, &mut textures, &mut materials)?,
                None => plain(&mut materials, o.mesh.diffuse),
            };
            drawables.push(Drawable {
                mesh: meshes.len() - 1,
                material,
                attach: Attach::Object(i),
            });
        }
        // Robot visuals.
        let model = &scene.robot.model;
        let urdf_dir = model.path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let named: BTreeMap<&str, [f32; 3]> = model
            .urdf
            .materials
            .iter()
            .filter_map(|m| {
                m.color
                    .as_ref()
                    .map(|c| (m.name.as_str(), rgba3(&c.rgba.0)))
            })
            .collect();
        for link in &model.urdf.links {
            for (k, vis) in link.visual.iter().enumerate() {
                let label = format!("{}#{k}", link.name);
                let mesh = visual_mesh(model, &urdf_dir, &link.name, &vis.geometry)?;
                meshes.push(self.upload_mesh(&mesh, &label));
                let colour = vis
                    .material
                    .as_ref()
                    .and_then(|m| {
                        m.color
                            .as_ref()
                            .map(|c| rgba3(&c.rgba.0))
                            .or_else(|| named.get(m.name.as_str()).copied())
                    })
                    .unwrap_or([0.6, 0.6, 0.62]);
                let m = plain(&mut materials, colour);
                let o = &vis.origin;
                drawables.push(Drawable {
                    mesh: meshes.len() - 1,
                    material: m,
                    attach: Attach::Link(
                        link.name.clone(),
                        crate::math::iso_from_xyz_rpy(o.xyz.0, o.rpy.0),
                    ),
                });
            }
        }
        let effects = SensorEffects {
            noise_std: settings.noise_std,
            exposure_gain: settings.exposure_gain,
            seed: scene.seed ^ 0xC0FF_EE00,
        };
        Ok(WorldAssets {
            meshes,
            materials,
            drawables,
            camera_link: model.names.camera_link.clone(),
            settings,
            effects,
        })
    }

    /// A textured material of object `o` (a texture file, uploaded once
    /// per file, or a procedural texture), appended to `materials`:
    /// UV-mapped where the mesh has UVs, else projected (triplanar).
    fn textured_material(
        &mut self,
        o: &crate::scene::ObjectDesc,
        source: TextureSource,
        textures: &mut BTreeMap<PathBuf, usize>,
        materials: &mut Vec<Material>,
    ) -> Result<usize, RenderError> {
        let has_uv = o.mesh.uvs.len() == o.mesh.positions.len() && !o.mesh.uvs.is_empty();
        let (tex, file) = match source {
            TextureSource::File(path) => {
                let tex = match textures.get(path) {
                    Some(&k) => materials[k].bind_group.clone(),
                    None => {
                        let img = load_texture(path)?;
                        self.texture(&img, &path.display().to_string())
                    }
                };
                (tex, Some(path))
            }
            TextureSource::Procedural(seed) => {
                let img = crate::scene::texture::procedural_texture(seed, 512);
                let img = image::DynamicImage::ImageRgb8(img).to_rgba8();
                (self.texture(&img, &format!("{} procedural", o.name)), None)
            }
        };
        let (lo, hi) = o.mesh.bounds();
        materials.push(Material {
            bind_group: tex,
            colour: [1.0; 3],
            colour2: [1.0; 3],
            mode: if has_uv {
                TexMode::Uv
            } else {
                TexMode::Triplanar
            },
            repeat_per_m: (1.0 / (hi - lo).max().max(1e-3)) as f32,
        });
        let m = materials.len() - 1;
        if let Some(path) = file {
            textures.insert(path.clone(), m);
        }
        Ok(m)
    }

    fn ensure_targets(&mut self, width: u32, height: u32) {
        if self
            .targets
            .as_ref()
            .is_some_and(|t| t.width == width && t.height == height)
        {
            return;
        }
        let device = &self.gpu.device;
        let depth_direct = self
            .gpu
            .adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::DEPTH_TEXTURE_AND_BUFFER_COPIES);
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let colour = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("colour"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: COLOUR_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let depth = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("depth"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | if depth_direct {
                    wgpu::TextureUsages::COPY_SRC
                } else {
                    wgpu::TextureUsages::empty()
                },
            view_formats: &[],
        });
        let n = width as u64 * height as u64;
        let depth_linear = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("linear depth"),
            size: n * 4,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let padded_row = (width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let depth_read = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("depth readback"),
            size: if depth_direct {
                padded_row as u64 * height as u64
            } else {
                n * 4
            },
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let colour_read = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("colour readback"),
            size: padded_row as u64 * height as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("depth params"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let depth_view = depth.create_view(&wgpu::TextureViewDescriptor {
            aspect: wgpu::TextureAspect::DepthOnly,
            ..Default::default()
        });
        let depth_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("depth copy"),
            layout: &self.depth_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&depth_view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: depth_linear.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: params.as_entire_binding(),
                },
            ],
        });
        self.targets = Some(Targets {
            width,
            height,
            colour,
            depth,
            depth_linear,
            colour_read,
            depth_read,
            depth_bind,
            params,
            padded_row,
            depth_direct,
        });
    }

    /// Renders one view of the world at the given poses, with an optional
    /// overlay, and reads back colour and depth.
    pub fn render(
        &mut self,
        world: &WorldAssets,
        poses: &BodyPoses,
        view: &ViewCamera,
        overlay: Option<&Overlay>,
    ) -> Result<RenderedFrame, RenderError> {
        let k = &view.intrinsics;
        k.validate()
            .map_err(|e| RenderError::Config(format!("camera intrinsics: {e}")))?;
        let max = self.gpu.device.limits().max_texture_dimension_2d;
        if k.width > max || k.height > max {
            return Err(RenderError::Config(format!(
                "image {}x{} exceeds the adapter's {max} px limit",
                k.width, k.height
            )));
        }
        if !(view.near_m > 0.0 && view.near_m.is_finite()) {
            return Err(RenderError::Config(format!(
                "near clipping distance must be positive, got {}",
                view.near_m
            )));
        }
        let g = self.gpu.clone();
        let (rgb, depth) = gpu_scope(&g, || self.draw_and_read(world, poses, view, overlay))??;
        let gray = to_gray(&rgb);
        Ok(RenderedFrame {
            image: CameraImage {
                rgb,
                gray,
                intrinsics: *k,
            },
            truth: FrameTruth {
                depth_m: depth,
                world_from_cam: view.world_from_cam,
            },
        })
    }

    /// Renders the wrist camera at the given poses with the scene's sensor
    /// effects (noise seeded by the scene seed and `frame_index`).
    pub fn wrist_frame(
        &mut self,
        world: &WorldAssets,
        poses: &BodyPoses,
        frame_index: u64,
    ) -> Result<RenderedFrame, RenderError> {
        let cam = world.wrist_camera(poses)?;
        let mut f = self.render(world, poses, &cam, None)?;
        if !world.effects.is_off() {
            world.effects.apply(&mut f.image.rgb, frame_index);
            f.image.gray = to_gray(&f.image.rgb);
        }
        Ok(f)
    }

    fn draw_and_read(
        &mut self,
        world: &WorldAssets,
        poses: &BodyPoses,
        view: &ViewCamera,
        overlay: Option<&Overlay>,
    ) -> Result<(image::RgbImage, Vec<f32>), RenderError> {
        let (width, height) = (view.intrinsics.width, view.intrinsics.height);
        self.ensure_targets(width, height);
        let n_draw = world.drawables.len() as u64;
        if n_draw > self.draw_capacity {
            let cap = n_draw.next_power_of_two();
            let (b, bg) = Self::draw_buffer(&self.gpu.device, &self.draw_layout, cap);
            self.draw_buf = b;
            self.draw_bind = bg;
            self.draw_capacity = cap;
        }
        let Some(t) = self.targets.as_ref() else {
            return Err(RenderError::Gpu("render targets missing".into()));
        };
        let queue = &self.gpu.queue;
        let device = &self.gpu.device;
        let visible = self.write_uniforms(world, poses, view);
        let overlay_verts = overlay.map(|o| o.triangles(view)).unwrap_or_default();
        let overlay_buf = (!overlay_verts.is_empty()).then(|| {
            let bytes: &[u8] = bytemuck::cast_slice(&overlay_verts);
            let b = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("overlay"),
                size: bytes.len() as u64,
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            queue.write_buffer(&b, 0, bytes);
            b
        });
        queue.write_buffer(
            &t.params,
            0,
            bytemuck::cast_slice(&[width as f32, height as f32, view.near_m as f32, 0.0]),
        );
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("frame"),
        });
        self.encode_scene(
            &mut enc,
            t,
            world,
            &visible,
            overlay_buf
                .as_ref()
                .map(|b| (b, overlay_verts.len() as u32)),
        );
        self.encode_readback(&mut enc, t, width, height);
        queue.submit([enc.finish()]);
        self.wait_readback(t)?;
        read_frame(t, width, height, view.near_m)
    }

    /// Writes the view uniform and every drawable's uniform (pose,
    /// material); returns the drawables with a pose (the others are not
    /// drawn).
    fn write_uniforms(
        &self,
        world: &WorldAssets,
        poses: &BodyPoses,
        view: &ViewCamera,
    ) -> Vec<usize> {
        let queue = &self.gpu.queue;
        let s = &world.settings;
        let n_draw = world.drawables.len() as u64;
        let eye = view.world_from_cam.translation.vector;
        let v = ViewUniform {
            clip_from_world: mat4(&view.clip_from_world()),
            light_dir: [
                s.light_direction.x as f32,
                s.light_direction.y as f32,
                s.light_direction.z as f32,
                0.0,
            ],
            light_rgb: [s.light_colour[0], s.light_colour[1], s.light_colour[2], 0.0],
            ambient_rgb: [s.ambient[0], s.ambient[1], s.ambient[2], 0.0],
            eye: [eye.x as f32, eye.y as f32, eye.z as f32, 1.0],
        };
        queue.write_buffer(&self.view_buf, 0, bytemuck::bytes_of(&v));
        let mut draws = vec![0u8; (n_draw * DRAW_STRIDE) as usize];
        let mut visible = Vec::with_capacity(world.drawables.len());
        for (i, d) in world.drawables.iter().enumerate() {
            let pose = match &d.attach {
                Attach::Fixed(p) => Some(*p),
                Attach::Object(k) => poses.objects.get(*k).copied(),
                Attach::Link(name, link_from_visual) => {
                    poses.links.get(name).map(|w| w * link_from_visual)
                }
            };
            let Some(pose) = pose else { continue };
            let m = &world.materials[d.material];
            let u = DrawUniform {
                world_from_model: mat4(&pose.to_homogeneous()),
                colour: [m.colour[0], m.colour[1], m.colour[2], 1.0],
                colour2: [m.colour2[0], m.colour2[1], m.colour2[2], 1.0],
                params: [0.0, 0.0, m.repeat_per_m, 0.0],
            };
            let off = i * DRAW_STRIDE as usize;
            draws[off..off + std::mem::size_of::<DrawUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&u));
            visible.push(i);
        }
        if !draws.is_empty() {
            queue.write_buffer(&self.draw_buf, 0, &draws);
        }
        visible
    }

    /// Encodes the scene pass (meshes, then the overlay's triangles).
    fn encode_scene(
        &self,
        enc: &mut wgpu::CommandEncoder,
        t: &Targets,
        world: &WorldAssets,
        visible: &[usize],
        overlay: Option<(&wgpu::Buffer, u32)>,
    ) {
        let s = &world.settings;
        let colour_view = t
            .colour
            .create_view(&wgpu::TextureViewDescriptor::default());
        let depth_view = t.depth.create_view(&wgpu::TextureViewDescriptor::default());
        {
            let bg = s.background;
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("scene"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &colour_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: bg[0] as f64,
                            g: bg[1] as f64,
                            b: bg[2] as f64,
                            a: 1.0,
                        }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(0.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.view_bind, &[]);
            let mut bound = None;
            // Last loaded first: the robot's links and the objects, near
            // the wrist camera, before the furniture and the floor, so the
            // depth test rejects the hidden floor and table before they
            // are shaded. The image is the same (the depth test decides);
            // measured on the texture-less bottle's episode, the software
            // rasteriser's time per wrist frame fell from 22.9 to 15.1 ms.
            for &i in visible.iter().rev() {
                let d = &world.drawables[i];
                let mesh = &world.meshes[d.mesh];
                if mesh.vertices == 0 {
                    continue;
                }
                let material = &world.materials[d.material];
                if bound != Some(material.mode) {
                    pass.set_pipeline(&self.mesh_pipelines[material.mode as usize]);
                    bound = Some(material.mode);
                }
                pass.set_bind_group(1, &self.draw_bind, &[(i as u64 * DRAW_STRIDE) as u32]);
                pass.set_bind_group(2, &material.bind_group, &[]);
                pass.set_vertex_buffer(0, mesh.buffer.slice(..));
                pass.draw(0..mesh.vertices, 0..1);
            }
            if let Some((b, n)) = overlay {
                pass.set_pipeline(&self.overlay_pipeline);
                pass.set_bind_group(0, &self.view_bind, &[]);
                pass.set_vertex_buffer(0, b.slice(..));
                pass.draw(0..n, 0..1);
            }
        }
    }

    /// Encodes the depth copy (a compute pass where depth cannot be copied
    /// directly) and the copies of colour and depth into the readback
    /// buffers.
    fn encode_readback(
        &self,
        enc: &mut wgpu::CommandEncoder,
        t: &Targets,
        width: u32,
        height: u32,
    ) {
        if !t.depth_direct {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("depth copy"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.depth_pipeline);
            pass.set_bind_group(0, &t.depth_bind, &[]);
            pass.dispatch_workgroups(width.div_ceil(8), height.div_ceil(8), 1);
        }
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &t.colour,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &t.colour_read,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(t.padded_row),
                    rows_per_image: Some(height),
                },
            },
            wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
        );
        if t.depth_direct {
            enc.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: &t.depth,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::DepthOnly,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &t.depth_read,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(t.padded_row),
                        rows_per_image: Some(height),
                    },
                },
                wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
            );
        } else {
            enc.copy_buffer_to_buffer(&t.depth_linear, 0, &t.depth_read, 0, None);
        }
    }

    /// Maps both readback buffers and waits until both are mapped.
    fn wait_readback(&self, t: &Targets) -> Result<(), RenderError> {
        let device = &self.gpu.device;
        let ok = Arc::new(std::sync::Mutex::new((None, None)));
        {
            let a = ok.clone();
            t.colour_read
                .slice(..)
                .map_async(wgpu::MapMode::Read, move |r| {
                    if let Ok(mut g) = a.lock() {
                        g.0 = Some(r.is_ok());
                    }
                });
            let b = ok.clone();
            t.depth_read
                .slice(..)
                .map_async(wgpu::MapMode::Read, move |r| {
                    if let Ok(mut g) = b.lock() {
                        g.1 = Some(r.is_ok());
                    }
                });
        }
        // The device may be shared by renderers on several threads (tests,
        // suites): another thread's poll can pick up this frame's map
        // callbacks and run them just after our poll returns. Poll again
        // until both callbacks have run (or a generous deadline passes).
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        let status = loop {
            device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| RenderError::Gpu(format!("waiting for the frame: {e}")))?;
            let status = ok.lock().map(|g| *g).unwrap_or((None, None));
            if (status.0.is_some() && status.1.is_some()) || std::time::Instant::now() > deadline {
                break status;
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        };
        if status != (Some(true), Some(true)) {
            return Err(RenderError::Gpu(format!(
                "readback mapping failed: {status:?}"
            )));
        }
        Ok(())
    }
}

fn rgba3(c: &[f64; 4]) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

/// Reads the mapped colour (8-bit sRGB, padding dropped) and depth
/// (linear camera-frame z, metres; infinite where nothing was drawn) of a
/// `width` x `height` frame out of `t`'s readback buffers and unmaps them.
fn read_frame(
    t: &Targets,
    width: u32,
    height: u32,
    near_m: f64,
) -> Result<(image::RgbImage, Vec<f32>), RenderError> {
    let rgb = {
        let data = t
            .colour_read
            .slice(..)
            .get_mapped_range()
            .map_err(|e| RenderError::Gpu(format!("colour readback: {e}")))?;
        let mut rgb = image::RgbImage::new(width, height);
        let row = t.padded_row as usize;
        for (y, out) in rgb.chunks_exact_mut(width as usize * 3).enumerate() {
            let src = &data[y * row..y * row + width as usize * 4];
            for (o, s) in out.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                o.copy_from_slice(&s[..3]);
            }
        }
        rgb
    };
    t.colour_read.unmap();
    let depth = {
        let data = t
            .depth_read
            .slice(..)
            .get_mapped_range()
            .map_err(|e| RenderError::Gpu(format!("depth readback: {e}")))?;
        let d: &[f32] = bytemuck::cast_slice(&data);
        if t.depth_direct {
            // Raw buffer values are near / z (reversed, infinite far).
            let near = near_m;
            let row = t.padded_row as usize / 4;
            let mut out = Vec::with_capacity((width * height) as usize);
            for y in 0..height as usize {
                out.extend(d[y * row..y * row + width as usize].iter().map(|&v| {
                    if v > 0.0 {
                        (near / v as f64) as f32
                    } else {
                        f32::INFINITY
                    }
                }));
            }
            out
        } else {
            d.iter()
                .map(|&z| if z > 0.0 { z } else { f32::INFINITY })
                .collect::<Vec<f32>>()
        }
    };
    t.depth_read.unmap();
    Ok((rgb, depth))
}

fn resolve_mesh(dir: &Path, filename: &str) -> PathBuf {
    let f = filename
        .strip_prefix("file://")
        .unwrap_or(filename)
        .trim_start_matches("package://");
    let p = Path::new(f);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        dir.join(p)
    }
}

/// Where an object's texture comes from.
#[derive(Clone, Copy)]
enum TextureSource<'a> {
    /// A PNG or JPEG file.
    File(&'a PathBuf),
    /// The procedural texture of this seed.
    Procedural(u64),
}

/// Loads a PNG/JPEG texture as RGBA8 (sRGB).
fn load_texture(path: &Path) -> Result<RgbaImage, RenderError> {
    image::open(path)
        .map(|i| i.to_rgba8())
        .map_err(|e| RenderError::Asset {
            path: path.display().to_string(),
            reason: format!("cannot read texture: {e}"),
        })
}

/// Halves an sRGB image, averaging 2 x 2 blocks in linear light. Sizes
/// round down, as a mip level's do (an odd size's last row or column only
/// feeds the level above); a side of 1 stays 1, its pixel repeated.
fn downsample_linear(img: &RgbaImage) -> RgbaImage {
    let (w, h) = img.dimensions();
    let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
    let lut: Vec<f32> = (0..=255u8).map(srgb8_to_linear).collect();
    RgbaImage::from_fn(nw, nh, |x, y| {
        let mut acc = [0f32; 4];
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let p = img
                .get_pixel((2 * x + dx).min(w - 1), (2 * y + dy).min(h - 1))
                .0;
            for c in 0..3 {
                acc[c] += lut[p[c] as usize];
            }
            acc[3] += p[3] as f32;
        }
        image::Rgba([
            linear_to_srgb8(acc[0] / 4.0),
            linear_to_srgb8(acc[1] / 4.0),
            linear_to_srgb8(acc[2] / 4.0),
            (acc[3] / 4.0).round() as u8,
        ])
    })
}

/// The render mesh of one URDF visual of link `link` (boxes, cylinders,
/// capsules and spheres built here; mesh files read from `urdf_dir`).
fn visual_mesh(
    model: &crate::robot::RobotModel,
    urdf_dir: &Path,
    link: &str,
    shape: &urdf_rs::Geometry,
) -> Result<RenderMesh, RenderError> {
    Ok(match shape {
        urdf_rs::Geometry::Box { size } => geometry::cuboid(size.0),
        urdf_rs::Geometry::Cylinder { radius, length } => geometry::cylinder(*radius, *length, 24),
        urdf_rs::Geometry::Capsule { radius, length } => geometry::capsule(*radius, *length, 24),
        urdf_rs::Geometry::Sphere { radius } => geometry::sphere(*radius, 24),
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let p = resolve_mesh(urdf_dir, filename);
            let tm = crate::mesh::TriMesh::load_obj(&p).map_err(|e| RenderError::Asset {
                path: model.path.display().to_string(),
                reason: format!("link '{}' visual mesh {}: {e}", link, p.display()),
            })?;
            let s = scale.as_ref().map(|s| s.0).unwrap_or([1.0; 3]);
            RenderMesh::from_trimesh(&tm.scaled(s))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mip_averaging_is_in_linear_light() {
        // A black/white checker's half-size mip is 50% linear grey = sRGB 188.
        let img = RgbaImage::from_fn(4, 4, |x, y| {
            let v = if (x + y) % 2 == 0 { 255 } else { 0 };
            image::Rgba([v, v, v, 255])
        });
        let m = downsample_linear(&img);
        assert_eq!(m.dimensions(), (2, 2));
        assert_eq!(m.get_pixel(0, 0).0[0], 188);
    }

    #[test]
    fn mip_chain_sizes_are_wgpus_for_any_texture_size() {
        // wgpu sizes level k as max(1, size >> k); write_texture refuses
        // any other size (a 1200 x 542 texture once failed with 136 rows
        // copied into a 135-row level).
        for (w, h) in [(1200u32, 542u32), (420, 420), (7, 1), (1, 5), (513, 257)] {
            let mut level = RgbaImage::new(w, h);
            let levels = 32 - w.max(h).leading_zeros();
            for k in 0..levels {
                assert_eq!(
                    level.dimensions(),
                    ((w >> k).max(1), (h >> k).max(1)),
                    "{w}x{h} level {k}"
                );
                level = downsample_linear(&level);
            }
            assert_eq!(level.dimensions(), (1, 1));
        }
    }
}
