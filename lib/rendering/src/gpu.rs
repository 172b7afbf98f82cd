//! The wgpu depth renderer: headless (no window), Vulkan (lavapipe on CPU
//! machines). All views of one call are rendered into the layers of one
//! texture array in one submission and read back with one buffer mapping.

use std::fmt;

use activetouch_geometry::TriMesh;
use nalgebra::{Isometry3, Matrix4};
use wgpu::util::DeviceExt;

use crate::camera::{Camera, DepthImage};

/// Why no GPU renderer is available.
#[derive(Debug)]
pub struct NoAdapter(pub String);

impl fmt::Display for NoAdapter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "no wgpu adapter: {}", self.0)
    }
}

impl std::error::Error for NoAdapter {}

/// Bytes per uniform slot (wgpu's minimum dynamic-offset alignment).
const UNIFORM_STRIDE: u64 = 256;

/// A headless wgpu device with the depth pipeline.
pub struct GpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    vision_pipeline: wgpu::RenderPipeline,
    vision_layout: wgpu::BindGroupLayout,
    /// Adapter name and device type, for the log line.
    pub adapter: String,
}

/// Projection to wgpu clip space (depth 0..1) whose pixel centres match
/// [`Camera::pixel_direction`]: pixel `col`'s centre is at
/// x/(−z) = (col − c)/c · tan(fov/2)·aspect with c = (width − 1)/2.
fn projection(camera: &Camera) -> Matrix4<f32> {
    let t = camera.tan_half_fov();
    let (w, h) = (camera.width as f32, camera.height as f32);
    let aspect = w / h;
    let (n, f) = (camera.near, camera.far);
    let sx = (w - 1.0) / (w * t * aspect);
    let sy = (h - 1.0) / (h * t);
    Matrix4::new(
        sx,
        0.0,
        0.0,
        0.0, //
        0.0,
        sy,
        0.0,
        0.0, //
        0.0,
        0.0,
        f / (n - f),
        n * f / (n - f), //
        0.0,
        0.0,
        -1.0,
        0.0,
    )
}

impl GpuRenderer {
    /// Finds an adapter (any Vulkan device, the CPU's lavapipe included).
    pub fn new() -> Result<Self, NoAdapter> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("activetouch"),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| NoAdapter(e.to_string()))?;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("depth"),
            source: wgpu::ShaderSource::Wgsl(include_str!("depth.wgsl").into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(128),
                },
                count: None,
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("depth"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("depth"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 12,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3],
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
                    format: wgpu::TextureFormat::R32Float,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let (vision_pipeline, vision_layout) = vision_pipeline(&device);
        Ok(Self {
            device,
            queue,
            pipeline,
            layout,
            vision_pipeline,
            vision_layout,
            adapter: format!("{} ({:?}, {:?})", info.name, info.device_type, info.backend),
        })
    }

    /// Depth images of `mesh` (object frame) seen by `camera` from every pose
    /// (camera → object frame), in one submission.
    pub fn depths(
        &self,
        mesh: &TriMesh,
        camera: &Camera,
        poses: &[Isometry3<f32>],
    ) -> Vec<DepthImage> {
        if poses.is_empty() {
            return Vec::new();
        }
        let (w, h) = (camera.width as u32, camera.height as u32);
        let views = poses.len() as u32;
        let d = &self.device;
        let vertices: Vec<f32> = mesh.positions.iter().flatten().copied().collect();
        let indices: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
        let vertex_buffer = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("vertices"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let index_buffer = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("indices"),
            contents: bytemuck::cast_slice(&indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let proj = projection(camera);
        let mut uniforms = vec![0u8; (UNIFORM_STRIDE * views as u64) as usize];
        for (k, pose) in poses.iter().enumerate() {
            let view = pose.inverse().to_homogeneous();
            let view_proj = proj * view;
            let mut slot = Vec::with_capacity(128);
            slot.extend_from_slice(bytemuck::cast_slice::<f32, u8>(view_proj.as_slice()));
            slot.extend_from_slice(bytemuck::cast_slice::<f32, u8>(view.as_slice()));
            let at = k * UNIFORM_STRIDE as usize;
            uniforms[at..at + 128].copy_from_slice(&slot);
        }
        let uniform_buffer = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("views"),
            contents: &uniforms,
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let bind_group = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("views"),
            layout: &self.layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &uniform_buffer,
                    offset: 0,
                    size: wgpu::BufferSize::new(128),
                }),
            }],
        });
        let size = wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: views,
        };
        let color = texture(
            d,
            size,
            wgpu::TextureFormat::R32Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture(
            d,
            size,
            wgpu::TextureFormat::Depth32Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let mut encoder = d.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("depths"),
        });
        for layer in 0..views {
            let layer_view = |t: &wgpu::Texture| {
                t.create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: layer,
                    array_layer_count: Some(1),
                    ..Default::default()
                })
            };
            let (color_view, depth_view) = (layer_view(&color), layer_view(&depth));
            let mut pass = begin_pass(
                &mut encoder,
                &color_view,
                &depth_view,
                wgpu::Color::TRANSPARENT,
            );
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &bind_group, &[(layer as u64 * UNIFORM_STRIDE) as u32]);
            pass.set_vertex_buffer(0, vertex_buffer.slice(..));
            pass.set_index_buffer(index_buffer.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..indices.len() as u32, 0, 0..1);
        }
        let (data, padded_row) = self.submit_and_read(encoder, &color, size);
        let floats: Vec<f32> = data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let row_floats = padded_row / 4;
        (0..views as usize)
            .map(|k| {
                let mut depth = Vec::with_capacity((w * h) as usize);
                for r in 0..h as usize {
                    let start = (k * h as usize + r) * row_floats;
                    depth.extend_from_slice(&floats[start..start + w as usize]);
                }
                // Far plane and beyond: background.
                for v in &mut depth {
                    if *v > camera.far || *v < camera.near {
                        *v = 0.0;
                    }
                }
                DepthImage {
                    width: w as usize,
                    height: h as usize,
                    depth,
                }
            })
            .collect()
    }
}

fn vision_pipeline(device: &wgpu::Device) -> (wgpu::RenderPipeline, wgpu::BindGroupLayout) {
    let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("vision"),
        source: wgpu::ShaderSource::Wgsl(include_str!("vision.wgsl").into()),
    });
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("scene"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(VISION_UNIFORM_BYTES as u64),
            },
            count: None,
        }],
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("vision"),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("vision"),
        layout: Some(&pipeline_layout),
        vertex: wgpu::VertexState {
            module: &shader,
            entry_point: Some("vs"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: 24,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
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
                format: wgpu::TextureFormat::Rgba8Unorm,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    (pipeline, layout)
}

/// view_proj (64 bytes) + colour/ambient (16) + 4 lights (64).
const VISION_UNIFORM_BYTES: usize = 144;

impl GpuRenderer {
    /// The vision image of `mesh` (object frame) in `color` (linear RGB in
    /// 0..1) under `setup`'s camera and lights.
    pub fn vision(
        &self,
        mesh: &TriMesh,
        setup: &crate::vision::VisionSetup,
        color: [f32; 3],
    ) -> crate::vision::RgbImage {
        let camera = &setup.camera;
        let (w, h) = (camera.width as u32, camera.height as u32);
        let d = &self.device;
        // Flat shading: every triangle's corners carry its normal.
        let mut vertices: Vec<f32> = Vec::with_capacity(mesh.triangle_count() * 18);
        for t in 0..mesh.triangle_count() {
            let [a, b, c] = mesh.triangle_corners(t);
            let n = activetouch_geometry::point::normalize(activetouch_geometry::point::cross(
                activetouch_geometry::point::sub(b, a),
                activetouch_geometry::point::sub(c, a),
            ));
            for p in [a, b, c] {
                vertices.extend_from_slice(&p);
                vertices.extend_from_slice(&n);
            }
        }
        let vertex_buffer = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("vision vertices"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let view_proj = projection(camera) * setup.pose.inverse().to_homogeneous();
        let mut uniform: Vec<f32> = view_proj.as_slice().to_vec();
        uniform.extend_from_slice(&[color[0], color[1], color[2], setup.ambient]);
        for (p, intensity) in &setup.lights {
            uniform.extend_from_slice(&[p[0], p[1], p[2], *intensity]);
        }
        let uniform_buffer = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("scene"),
            contents: bytemuck::cast_slice(&uniform),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let bind_group = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("scene"),
            layout: &self.vision_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform_buffer.as_entire_binding(),
            }],
        });
        let size = wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        };
        let color_texture = texture(
            d,
            size,
            wgpu::TextureFormat::Rgba8Unorm,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth_texture = texture(
            d,
            size,
            wgpu::TextureFormat::Depth32Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let mut encoder = d.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("vision"),
        });
        {
            let color_view = color_texture.create_view(&Default::default());
            let depth_view = depth_texture.create_view(&Default::default());
            let mut pass = begin_pass(&mut encoder, &color_view, &depth_view, wgpu::Color::BLACK);
            pass.set_pipeline(&self.vision_pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.set_vertex_buffer(0, vertex_buffer.slice(..));
            pass.draw(0..(vertices.len() / 6) as u32, 0..1);
        }
        let (data, padded_row) = self.submit_and_read(encoder, &color_texture, size);
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for r in 0..h as usize {
            let row = &data[r * padded_row..r * padded_row + (w * 4) as usize];
            for px in row.chunks_exact(4) {
                rgb.extend_from_slice(&px[..3]);
            }
        }
        crate::vision::RgbImage {
            width: w as usize,
            height: h as usize,
            rgb,
        }
    }
}

/// A colour + depth render pass clearing colour to `clear` and depth to 1.
fn begin_pass<'e>(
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

/// A 2-D (array) texture of `size`.
fn texture(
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

impl GpuRenderer {
    /// Copies every layer of `texture` (4 bytes per texel) into one buffer,
    /// submits `encoder`, maps the buffer once and returns its bytes with the
    /// padded row length: rows padded to 256 bytes, layers one after another.
    fn submit_and_read(
        &self,
        mut encoder: wgpu::CommandEncoder,
        texture: &wgpu::Texture,
        size: wgpu::Extent3d,
    ) -> (Vec<u8>, usize) {
        let padded_row = (size.width * 4).div_ceil(256) * 256;
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_row as u64 * size.height as u64 * size.depth_or_array_layers as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded_row),
                    rows_per_image: Some(size.height),
                },
            },
            size,
        );
        self.queue.submit([encoder.finish()]);
        let slice = readback.slice(..);
        slice.map_async(wgpu::MapMode::Read, |r| {
            r.expect("mapping the readback buffer")
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("device poll");
        let bytes = slice.get_mapped_range().expect("mapped range").to_vec();
        readback.unmap();
        (bytes, padded_row as usize)
    }
}
