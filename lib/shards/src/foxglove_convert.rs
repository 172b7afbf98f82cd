//! Conversions from our types (nalgebra poses, meshes, images) to
//! Foxglove's messages. Units are metres; frames are named by the caller.

use activetouch_geometry::TriMesh;
use activetouch_sensor::TouchDepth;
use foxglove::messages::packed_element_field::NumericType;
use foxglove::messages::{
    CameraCalibration, Color, CompressedImage, FrameTransform, PackedElementField, Point3,
    PointCloud, Pose, Quaternion, RawImage, SceneEntity, SceneUpdate, Timestamp,
    TriangleListPrimitive, Vector3,
};
use nalgebra::Isometry3;

pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

pub fn vector3(v: &nalgebra::Vector3<f32>) -> Vector3 {
    Vector3 {
        x: v.x as f64,
        y: v.y as f64,
        z: v.z as f64,
    }
}

pub fn quaternion(q: &nalgebra::UnitQuaternion<f32>) -> Quaternion {
    Quaternion {
        x: q.i as f64,
        y: q.j as f64,
        z: q.k as f64,
        w: q.w as f64,
    }
}

pub fn pose(iso: &Isometry3<f32>) -> Pose {
    Pose {
        position: Some(vector3(&iso.translation.vector)),
        orientation: Some(quaternion(&iso.rotation)),
    }
}

/// `child` frame → `parent` frame at `ns`.
pub fn frame_transform(parent: &str, child: &str, iso: &Isometry3<f32>, ns: u64) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(ns)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(vector3(&iso.translation.vector)),
        rotation: Some(quaternion(&iso.rotation)),
    }
}

pub fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A mesh as an indexed triangle list (its own frame).
pub fn triangle_list(mesh: &TriMesh, color: Color) -> TriangleListPrimitive {
    TriangleListPrimitive {
        pose: Some(pose(&Isometry3::identity())),
        points: mesh
            .positions
            .iter()
            .map(|p| Point3 {
                x: p[0] as f64,
                y: p[1] as f64,
                z: p[2] as f64,
            })
            .collect(),
        color: Some(color),
        colors: Vec::new(),
        indices: mesh.triangles.iter().flatten().copied().collect(),
    }
}

/// An object's mesh as a one-entity SceneUpdate in `frame`.
pub fn mesh_scene(mesh: &TriMesh, entity: &str, frame: &str, rgba: Color, ns: u64) -> SceneUpdate {
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(ns)),
            frame_id: frame.into(),
            id: entity.into(),
            triangles: vec![triangle_list(mesh, rgba)],
            ..Default::default()
        }],
    }
}

/// The mesh of a SceneUpdate written by [`mesh_scene`].
pub fn mesh_of_scene(scene: &SceneUpdate) -> Result<TriMesh, String> {
    let list = scene
        .entities
        .first()
        .and_then(|e| e.triangles.first())
        .ok_or("the scene has no triangle list")?;
    if !list.indices.len().is_multiple_of(3) {
        return Err(format!(
            "{} indices: not whole triangles",
            list.indices.len()
        ));
    }
    let positions = list
        .points
        .iter()
        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect();
    let triangles = list
        .indices
        .chunks_exact(3)
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    let mesh = TriMesh {
        positions,
        triangles,
    };
    mesh.validate(&activetouch_geometry::MeshSource::generated("shard mesh"))
        .map_err(|e| e.to_string())?;
    Ok(mesh)
}

/// Points (metres) as a PointCloud of float32 x, y, z in `frame`.
pub fn point_cloud(points: &[[f32; 3]], frame: &str, ns: u64) -> PointCloud {
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.into(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    let mut data = Vec::with_capacity(points.len() * 12);
    for p in points {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    PointCloud {
        timestamp: Some(timestamp(ns)),
        frame_id: frame.into(),
        pose: Some(pose(&Isometry3::identity())),
        point_stride: 12,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        data: data.into(),
    }
}

/// The points of a PointCloud written by [`point_cloud`].
pub fn points_of_cloud(cloud: &PointCloud) -> Result<Vec<[f32; 3]>, String> {
    let layout: Vec<(&str, u32, i32)> = cloud
        .fields
        .iter()
        .map(|f| (f.name.as_str(), f.offset, f.r#type))
        .collect();
    let f32_type = NumericType::Float32 as i32;
    if cloud.point_stride != 12
        || layout != [("x", 0, f32_type), ("y", 4, f32_type), ("z", 8, f32_type)]
    {
        return Err(format!(
            "point cloud layout {layout:?} with stride {} is not float32 x, y, z",
            cloud.point_stride
        ));
    }
    if !cloud.data.len().is_multiple_of(12) {
        return Err(format!("{} data bytes: not whole points", cloud.data.len()));
    }
    Ok(cloud
        .data
        .chunks_exact(12)
        .map(|b| {
            let f = |i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect())
}

/// An 8-bit RGB image as a RawImage ("rgb8", rows top to bottom).
pub fn rgb8_image(rgb: &[u8], width: u32, height: u32, frame: &str, ns: u64) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(ns)),
        frame_id: frame.into(),
        width,
        height,
        encoding: "rgb8".into(),
        step: width * 3,
        data: rgb.to_vec().into(),
    }
}

/// The pixels of an "rgb8" RawImage, checked against its size.
pub fn rgb8_of_image(image: &RawImage) -> Result<Vec<u8>, String> {
    if image.encoding != "rgb8" || image.step != image.width * 3 {
        return Err(format!(
            "image encoding {} step {}: expected rgb8 with step {}",
            image.encoding,
            image.step,
            image.width * 3
        ));
    }
    let expected = (image.width * image.height * 3) as usize;
    if image.data.len() != expected {
        return Err(format!(
            "image has {} bytes, {}×{} rgb8 needs {expected}",
            image.data.len(),
            image.width,
            image.height
        ));
    }
    Ok(image.data.to_vec())
}

/// Intrinsics of a pinhole camera with pixel centres as the renderer's
/// (c = (size − 1)/2) in Foxglove's CameraCalibration (no distortion).
pub fn camera_calibration(
    fov_y_degrees: f64,
    width: u32,
    height: u32,
    frame: &str,
    ns: u64,
) -> CameraCalibration {
    let t = (fov_y_degrees.to_radians() / 2.0).tan();
    let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    // x_pixel = cx + fx·X/Z with fx = c / (tan·aspect)·aspect = cx / (t·aspect)·aspect.
    let aspect = width as f64 / height as f64;
    let (fx, fy) = (cx / (t * aspect), cy / t);
    CameraCalibration {
        timestamp: Some(timestamp(ns)),
        frame_id: frame.into(),
        width,
        height,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// A touch sensor's depth code (format version 2) as a `CompressedImage`:
/// a 16-bit greyscale PNG (samples big-endian, as PNG stores them) of the
/// micrometres along the view axis, 0 where not in contact; PNG's Sub row
/// filter, deflate level 4 (zlib-rs). On the quickstart's touches
/// (`examples/depth_codecs.rs`, this 2-vCPU machine): 3.4 KB a touch, 237 µs
/// to encode and 64 µs to decode; level 9 2.9 KB but 950 µs to encode
/// (most of the grasps stage); Paeth or adaptive filters decode slower for
/// no fewer bytes.
pub fn depth_png_image(depth: &TouchDepth, frame: &str, ns: u64) -> CompressedImage {
    let mut png_bytes = Vec::new();
    {
        let mut encoder =
            png::Encoder::new(&mut png_bytes, depth.width as u32, depth.height as u32);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Sixteen);
        encoder.set_deflate_compression(png::DeflateCompression::Level(4));
        encoder.set_filter(png::Filter::Sub);
        let samples: Vec<u8> = depth
            .micrometres
            .iter()
            .flat_map(|v| v.to_be_bytes())
            .collect();
        let mut writer = encoder
            .write_header()
            .expect("a PNG header into memory cannot fail");
        writer
            .write_image_data(&samples)
            .expect("a PNG of the header's size into memory cannot fail");
    }
    CompressedImage {
        timestamp: Some(timestamp(ns)),
        frame_id: frame.into(),
        data: png_bytes.into(),
        format: "png".into(),
    }
}

/// The depth code of a [`depth_png_image`], checked: a PNG, 16-bit
/// greyscale, `width × height`.
pub fn depth_of_png_image(
    image: &CompressedImage,
    width: usize,
    height: usize,
) -> Result<TouchDepth, String> {
    if image.format != "png" {
        return Err(format!(
            "depth image format '{}', expected png",
            image.format
        ));
    }
    let decoder = png::Decoder::new(std::io::Cursor::new(image.data.as_ref()));
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("depth PNG does not decode: {e}"))?;
    let info = reader.info();
    if (info.width as usize, info.height as usize) != (width, height)
        || info.color_type != png::ColorType::Grayscale
        || info.bit_depth != png::BitDepth::Sixteen
    {
        return Err(format!(
            "depth PNG is {}×{} {:?} {:?}, expected {width}×{height} 16-bit greyscale",
            info.width, info.height, info.color_type, info.bit_depth
        ));
    }
    // Decoded in place into the u16s (PNG's samples are big-endian), then
    // swapped to the machine's order in one pass that vectorises.
    let mut micrometres = vec![0u16; width * height];
    reader
        .next_frame(bytemuck::cast_slice_mut(&mut micrometres))
        .map_err(|e| format!("depth PNG does not decode: {e}"))?;
    for v in &mut micrometres {
        *v = u16::from_be(*v);
    }
    // (The largest code, not the first too large: a max vectorises.)
    let largest = micrometres.iter().copied().max().unwrap_or(0);
    if largest > activetouch_sensor::depth_code::MAX_CONTACT_CODE {
        return Err(format!(
            "depth code {largest} µm is beyond the sensing depth (at most {})",
            activetouch_sensor::depth_code::MAX_CONTACT_CODE
        ));
    }
    Ok(TouchDepth {
        width,
        height,
        micrometres,
    })
}
