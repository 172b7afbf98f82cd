//! Small helpers on `[f32; 3]` points and vectors, the storage type of meshes
//! and point clouds (it maps directly onto kiddo, meshopt and GPU buffers).
//! Poses and rotations use nalgebra; see [`crate::math`].

pub type Point = [f32; 3];

#[inline]
pub fn add(a: Point, b: Point) -> Point {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub fn scale(a: Point, s: f32) -> Point {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
pub fn dot(a: Point, b: Point) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub fn cross(a: Point, b: Point) -> Point {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub fn norm(a: Point) -> f32 {
    dot(a, a).sqrt()
}

#[inline]
pub fn squared_distance(a: Point, b: Point) -> f32 {
    let d = sub(a, b);
    dot(d, d)
}

/// `a` scaled to unit length; `a` itself when its length is zero.
#[inline]
pub fn normalize(a: Point) -> Point {
    let n = norm(a);
    if n > 0.0 { scale(a, 1.0 / n) } else { a }
}
