// Report overlays: points, line segments, quads and voxel boxes with
// per-vertex colour (linear RGB + alpha). Boxes are lit by their face
// normal; points, segments and quads are drawn flat (normal = 0).

// `View` and its binding come from view.wgsl, prepended at load time.


struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) colour: vec4<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    var o: VsOut;
    o.clip = view.clip_from_world * vec4<f32>(v.position, 1.0);
    o.normal = v.normal;
    o.colour = v.colour;
    return o;
}

@fragment
fn fs_main(i: VsOut) -> @location(0) vec4<f32> {
    let len = length(i.normal);
    if (len < 0.5) {
        return i.colour;
    }
    let n = i.normal / len;
    let lambert = abs(dot(n, view.light_dir.xyz));
    let k = view.ambient_rgb.rgb + view.light_rgb.rgb * lambert;
    return vec4<f32>(i.colour.rgb * min(k, vec3<f32>(1.0)), i.colour.a);
}
