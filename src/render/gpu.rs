//! The GPU (or software rasteriser) the renderer runs on: backend choice,
//! adapter, device and queue.
//!
//! # Choosing a backend
//!
//! `GRASPBED_BACKEND` picks the backend: `vulkan` (lavapipe when there is no
//! GPU), `gl` (EGL surfaceless, llvmpipe when there is no GPU) or `auto`
//! (default: Vulkan first, GL as fallback). When it is unset, wgpu's own
//! `WGPU_BACKEND` is honoured too. A real GPU is preferred over a software
//! adapter whenever both exist.

use std::sync::{Arc, OnceLock};

use super::RenderError;

/// Which graphics API to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// Vulkan, then GL.
    Auto,
    /// Vulkan only (a GPU's driver or Mesa lavapipe).
    Vulkan,
    /// OpenGL (ES) through EGL only (a GPU's driver or Mesa llvmpipe).
    Gl,
}

impl BackendChoice {
    /// Reads `GRASPBED_BACKEND` (then `WGPU_BACKEND`); unset means `Auto`.
    pub fn from_env() -> Result<BackendChoice, RenderError> {
        let (var, val) = match std::env::var("GRASPBED_BACKEND") {
            Ok(v) => ("GRASPBED_BACKEND", v),
            Err(_) => match std::env::var("WGPU_BACKEND") {
                Ok(v) => ("WGPU_BACKEND", v),
                Err(_) => return Ok(BackendChoice::Auto),
            },
        };
        Self::parse(var, &val)
    }

    /// Parses a backend name (`vulkan`, `gl`, `auto`; case-insensitive) read
    /// from the environment variable `var`.
    pub fn parse(var: &str, val: &str) -> Result<BackendChoice, RenderError> {
        match val.trim().to_ascii_lowercase().as_str() {
            "" | "auto" => Ok(BackendChoice::Auto),
            "vulkan" | "vk" => Ok(BackendChoice::Vulkan),
            "gl" | "gles" | "opengl" => Ok(BackendChoice::Gl),
            other => Err(RenderError::Config(format!(
                "{var}='{other}' is not a backend; use vulkan, gl or auto"
            ))),
        }
    }

    fn backends(self) -> wgpu::Backends {
        match self {
            BackendChoice::Auto => wgpu::Backends::VULKAN | wgpu::Backends::GL,
            BackendChoice::Vulkan => wgpu::Backends::VULKAN,
            BackendChoice::Gl => wgpu::Backends::GL,
        }
    }
}

/// What the renderer runs on, for reports and closing notes.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdapterSummary {
    /// Adapter name (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)").
    pub name: String,
    /// Backend ("Vulkan" or "Gl").
    pub backend: String,
    /// Device type ("Cpu" for software rasterisers).
    pub device_type: String,
    /// Driver name and version.
    pub driver: String,
}

/// An adapter with its device and queue. Cheap to share (`Arc`).
pub struct Gpu {
    /// The adapter.
    pub adapter: wgpu::Adapter,
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Adapter description.
    pub summary: AdapterSummary,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu")
            .field("summary", &self.summary)
            .finish()
    }
}

const INSTALL_HINT: &str = "install Mesa's software Vulkan driver \
(Debian/Ubuntu: `apt-get install mesa-vulkan-drivers libvulkan1`) or the EGL/GL \
driver (`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`), or run on a machine with a GPU";

impl Gpu {
    /// Opens a new device on the backend chosen by the environment.
    pub fn new() -> Result<Gpu, RenderError> {
        Self::with_backend(BackendChoice::from_env()?)
    }

    /// Opens a new device on the given backend. Prefers hardware adapters;
    /// within a kind, Vulkan before GL.
    pub fn with_backend(choice: BackendChoice) -> Result<Gpu, RenderError> {
        // Vulkan first; GL (EGL) is only probed when Vulkan has nothing,
        // which also keeps EGL's start-up warnings out of the log.
        let mut adapters = Vec::new();
        for b in [wgpu::Backends::VULKAN, wgpu::Backends::GL] {
            if choice.backends().contains(b) && adapters.is_empty() {
                let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
                desc.backends = b;
                desc.flags = wgpu::InstanceFlags::empty();
                let instance = wgpu::Instance::new(desc);
                adapters = pollster::block_on(instance.enumerate_adapters(b));
            }
        }
        let rank = |a: &wgpu::Adapter| {
            let i = a.get_info();
            let kind = match i.device_type {
                wgpu::DeviceType::DiscreteGpu => 0,
                wgpu::DeviceType::IntegratedGpu => 1,
                wgpu::DeviceType::VirtualGpu => 2,
                wgpu::DeviceType::Cpu => 3,
                wgpu::DeviceType::Other => 4,
            };
            let backend = match i.backend {
                wgpu::Backend::Vulkan => 0,
                _ => 1,
            };
            (kind, backend)
        };
        let mut adapters: Vec<wgpu::Adapter> = adapters
            .into_iter()
            .filter(|a| {
                let d = a.get_downlevel_capabilities();
                d.flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
            })
            .collect();
        adapters.sort_by_key(rank);
        let Some(adapter) = adapters.into_iter().next() else {
            return Err(RenderError::NoAdapter(format!(
                "no graphics adapter found for backend {choice:?} (GRASPBED_BACKEND); {INSTALL_HINT}"
            )));
        };
        let info = adapter.get_info();
        let limits = wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("graspbed"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| {
            RenderError::NoAdapter(format!(
                "adapter '{}' ({:?}) refused a device: {e}; {INSTALL_HINT}",
                info.name, info.backend
            ))
        })?;
        Ok(Gpu {
            summary: AdapterSummary {
                name: info.name.clone(),
                backend: format!("{:?}", info.backend),
                device_type: format!("{:?}", info.device_type),
                driver: format!("{} {}", info.driver, info.driver_info)
                    .trim()
                    .to_string(),
            },
            adapter,
            device,
            queue,
        })
    }

    /// One device shared by the whole process (opened on first use). The
    /// error, if any, is remembered and returned to every caller.
    pub fn shared() -> Result<Arc<Gpu>, RenderError> {
        static SHARED: OnceLock<Result<Arc<Gpu>, String>> = OnceLock::new();
        SHARED
            .get_or_init(|| Gpu::new().map(Arc::new).map_err(|e| e.to_string()))
            .clone()
            .map_err(RenderError::NoAdapter)
    }
}
