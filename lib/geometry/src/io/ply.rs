//! PLY (Stanford polygon files), read and written with `ply-rs-bw` (the
//! maintained fork of `ply-rs`).
//!
//! Reading takes the `vertex` element's `x`, `y`, `z` (any scalar type, in
//! any order among other properties, which are ignored) and the `face`
//! element's `vertex_indices` (or `vertex_index`) list of any integer type;
//! polygons are fan-triangulated from their first corner. ASCII, binary
//! little endian and binary big endian files are read. A file without a
//! `face` element reads as a point cloud (no triangles).
//!
//! Writing produces binary little endian files: `vertex` with float `x`, `y`,
//! `z` and, for meshes, `face` with a `list uchar int vertex_indices`, all
//! through the crate's writer.

use std::io::Write;
use std::path::Path;

use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{
    Addable, ElementDef, Encoding, Header, Property, PropertyAccess, PropertyDef, PropertyType,
    ScalarType,
};
use ply_rs_bw::writer::Writer;

use crate::error::MeshError;
use crate::mesh::TriMesh;

const INDEX_NAMES: [&str; 2] = ["vertex_indices", "vertex_index"];

/// Parses a PLY file (no welding or validation).
pub fn read(path: &Path) -> Result<TriMesh, MeshError> {
    let data = super::read_bytes(path)?;
    parse(&data).map_err(|message| MeshError::parse(path, message))
}

/// One element of any kind, keeping only what meshes need; the crate's
/// default element would be a hash map per vertex.
#[derive(Debug, Default)]
struct Record {
    xyz: [f64; 3],
    /// `vertex_indices`, then `vertex_index`.
    lists: [Vec<i64>; 2],
}

impl PropertyAccess for Record {
    fn new() -> Self {
        Self::default()
    }

    fn set_property(&mut self, name: &str, property: Property) {
        let axis = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => {
                if let Some(k) = INDEX_NAMES.iter().position(|&n| n == name)
                    && let Some(list) = integer_list(property)
                {
                    self.lists[k] = list;
                }
                return;
            }
        };
        if let Some(value) = scalar(&property) {
            self.xyz[axis] = value;
        }
    }
}

fn scalar(property: &Property) -> Option<f64> {
    Some(match *property {
        Property::Char(v) => v.into(),
        Property::UChar(v) => v.into(),
        Property::Short(v) => v.into(),
        Property::UShort(v) => v.into(),
        Property::Int(v) => v.into(),
        Property::UInt(v) => v.into(),
        Property::Float(v) => v.into(),
        Property::Double(v) => v,
        _ => return None,
    })
}

fn integer_list(property: Property) -> Option<Vec<i64>> {
    fn widen<T: Copy + Into<i64>>(list: Vec<T>) -> Vec<i64> {
        list.into_iter().map(Into::into).collect()
    }
    Some(match property {
        Property::ListChar(l) => widen(l),
        Property::ListUChar(l) => widen(l),
        Property::ListShort(l) => widen(l),
        Property::ListUShort(l) => widen(l),
        Property::ListInt(l) => widen(l),
        Property::ListUInt(l) => widen(l),
        _ => return None,
    })
}

fn parse(data: &[u8]) -> Result<TriMesh, String> {
    let ply = Parser::<Record>::new()
        .read_ply(&mut &data[..])
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::UnexpectedEof {
                format!(
                    "the file ends before all elements announced in the header (truncated?): {}",
                    one_line(&e.to_string())
                )
            } else {
                one_line(&e.to_string())
            }
        })?;
    let header = &ply.header;

    let vertex_def = header
        .elements
        .get("vertex")
        .ok_or("the header declares no `vertex` element")?;
    for axis in ["x", "y", "z"] {
        match vertex_def.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            Some(PropertyType::List(..)) => {
                return Err(format!("vertex property `{axis}` is a list, not a number"));
            }
            None => return Err(format!("the `vertex` element has no `{axis}` property")),
        }
    }
    let positions = ply
        .payload
        .get("vertex")
        .map(|records| {
            records
                .iter()
                .map(|r| r.xyz.map(|c| c as f32))
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();

    let mut triangles = Vec::new();
    if let Some(face_def) = header.elements.get("face") {
        let (k, name) = INDEX_NAMES
            .iter()
            .enumerate()
            .find(|(_, n)| face_def.properties.contains_key(**n))
            .ok_or("the `face` element has no `vertex_indices` or `vertex_index` property")?;
        match &face_def.properties[*name].data_type {
            PropertyType::List(_, ScalarType::Float | ScalarType::Double) => {
                return Err(format!(
                    "face property `{name}` is a list of floats, not indices"
                ));
            }
            PropertyType::List(..) => {}
            PropertyType::Scalar(_) => {
                return Err(format!("face property `{name}` is a number, not a list"));
            }
        }
        let records = ply.payload.get("face").map_or(&[][..], |r| &r[..]);
        let mut corners = Vec::new();
        for (face, record) in records.iter().enumerate() {
            let list = &record.lists[k];
            if list.len() < 3 {
                return Err(format!(
                    "face {face} has {} corners; at least 3 are needed",
                    list.len()
                ));
            }
            corners.clear();
            for &i in list {
                let index = u32::try_from(i)
                    .map_err(|_| format!("face {face} has an invalid vertex index {i}"))?;
                corners.push(index);
            }
            super::push_fan(&corners, &mut triangles);
        }
    }
    Ok(TriMesh::new(positions, triangles))
}

/// The crate's messages span several tab-indented lines.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// A vertex or a face for the crate's writer.
enum ElementOut {
    Vertex([f32; 3]),
    Face([i32; 3]),
}

impl PropertyAccess for ElementOut {
    fn new() -> Self {
        Self::Vertex([0.0; 3])
    }

    fn get_float(&self, name: &str) -> Option<f32> {
        match (self, name) {
            (Self::Vertex(p), "x") => Some(p[0]),
            (Self::Vertex(p), "y") => Some(p[1]),
            (Self::Vertex(p), "z") => Some(p[2]),
            _ => None,
        }
    }

    fn get_list_int(&self, name: &str) -> Option<&[i32]> {
        match (self, name) {
            (Self::Face(corners), "vertex_indices") => Some(corners),
            _ => None,
        }
    }
}

fn vertex_def(count: usize) -> ElementDef {
    let mut def = ElementDef::new("vertex".to_string());
    def.count = count;
    for axis in ["x", "y", "z"] {
        def.properties.add(PropertyDef::new(
            axis.to_string(),
            PropertyType::Scalar(ScalarType::Float),
        ));
    }
    def
}

fn face_def(count: usize) -> ElementDef {
    let mut def = ElementDef::new("face".to_string());
    def.count = count;
    def.properties.add(PropertyDef::new(
        INDEX_NAMES[0].to_string(),
        PropertyType::List(ScalarType::UChar, ScalarType::Int),
    ));
    def
}

fn write(
    path: &Path,
    positions: &[[f32; 3]],
    triangles: Option<&[[u32; 3]]>,
) -> Result<(), MeshError> {
    let mut header = Header::new();
    header.encoding = Encoding::BinaryLittleEndian;
    header
        .comments
        .push("written by activetouch-geometry".to_string());
    let vertices = vertex_def(positions.len());
    header.elements.add(vertices.clone());
    let faces = triangles.map(|t| face_def(t.len()));
    if let Some(faces) = &faces {
        header.elements.add(faces.clone());
    }
    let writer = Writer::<ElementOut>::new();
    // `write_header` uses `Write::write` (not `write_all`): go through a Vec.
    let mut header_bytes = Vec::new();
    writer
        .write_header(&mut header_bytes, &header)
        .map_err(|e| MeshError::io(path, &e))?;
    super::write_file(path, |out| {
        out.write_all(&header_bytes)?;
        for &p in positions {
            writer.write_little_endian_element(out, &ElementOut::Vertex(p), &vertices)?;
        }
        if let (Some(triangles), Some(faces)) = (triangles, &faces) {
            for tri in triangles {
                // Indices are below the vertex count, checked to fit an int.
                let face = ElementOut::Face(tri.map(|i| i as i32));
                writer.write_little_endian_element(out, &face, faces)?;
            }
        }
        Ok(())
    })
}

/// Writes a mesh as a binary little endian PLY: float `x y z` vertices and
/// `list uchar int vertex_indices` faces. Every index must be in range.
pub fn write_mesh(path: &Path, mesh: &TriMesh) -> Result<(), MeshError> {
    super::check_indices(path, mesh)?;
    if i32::try_from(mesh.positions.len()).is_err() {
        return Err(MeshError::new(
            crate::error::MeshSource::file(path),
            crate::error::MeshProblem::Io(format!(
                "{} vertices do not fit PLY int indices",
                mesh.positions.len()
            )),
        ));
    }
    write(path, &mesh.positions, Some(&mesh.triangles))
}

/// Writes a point cloud as a binary little endian PLY with only a `vertex`
/// element (float `x y z`).
pub fn write_points(path: &Path, points: &[[f32; 3]]) -> Result<(), MeshError> {
    write(path, points, None)
}
