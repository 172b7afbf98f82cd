// Linear depth (metres along the camera's view axis) of a mesh: one
// instance of the pipeline per view, selected by a dynamic uniform offset.
struct View {
    view_proj: mat4x4<f32>,
    view: mat4x4<f32>,
};
@group(0) @binding(0) var<uniform> u: View;

struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) depth: f32,
};

@vertex
fn vs(@location(0) p: vec3<f32>) -> VertexOut {
    var out: VertexOut;
    let v = u.view * vec4<f32>(p, 1.0);
    out.position = u.view_proj * vec4<f32>(p, 1.0);
    out.depth = -v.z;
    return out;
}

@fragment
fn fs(in: VertexOut) -> @location(0) vec4<f32> {
    return vec4<f32>(in.depth, 0.0, 0.0, 0.0);
}
