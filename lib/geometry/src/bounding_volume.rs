//! Axis-aligned bounding boxes.

use crate::point::Point;

/// An axis-aligned box (metres, in the frame of the points it bounds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: Point,
    pub max: Point,
}

impl Aabb {
    /// The smallest box holding every point; `None` when there are none.
    pub fn from_points(points: &[Point]) -> Option<Aabb> {
        let first = *points.first()?;
        let mut b = Aabb {
            min: first,
            max: first,
        };
        for p in points {
            b = b.merged_with_point(*p);
        }
        Some(b)
    }

    /// The smallest box holding this one and `p`.
    pub fn merged_with_point(&self, p: Point) -> Aabb {
        Aabb {
            min: [0, 1, 2].map(|k| self.min[k].min(p[k])),
            max: [0, 1, 2].map(|k| self.max[k].max(p[k])),
        }
    }

    /// The smallest box holding both boxes.
    pub fn merged(&self, other: &Aabb) -> Aabb {
        self.merged_with_point(other.min)
            .merged_with_point(other.max)
    }

    pub fn center(&self) -> Point {
        [0, 1, 2].map(|k| 0.5 * (self.min[k] + self.max[k]))
    }

    pub fn extents(&self) -> Point {
        [0, 1, 2].map(|k| self.max[k] - self.min[k])
    }

    /// Length of the longest side.
    pub fn longest_side(&self) -> f32 {
        let e = self.extents();
        e[0].max(e[1]).max(e[2])
    }

    pub fn diagonal(&self) -> f32 {
        crate::point::norm(self.extents())
    }
}
