//! The wgpu depth renderer: headless (no window), Vulkan (lavapipe on CPU
//! machines). All views of one call are rendered into the tiles of one
//! atlas texture in one render pass and one submission, and read back with one
//! buffer mapping.

use std::fmt;

use activetouch_geometry::TriMesh;
use nalgebra::{Isometry3, Matrix4};

use crate::camera::{Camera, DepthImage};
use crate::vision::{RgbImage, VisionSetup};

mod pipeline;
use pipeline::*;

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
        // Linear depth into R32Float: the depth buffer's 1/z spacing is too
        // coarse far from a 0.1 mm near plane. One view per draw, selected
        // by a dynamic uniform offset.
        let (pipeline, layout) = mesh_pipeline(
            &device,
            MeshPipeline {
                label: "depth",
                wgsl: include_str!("depth.wgsl"),
                uniform_visibility: wgpu::ShaderStages::VERTEX,
                dynamic_offset: true,
                uniform_bytes: 128,
                vertex_attributes: &wgpu::vertex_attr_array![0 => Float32x3],
                target: wgpu::TextureFormat::R32Float,
            },
        );
        // Flat shading: positions and face normals per vertex.
        let (vision_pipeline, vision_layout) = mesh_pipeline(
            &device,
            MeshPipeline {
                label: "vision",
                wgsl: include_str!("vision.wgsl"),
                uniform_visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
                dynamic_offset: false,
                uniform_bytes: VISION_UNIFORM_BYTES as u64,
                vertex_attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
                target: wgpu::TextureFormat::Rgba8Unorm,
            },
        );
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
        // Per view, only the triangles whose bounding box meets the bounding
        // box of the view's frustum (near to far): the sensor camera's far
        // plane is a few centimetres, so a view draws a few triangles, not
        // the whole mesh (conservative: no visible triangle is dropped).
        let boxes: Vec<Aabb> = (0..mesh.triangle_count())
            .map(|t| Aabb::of_points(&mesh.triangle_corners(t)))
            .collect();
        let mut indices: Vec<u32> = Vec::new();
        let mut ranges = Vec::with_capacity(poses.len());
        for pose in poses {
            let frustum = frustum_box(camera, pose);
            let start = indices.len() as u32;
            for (t, b) in boxes.iter().enumerate() {
                if b.meets(&frustum) {
                    indices.extend_from_slice(&mesh.triangles[t]);
                }
            }
            ranges.push(start..indices.len() as u32);
        }
        if indices.is_empty() {
            // Nothing in any view; one degenerate triangle keeps the buffer valid.
            indices.extend_from_slice(&[0, 0, 0]);
        }
        let vertex_buffer = buffer(
            d,
            "vertices",
            bytemuck::cast_slice(&vertices),
            wgpu::BufferUsages::VERTEX,
        );
        let index_buffer = buffer(
            d,
            "indices",
            bytemuck::cast_slice(&indices),
            wgpu::BufferUsages::INDEX,
        );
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
        let uniform_buffer = buffer(d, "views", &uniforms, wgpu::BufferUsages::UNIFORM);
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
        // An atlas of `per_row` × `rows` tiles, one view per tile, drawn in
        // one render pass with a viewport per view (per-pass costs dominate
        // at 121 × 121); split into several atlases past the size limit.
        let max_side = d.limits().max_texture_dimension_2d.min(4096);
        let per_row = ((views as f64).sqrt().ceil() as u32).clamp(1, (max_side / w).max(1));
        let max_rows = (max_side / h).max(1);
        let per_atlas = per_row * max_rows;
        let mut images = Vec::with_capacity(views as usize);
        for first in (0..views).step_by(per_atlas as usize) {
            let count = per_atlas.min(views - first);
            let rows = count.div_ceil(per_row);
            let size = wgpu::Extent3d {
                width: per_row.min(count) * w,
                height: rows * h,
                depth_or_array_layers: 1,
            };
            let (color, depth) = render_targets(d, size, wgpu::TextureFormat::R32Float);
            let mut encoder = d.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("depths"),
            });
            {
                let (color_view, depth_view) = (
                    color.create_view(&Default::default()),
                    depth.create_view(&Default::default()),
                );
                let mut pass = begin_pass(
                    &mut encoder,
                    &color_view,
                    &depth_view,
                    wgpu::Color::TRANSPARENT,
                );
                pass.set_pipeline(&self.pipeline);
                pass.set_vertex_buffer(0, vertex_buffer.slice(..));
                pass.set_index_buffer(index_buffer.slice(..), wgpu::IndexFormat::Uint32);
                for k in 0..count {
                    let (x, y) = ((k % per_row) * w, (k / per_row) * h);
                    pass.set_viewport(x as f32, y as f32, w as f32, h as f32, 0.0, 1.0);
                    pass.set_scissor_rect(x, y, w, h);
                    let slot = ((first + k) as u64 * UNIFORM_STRIDE) as u32;
                    pass.set_bind_group(0, &bind_group, &[slot]);
                    let range = ranges[(first + k) as usize].clone();
                    if !range.is_empty() {
                        pass.draw_indexed(range, 0, 0..1);
                    }
                }
            }
            let (data, padded_row) =
                self.submit_and_read(encoder, &color, wgpu::TextureAspect::All, size);
            for k in 0..count {
                let (x, y) = (((k % per_row) * w) as usize, ((k / per_row) * h) as usize);
                let mut image = Vec::with_capacity((w * h) as usize);
                for r in 0..h as usize {
                    let start = (y + r) * padded_row + x * 4;
                    let row = &data[start..start + w as usize * 4];
                    image.extend(row.chunks_exact(4).map(|b| {
                        let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                        // Cleared (0), or beyond the far plane: background.
                        if v > camera.far || v < camera.near {
                            0.0
                        } else {
                            v
                        }
                    }));
                }
                images.push(DepthImage {
                    width: w as usize,
                    height: h as usize,
                    depth: image,
                });
            }
        }
        images
    }
}

/// view_proj (64 bytes) + colour/ambient (16) + 4 lights (64).
const VISION_UNIFORM_BYTES: usize = 144;

impl GpuRenderer {
    /// The vision image of `mesh` (object frame) in `color` (linear RGB in
    /// 0..1) under `setup`'s camera and lights.
    pub fn vision(&self, mesh: &TriMesh, setup: &VisionSetup, color: [f32; 3]) -> RgbImage {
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
        let vertex_buffer = buffer(
            d,
            "vision vertices",
            bytemuck::cast_slice(&vertices),
            wgpu::BufferUsages::VERTEX,
        );
        let view_proj = projection(camera) * setup.pose.inverse().to_homogeneous();
        let mut uniform: Vec<f32> = view_proj.as_slice().to_vec();
        uniform.extend_from_slice(&[color[0], color[1], color[2], setup.ambient]);
        for (p, intensity) in &setup.lights {
            uniform.extend_from_slice(&[p[0], p[1], p[2], *intensity]);
        }
        let uniform_buffer = buffer(
            d,
            "scene",
            bytemuck::cast_slice(&uniform),
            wgpu::BufferUsages::UNIFORM,
        );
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
        let (color_texture, depth_texture) =
            render_targets(d, size, wgpu::TextureFormat::Rgba8Unorm);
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
        let (data, padded_row) =
            self.submit_and_read(encoder, &color_texture, wgpu::TextureAspect::All, size);
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for r in 0..h as usize {
            let row = &data[r * padded_row..r * padded_row + (w * 4) as usize];
            for px in row.chunks_exact(4) {
                rgb.extend_from_slice(&px[..3]);
            }
        }
        RgbImage {
            width: w as usize,
            height: h as usize,
            rgb,
        }
    }
}

impl GpuRenderer {
    /// Copies every layer of `texture` (4 bytes per texel) into one buffer,
    /// submits `encoder`, maps the buffer once and returns its bytes with the
    /// padded row length: rows padded to 256 bytes.
    fn submit_and_read(
        &self,
        mut encoder: wgpu::CommandEncoder,
        texture: &wgpu::Texture,
        aspect: wgpu::TextureAspect,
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
                aspect,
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
