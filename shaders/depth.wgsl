// Depth buffer to linear depth (camera-frame z, metres). The depth buffer
// holds near / z (reversed, infinite far plane); 0 means nothing was drawn,
// written out as 0 and turned into +inf on the CPU. A compute pass because
// GL cannot copy depth textures to buffers.

struct Params {
    // x: width, y: height, z: near (m), w: unused.
    size_near: vec4<f32>,
};

@group(0) @binding(0) var depth_tex: texture_2d<f32>;
@group(0) @binding(1) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(2) var<uniform> params: Params;

@compute @workgroup_size(8, 8, 1)
fn cs_main(@builtin(global_invocation_id) id: vec3<u32>) {
    let w = u32(params.size_near.x);
    let h = u32(params.size_near.y);
    if (id.x >= w || id.y >= h) {
        return;
    }
    let d = textureLoad(depth_tex, vec2<i32>(i32(id.x), i32(id.y)), 0).r;
    var z = 0.0;
    if (d > 0.0) {
        z = params.size_near.z / d;
    }
    out_depth[id.y * w + id.x] = z;
}
