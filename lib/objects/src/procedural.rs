//! The procedural CAD-like solids: the embedded default object source.
//!
//! Every object is a union of 1–4 parts, each a primitive solid given by an
//! implicit function (negative inside) at a pose; the union's zero set is
//! meshed by marching tetrahedra, simplified to the vertex budget and
//! normalised (longest side the recipe's, 0.3226 m by default). Everything
//! is drawn from
//! `(seed, index, attempt)`, so an object never depends on any other.
//!
//! Families and their parameter ranges (before normalisation; lengths in
//! metres, "min half" the part's smallest half-extent):
//!
//! | family | parameters |
//! |---|---|
//! | `box` | half extents each U(0.06, 0.25) |
//! | `rounded_box` | as `box`; edge radius U(0.15, 0.5)·min half |
//! | `chamfered_box` | as `box`; 45° edge chamfer U(0.15, 0.6)·min half |
//! | `cylinder` | radius U(0.06, 0.25), half height U(0.06, 0.25) |
//! | `rounded_cylinder` | as `cylinder`; rim radius U(0.15, 0.5)·min(radius, half height) |
//! | `chamfered_cylinder` | as `cylinder`; 45° rim chamfer U(0.15, 0.6)·min(radius, half height) |
//! | `cone` | base radius U(0.08, 0.25), top radius U(0, 0.7)·base (0 = pointed), half height U(0.08, 0.25) |
//! | `prism` | regular polygon of 3–8 sides, circumradius U(0.08, 0.25), half height U(0.05, 0.25) |
//! | `capsule` | radius U(0.05, 0.15), half length of the axis U(0.05, 0.25) |
//! | `superquadric` | radii each U(0.08, 0.25), exponents ε1, ε2 each U(0.3, 1.7) (0.3 boxy, 1 ellipsoid, 1.7 pinched) |
//! | `plate` | a thin box: half extents U(0.12, 0.25), U(0.12, 0.25), U(0.02, 0.04) |
//! | `rod` | a slender cylinder: radius U(0.02, 0.05), half height U(0.15, 0.25) |
//! | `disc` | a flat cylinder: radius U(0.12, 0.25), half height U(0.02, 0.04) |
//! | `union` | 2–4 parts of the recipe's other families, scaled U(0.5, 1.0), each centred inside an earlier part |
//!
//! `plate`, `rod` and `disc` are the thin families: CAD collections such as
//! the paper's ABC objects are full of sheets, rods and washers, whose
//! thinnest side is a small fraction of their longest (both of the
//! release's sample objects are thin: extents 0.008 × 0.021 × 0.385 and
//! 0.092 × 0.015 × 0.385). [`Family::DEFAULT`] (what a recipe that names
//! no families draws) holds every family; a recipe that lists the first
//! eleven draws the mix of the first releases.
//!
//! Every part gets a uniformly random orientation. A part of a union is
//! placed with its centre strictly inside an earlier part, so unions are
//! connected. A draw whose mesh fails a check (closedness after
//! simplification, one connected component) is redrawn with the next
//! attempt number; the attempt is recorded.

use std::f32::consts::{FRAC_1_SQRT_2, PI, TAU};

use activetouch_geometry::Aabb;
use activetouch_geometry::point::{Point, norm};
use activetouch_geometry::rng::{Rng, derive_seed_path, rng};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// The families of the procedural generator.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::IntoStaticStr,
    strum::Display,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Family {
    Box,
    RoundedBox,
    ChamferedBox,
    Cylinder,
    RoundedCylinder,
    ChamferedCylinder,
    Cone,
    Prism,
    Capsule,
    Superquadric,
    Union,
    Plate,
    Rod,
    Disc,
}

impl Family {
    /// Every family, in a fixed order.
    pub const ALL: [Family; 14] = [
        Family::Box,
        Family::RoundedBox,
        Family::ChamferedBox,
        Family::Cylinder,
        Family::RoundedCylinder,
        Family::ChamferedCylinder,
        Family::Cone,
        Family::Prism,
        Family::Capsule,
        Family::Superquadric,
        Family::Union,
        Family::Plate,
        Family::Rod,
        Family::Disc,
    ];

    /// The families drawn when a recipe names none: all of them, the thin
    /// ones included.
    pub const DEFAULT: &[Family] = &Family::ALL;

    /// The families the first releases drew by default (all but the thin
    /// ones): also the parts of a union when a recipe lists only
    /// `union`, as it always was, so such a recipe keeps its bytes.
    pub const FIRST_RELEASE: &[Family] = Family::ALL.split_at(11).0;

    /// The name used in recipes and metadata (serde's and `Display`'s).
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// A primitive solid in its own frame (centred at its origin, axis along z
/// where it has one). Lengths in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    Box {
        half: [f32; 3],
    },
    RoundedBox {
        half: [f32; 3],
        radius: f32,
    },
    ChamferedBox {
        half: [f32; 3],
        chamfer: f32,
    },
    Cylinder {
        radius: f32,
        half_height: f32,
    },
    RoundedCylinder {
        radius: f32,
        half_height: f32,
        rounding: f32,
    },
    ChamferedCylinder {
        radius: f32,
        half_height: f32,
        chamfer: f32,
    },
    Cone {
        base_radius: f32,
        top_radius: f32,
        half_height: f32,
    },
    Prism {
        sides: u32,
        circumradius: f32,
        half_height: f32,
    },
    Capsule {
        radius: f32,
        half_length: f32,
    },
    Superquadric {
        radii: [f32; 3],
        e1: f32,
        e2: f32,
    },
}

fn box_sdf(p: Point, half: [f32; 3]) -> f32 {
    let q = [0, 1, 2].map(|k| p[k].abs() - half[k]);
    let outside = norm(q.map(|c| c.max(0.0)));
    outside + q[0].max(q[1]).max(q[2]).min(0.0)
}

fn cylinder_sdf(p: Point, radius: f32, half_height: f32) -> f32 {
    let d = [
        (p[0] * p[0] + p[1] * p[1]).sqrt() - radius,
        p[2].abs() - half_height,
    ];
    d[0].max(d[1]).min(0.0) + (d[0].max(0.0).powi(2) + d[1].max(0.0).powi(2)).sqrt()
}

impl Primitive {
    /// The implicit function: negative inside, zero on the surface. Exact
    /// distance for most primitives; a correctly signed bound for the rest.
    pub fn sdf(&self, p: Point) -> f32 {
        match *self {
            Primitive::Box { half } => box_sdf(p, half),
            Primitive::RoundedBox { half, radius } => box_sdf(p, half.map(|h| h - radius)) - radius,
            Primitive::ChamferedBox { half, chamfer } => {
                let mut d = box_sdf(p, half);
                for (a, b) in [(0, 1), (1, 2), (0, 2)] {
                    let cut =
                        (p[a].abs() + p[b].abs() - (half[a] + half[b] - chamfer)) * FRAC_1_SQRT_2;
                    d = d.max(cut);
                }
                d
            }
            Primitive::Cylinder {
                radius,
                half_height,
            } => cylinder_sdf(p, radius, half_height),
            Primitive::RoundedCylinder {
                radius,
                half_height,
                rounding,
            } => cylinder_sdf(p, radius - rounding, half_height - rounding) - rounding,
            Primitive::ChamferedCylinder {
                radius,
                half_height,
                chamfer,
            } => {
                let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
                let cut = (rho + p[2].abs() - (radius + half_height - chamfer)) * FRAC_1_SQRT_2;
                cylinder_sdf(p, radius, half_height).max(cut)
            }
            Primitive::Cone {
                base_radius,
                top_radius,
                half_height,
            } => {
                let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
                let t = ((p[2] + half_height) / (2.0 * half_height)).clamp(0.0, 1.0);
                let r = base_radius + t * (top_radius - base_radius);
                let slope = (base_radius - top_radius) / (2.0 * half_height);
                let side = (rho - r) / (1.0 + slope * slope).sqrt();
                side.max(p[2].abs() - half_height)
            }
            Primitive::Prism {
                sides,
                circumradius,
                half_height,
            } => {
                let apothem = circumradius * (PI / sides as f32).cos();
                let mut d = f32::NEG_INFINITY;
                for s in 0..sides {
                    let a = TAU * (s as f32 + 0.5) / sides as f32;
                    d = d.max(p[0] * a.cos() + p[1] * a.sin() - apothem);
                }
                d.max(p[2].abs() - half_height)
            }
            Primitive::Capsule {
                radius,
                half_length,
            } => {
                let z = p[2].clamp(-half_length, half_length);
                norm([p[0], p[1], p[2] - z]) - radius
            }
            Primitive::Superquadric { radii, e1, e2 } => {
                let x = (p[0] / radii[0]).abs().powf(2.0 / e2);
                let y = (p[1] / radii[1]).abs().powf(2.0 / e2);
                let z = (p[2] / radii[2]).abs().powf(2.0 / e1);
                let f = ((x + y).powf(e2 / e1) + z).powf(e1 / 2.0);
                (f - 1.0) * radii[0].min(radii[1]).min(radii[2])
            }
        }
    }

    /// Half extents of a box (its own frame) containing the primitive.
    pub fn half_extents(&self) -> [f32; 3] {
        match *self {
            Primitive::Box { half }
            | Primitive::RoundedBox { half, .. }
            | Primitive::ChamferedBox { half, .. } => half,
            Primitive::Cylinder {
                radius,
                half_height,
            }
            | Primitive::RoundedCylinder {
                radius,
                half_height,
                ..
            }
            | Primitive::ChamferedCylinder {
                radius,
                half_height,
                ..
            }
            | Primitive::Prism {
                circumradius: radius,
                half_height,
                ..
            } => [radius, radius, half_height],
            Primitive::Cone {
                base_radius,
                top_radius,
                half_height,
            } => {
                let r = base_radius.max(top_radius);
                [r, r, half_height]
            }
            Primitive::Capsule {
                radius,
                half_length,
            } => [radius, radius, half_length + radius],
            Primitive::Superquadric { radii, .. } => radii,
        }
    }

    /// Draws a primitive of `family` (not `Union`), lengths scaled by `scale`.
    fn draw(family: Family, r: &mut Rng, scale: f32) -> Primitive {
        let mut u = |lo: f32, hi: f32| r.random_range(lo..hi) * scale;
        let frac = |r: &mut Rng, lo: f32, hi: f32| r.random_range(lo..hi);
        match family {
            Family::Box => Primitive::Box {
                half: [u(0.06, 0.25), u(0.06, 0.25), u(0.06, 0.25)],
            },
            Family::RoundedBox | Family::ChamferedBox => {
                let half = [u(0.06, 0.25), u(0.06, 0.25), u(0.06, 0.25)];
                let edge = edge(r, family, half[0].min(half[1]).min(half[2]));
                match family {
                    Family::RoundedBox => Primitive::RoundedBox { half, radius: edge },
                    _ => Primitive::ChamferedBox {
                        half,
                        chamfer: edge,
                    },
                }
            }
            Family::Cylinder => Primitive::Cylinder {
                radius: u(0.06, 0.25),
                half_height: u(0.06, 0.25),
            },
            Family::RoundedCylinder | Family::ChamferedCylinder => {
                let (radius, half_height) = (u(0.06, 0.25), u(0.06, 0.25));
                let edge = edge(r, family, radius.min(half_height));
                let (r, h) = (radius, half_height);
                match family {
                    Family::RoundedCylinder => Primitive::RoundedCylinder {
                        radius: r,
                        half_height: h,
                        rounding: edge,
                    },
                    _ => Primitive::ChamferedCylinder {
                        radius: r,
                        half_height: h,
                        chamfer: edge,
                    },
                }
            }
            Family::Cone => {
                let base_radius = u(0.08, 0.25);
                let half_height = u(0.08, 0.25);
                let top = frac(r, 0.0, 0.7);
                Primitive::Cone {
                    base_radius,
                    top_radius: top * base_radius,
                    half_height,
                }
            }
            Family::Prism => {
                let circumradius = u(0.08, 0.25);
                let half_height = u(0.05, 0.25);
                Primitive::Prism {
                    sides: r.random_range(3..=8),
                    circumradius,
                    half_height,
                }
            }
            Family::Capsule => Primitive::Capsule {
                radius: u(0.05, 0.15),
                half_length: u(0.05, 0.25),
            },
            Family::Superquadric => {
                let radii = [u(0.08, 0.25), u(0.08, 0.25), u(0.08, 0.25)];
                Primitive::Superquadric {
                    radii,
                    e1: frac(r, 0.3, 1.7),
                    e2: frac(r, 0.3, 1.7),
                }
            }
            Family::Plate => Primitive::Box {
                half: [u(0.12, 0.25), u(0.12, 0.25), u(0.02, 0.04)],
            },
            Family::Rod => Primitive::Cylinder {
                radius: u(0.02, 0.05),
                half_height: u(0.15, 0.25),
            },
            Family::Disc => Primitive::Cylinder {
                radius: u(0.12, 0.25),
                half_height: u(0.02, 0.04),
            },
            Family::Union => unreachable!("a union is not a primitive"),
        }
    }
}

/// A primitive placed in the object frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Which family the primitive came from.
    pub family: Family,
    pub primitive: Primitive,
    /// Part frame → object frame.
    pub pose: Isometry3<f32>,
}

impl Part {
    pub fn sdf(&self, p: Point) -> f32 {
        let q = self
            .pose
            .inverse_transform_point(&Point3::new(p[0], p[1], p[2]));
        self.primitive.sdf([q.x, q.y, q.z])
    }

    /// Object-frame bounding box of the part's bounding box.
    pub fn aabb(&self) -> Aabb {
        let h = self.primitive.half_extents();
        let corners: Vec<Point> = (0..8)
            .map(|c| {
                let local = Point3::new(
                    if c & 1 == 0 { -h[0] } else { h[0] },
                    if c & 2 == 0 { -h[1] } else { h[1] },
                    if c & 4 == 0 { -h[2] } else { h[2] },
                );
                let p = self.pose * local;
                [p.x, p.y, p.z]
            })
            .collect();
        Aabb::from_points(&corners).expect("eight corners")
    }
}

/// The drawn description of one object: its family and its parts.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    pub family: Family,
    pub parts: Vec<Part>,
}

impl Shape {
    /// The union's implicit function: the minimum over the parts.
    pub fn sdf(&self, p: Point) -> f32 {
        self.parts
            .iter()
            .map(|part| part.sdf(p))
            .fold(f32::INFINITY, f32::min)
    }

    /// Bounding box of all parts (object frame).
    pub fn aabb(&self) -> Aabb {
        self.parts[1..]
            .iter()
            .fold(self.parts[0].aabb(), |b, part| b.merged(&part.aabb()))
    }
}

/// The edge of a rounded (radius up to half of `size`) or chamfered (up to
/// 0.6 of it) box or cylinder, at least 0.15 of `size`; `size` is its
/// shortest half-extent.
fn edge(r: &mut Rng, family: Family, size: f32) -> f32 {
    let most: f32 = match family {
        Family::RoundedBox | Family::RoundedCylinder => 0.5,
        _ => 0.6,
    };
    r.random_range(0.15..most) * size
}

fn random_rotation(r: &mut Rng) -> UnitQuaternion<f32> {
    // Shoemake's uniform random unit quaternion.
    let (u1, u2, u3): (f32, f32, f32) = (r.random(), r.random(), r.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = nalgebra::Quaternion::new(
        b * (TAU * u3).cos(),
        a * (TAU * u2).sin(),
        a * (TAU * u2).cos(),
        b * (TAU * u3).sin(),
    );
    UnitQuaternion::from_quaternion(q)
}

/// Draws the shape of family `family` from `seed` (already specific to the
/// object and attempt); a union's parts are drawn uniformly from
/// `part_families` (the recipe's single-part families).
pub fn draw_shape(family: Family, seed: u64, part_families: &[Family]) -> Shape {
    let mut r = rng(seed);
    if family != Family::Union {
        let primitive = Primitive::draw(family, &mut r, 1.0);
        let pose = Isometry3::from_parts(Translation3::identity(), random_rotation(&mut r));
        return Shape {
            family,
            parts: vec![Part {
                family,
                primitive,
                pose,
            }],
        };
    }
    let count = r.random_range(2..=4usize);
    let mut parts: Vec<Part> = Vec::with_capacity(count);
    for i in 0..count {
        let part_family = part_families[r.random_range(0..part_families.len())];
        let scale = if i == 0 {
            1.0
        } else {
            r.random_range(0.5..1.0)
        };
        let primitive = Primitive::draw(part_family, &mut r, scale);
        let rotation = random_rotation(&mut r);
        let centre = if i == 0 {
            Vector3::zeros()
        } else {
            // A centre strictly inside a random earlier part, as far out as
            // rejection sampling finds (so the union is connected).
            let anchor = &parts[r.random_range(0..i)];
            let h = anchor.primitive.half_extents();
            let mut best = anchor.pose.translation.vector;
            for _ in 0..32 {
                let local = Point3::new(
                    r.random_range(-h[0]..h[0]),
                    r.random_range(-h[1]..h[1]),
                    r.random_range(-h[2]..h[2]),
                );
                let p = anchor.pose * local;
                if anchor.sdf([p.x, p.y, p.z]) < -0.01 {
                    best = p.coords;
                    break;
                }
            }
            best
        };
        parts.push(Part {
            family: part_family,
            primitive,
            pose: Isometry3::from_parts(Translation3::from(centre), rotation),
        });
    }
    Shape { family, parts }
}

/// The seed of attempt `attempt` of object `index` of a dataset seeded `seed`.
pub fn shape_seed(seed: u64, index: u64, attempt: u64) -> u64 {
    derive_seed_path(
        seed,
        &[activetouch_geometry::rng::streams::OBJECTS, index, attempt],
    )
}

/// The families a union's parts are drawn from: `families` without the
/// union, or [`Family::FIRST_RELEASE`] without it if that leaves none.
pub fn part_families(families: &[Family]) -> Vec<Family> {
    let without_union = |f: &[Family]| -> Vec<Family> {
        f.iter().copied().filter(|&f| f != Family::Union).collect()
    };
    let parts = without_union(families);
    if parts.is_empty() {
        without_union(Family::FIRST_RELEASE)
    } else {
        parts
    }
}

/// Picks the family of object `index`: a union with probability
/// `union_probability`, otherwise a uniform choice among `families`' primitives.
pub fn draw_family(seed: u64, families: &[Family], union_probability: f64) -> Family {
    let mut r = rng(derive_seed_path(seed, &[0x66616d696c79])); // "family"
    let primitives: Vec<Family> = families
        .iter()
        .copied()
        .filter(|f| *f != Family::Union)
        .collect();
    let allow_union = families.contains(&Family::Union);
    if primitives.is_empty() || allow_union && r.random::<f64>() < union_probability {
        return Family::Union;
    }
    primitives[r.random_range(0..primitives.len())]
}
