// The per-view uniform shared by mesh.wgsl and overlay.wgsl (prepended to
// each when the renderer loads them).

struct View {
    // clip_from_world with reversed, infinite-far depth: ndc z = near / z_cam.
    clip_from_world: mat4x4<f32>,
    // xyz: unit vector towards the light, world frame.
    light_dir: vec4<f32>,
    // rgb: light colour times intensity (linear).
    light_rgb: vec4<f32>,
    // rgb: ambient light (linear).
    ambient_rgb: vec4<f32>,
    // xyz: camera centre, world frame.
    eye: vec4<f32>,
};

@group(0) @binding(0) var<uniform> view: View;

