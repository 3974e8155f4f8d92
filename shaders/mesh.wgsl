// Lit, optionally textured meshes (robot links, objects, furniture, floor).
// Lambert + ambient with one directional light; colours are linear and the
// render target is sRGB, so the hardware encodes them.

// `View` and its binding come from view.wgsl, prepended at load time.

struct Draw {
    // world_from_model (rigid: rotation + translation).
    world_from_model: mat4x4<f32>,
    // rgb: albedo (linear), multiplied by the texture when there is one.
    colour: vec4<f32>,
    // rgb: second albedo of the procedural checker (mode 2).
    colour2: vec4<f32>,
    // x: unused (the texture mapping is the pipeline's TEX_MODE).
    // y: 1 = unlit (emit the albedo as is).
    // z: texture repeats per metre (mode 3) or checker squares per metre
    //    (mode 2).
    params: vec4<f32>,
};

// The texture mapping, one pipeline per value: 0 untextured, 1 UV-mapped
// texture, 2 procedural checker on world x-y (the floor; box-filtered, so it
// does not alias), 3 tri-planar model-space texture mapping. A pipeline
// constant, so a software rasteriser compiles only the mapping in use.
override TEX_MODE: f32 = 0.0;

@group(1) @binding(0) var<uniform> draw: Draw;
@group(2) @binding(0) var tex: texture_2d<f32>;
@group(2) @binding(1) var samp: sampler;

struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal_world: vec3<f32>,
    @location(1) uv: vec2<f32>,
    @location(2) pos_world: vec3<f32>,
    @location(3) pos_model: vec3<f32>,
    @location(4) normal_model: vec3<f32>,
};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    var o: VsOut;
    let world = draw.world_from_model * vec4<f32>(v.position, 1.0);
    o.clip = view.clip_from_world * world;
    let r = mat3x3<f32>(draw.world_from_model[0].xyz, draw.world_from_model[1].xyz, draw.world_from_model[2].xyz);
    o.normal_world = r * v.normal;
    o.uv = v.uv;
    o.pos_world = world.xyz;
    o.pos_model = v.position;
    o.normal_model = v.normal;
    return o;
}

@fragment
fn fs_main(i: VsOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    let mode = TEX_MODE;
    let rep = draw.params.z;
    // `mode` is constant per pipeline, so each branch samples in uniform
    // control flow and only the mapping in use is compiled.
    var t = vec3<f32>(1.0, 1.0, 1.0);
    var albedo = draw.colour.rgb;
    if (mode > 0.5 && mode < 1.5) {
        // OBJ texture coordinates have v up; texture rows go down.
        t = textureSample(tex, samp, vec2<f32>(i.uv.x, 1.0 - i.uv.y)).rgb;
    } else if (mode > 1.5 && mode < 2.5) {
        // Box-filtered checker (integral of the square wave over the pixel
        // footprint): 0.5 on average where squares are far below a pixel.
        let p = i.pos_world.xy * rep;
        let w = max(fwidth(p), vec2<f32>(1e-6, 1e-6));
        let i2 = 2.0 * (abs(fract((p - 0.5 * w) * 0.5) - 0.5) - abs(fract((p + 0.5 * w) * 0.5) - 0.5)) / w;
        let k = 0.5 - 0.5 * i2.x * i2.y;
        albedo = mix(draw.colour.rgb, draw.colour2.rgb, k);
    } else if (mode > 2.5) {
        let w = abs(normalize(i.normal_model));
        let wsum = w.x + w.y + w.z + 1e-6;
        let s_x = textureSample(tex, samp, i.pos_model.yz * rep).rgb;
        let s_y = textureSample(tex, samp, i.pos_model.xz * rep).rgb;
        let s_z = textureSample(tex, samp, i.pos_model.xy * rep).rgb;
        t = (s_x * w.x + s_y * w.y + s_z * w.z) / wsum;
    }
    albedo = albedo * t;
    if (draw.params.y > 0.5) {
        return vec4<f32>(albedo, 1.0);
    }
    var n = normalize(i.normal_world);
    if (!front) {
        n = -n;
    }
    let lambert = max(dot(n, view.light_dir.xyz), 0.0);
    let rgb = albedo * (view.ambient_rgb.rgb + view.light_rgb.rgb * lambert);
    return vec4<f32>(rgb, 1.0);
}
