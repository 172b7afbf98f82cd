// Vision images: flat-shaded mesh, ambient plus 4 point lights (object
// frame), the object's colour; background black.
struct Scene {
    view_proj: mat4x4<f32>,
    color: vec4<f32>,          // rgb, ambient in w
    lights: array<vec4<f32>, 4>, // xyz position, w intensity
};
@group(0) @binding(0) var<uniform> u: Scene;

struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
};

@vertex
fn vs(@location(0) p: vec3<f32>, @location(1) n: vec3<f32>) -> VertexOut {
    var out: VertexOut;
    out.position = u.view_proj * vec4<f32>(p, 1.0);
    out.world = p;
    out.normal = n;
    return out;
}

@fragment
fn fs(in: VertexOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    var n = normalize(in.normal);
    if (!front) { n = -n; }
    // ambient + (1 − ambient) × intensity-weighted mean Lambert term,
    // as VisionSetup::shade.
    var lambert = 0.0;
    var total = 0.0;
    for (var i = 0u; i < 4u; i = i + 1u) {
        let l = normalize(u.lights[i].xyz - in.world);
        lambert = lambert + u.lights[i].w * max(dot(n, l), 0.0);
        total = total + u.lights[i].w;
    }
    let shade = u.color.w + (1.0 - u.color.w) * lambert / max(total, 1e-6);
    return vec4<f32>(clamp(u.color.rgb * shade, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
}
