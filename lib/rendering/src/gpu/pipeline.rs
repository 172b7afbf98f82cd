//! The render pipelines, passes and textures the GPU renderer's depth and
//! vision passes share, and the frustum boxes that cull a mesh per view.

use crate::camera::Camera;
use nalgebra::Isometry3;

/// An axis-aligned box (object frame, metres).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Aabb {
    pub(crate) min: [f32; 3],
    pub(crate) max: [f32; 3],
}

impl Aabb {
    pub(crate) fn of_points(points: &[[f32; 3]]) -> Self {
        let mut b = Aabb {
            min: [f32::INFINITY; 3],
            max: [f32::NEG_INFINITY; 3],
        };
        for p in points {
            for (k, &v) in p.iter().enumerate() {
                b.min[k] = b.min[k].min(v);
                b.max[k] = b.max[k].max(v);
            }
        }
        b
    }

    pub(crate) fn meets(&self, other: &Aabb) -> bool {
        (0..3).all(|k| self.min[k] <= other.max[k] && other.min[k] <= self.max[k])
    }
}

/// The bounding box (object frame) of a camera's frustum from its centre to
/// the far plane, slightly grown against rounding.
pub(crate) fn frustum_box(camera: &Camera, pose: &Isometry3<f32>) -> Aabb {
    let f = camera.far;
    let (ty, tx) = (
        camera.tan_half_fov(),
        camera.tan_half_fov() * camera.width as f32 / camera.height as f32,
    );
    let mut corners = vec![pose.translation.vector.into()];
    for (sx, sy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        let p = pose * nalgebra::Point3::new(sx * tx * f, sy * ty * f, -f);
        corners.push([p.x, p.y, p.z]);
    }
    let mut b = Aabb::of_points(&corners);
    let margin = 1e-4 + 1e-4 * f;
    for k in 0..3 {
        b.min[k] -= margin;
        b.max[k] += margin;
    }
    b
}

/// What differs between the depth and the vision pipelines.
pub(crate) struct MeshPipeline<'a> {
    pub(crate) label: &'static str,
    pub(crate) wgsl: &'static str,
    pub(crate) uniform_visibility: wgpu::ShaderStages,
    pub(crate) dynamic_offset: bool,
    pub(crate) uniform_bytes: u64,
    pub(crate) vertex_attributes: &'a [wgpu::VertexAttribute],
    pub(crate) target: wgpu::TextureFormat,
}

/// A triangle-list pipeline (no culling, depth test `Less` on Depth32Float)
/// with one uniform buffer at group 0, binding 0, float32 vertex
/// attributes packed in order, entry points `vs` and `fs`, and one colour target.
pub(crate) fn mesh_pipeline(
    device: &wgpu::Device,
    spec: MeshPipeline,
) -> (wgpu::RenderPipeline, wgpu::BindGroupLayout) {
    let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(spec.label),
        source: wgpu::ShaderSource::Wgsl(spec.wgsl.into()),
    });
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(spec.label),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: spec.uniform_visibility,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: spec.dynamic_offset,
                min_binding_size: wgpu::BufferSize::new(spec.uniform_bytes),
            },
            count: None,
        }],
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(spec.label),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(spec.label),
        layout: Some(&pipeline_layout),
        vertex: wgpu::VertexState {
            module: &shader,
            entry_point: Some("vs"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: spec.vertex_attributes.iter().map(|a| a.format.size()).sum(),
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: spec.vertex_attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: wgpu::TextureFormat::Depth32Float,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &shader,
            entry_point: Some("fs"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: spec.target,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    (pipeline, layout)
}

/// A colour + depth render pass clearing colour to `clear` and depth to 1.
pub(crate) fn begin_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    color: &wgpu::TextureView,
    depth: &wgpu::TextureView,
    clear: wgpu::Color,
) -> wgpu::RenderPass<'e> {
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("activetouch"),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: color,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(clear),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view: depth,
            depth_ops: Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Discard,
            }),
            stencil_ops: None,
        }),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

/// A buffer holding `contents` for `usage` (vertices, indices, uniforms).
pub(crate) fn buffer(
    device: &wgpu::Device,
    label: &str,
    contents: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents,
        usage,
    })
}

/// A render target of `size`: a colour texture in `color_format` (read
/// back after the pass) and its Depth32Float depth buffer.
pub(crate) fn render_targets(
    device: &wgpu::Device,
    size: wgpu::Extent3d,
    color_format: wgpu::TextureFormat,
) -> (wgpu::Texture, wgpu::Texture) {
    let usage = wgpu::TextureUsages::RENDER_ATTACHMENT;
    (
        texture(
            device,
            size,
            color_format,
            usage | wgpu::TextureUsages::COPY_SRC,
        ),
        texture(device, size, wgpu::TextureFormat::Depth32Float, usage),
    )
}

/// A 2-D texture of `size`.
pub(crate) fn texture(
    device: &wgpu::Device,
    size: wgpu::Extent3d,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some("activetouch"),
        size,
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}
