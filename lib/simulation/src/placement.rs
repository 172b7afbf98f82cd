//! Hand placement for an action (appendix A.1, assets/paper.md §2): the line
//! from the action point (radius 1 around the object centre) towards the
//! centre meets the object's convex hull first at `x` with outward normal
//! `n`; the hand is oriented with its palm tangent there (palm facing −n),
//! fingers along the action's meridian tangent, and placed so the middle
//! fingertip's sensor plus an offset in the palm's plane (`aim`, none by
//! default, as the release) sits at `x + standoff·n`.

use activetouch_geometry::hull::ConvexHull;
use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

use crate::hand::{HandModel, MIDDLE_FINGER};
use activetouch_geometry::actions::Action;

/// The middle fingertip sensor's plane's distance from the surface at the
/// hit point before any back-off (metres): the release's 13 mm.
pub const DEFAULT_STANDOFF: f32 = 0.013;

/// The point of the open hand put over the hit point, from the middle
/// fingertip's sensor in the palm's plane (hand frame y towards the thumb,
/// z along the fingers; metres): none, the middle fingertip itself (the
/// release). A recipe can aim between the fingertips and a spread thumb
/// instead; `docs/src/guides/hand.md` has the measured
/// touch rates of both.
pub const DEFAULT_AIM: [f32; 2] = [0.0, 0.0];

/// Where the hand goes for one action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// First hit of the approach line on the convex hull (object frame).
    pub hit_point: Point3<f32>,
    /// Outward normal of the hull face hit (object frame).
    pub hit_normal: Unit<Vector3<f32>>,
    /// Hand frame → object frame.
    pub base_pose: Isometry3<f32>,
}

impl Placement {
    /// The palm's normal (the side the fingers flex towards, +x of the hand
    /// frame) in the object frame: −n by construction.
    pub fn palm_normal(&self) -> Vector3<f32> {
        self.base_pose.rotation * Vector3::x()
    }
}

/// The hand's orientation in the object frame: +x (palm normal) along −n,
/// +z (the fingers) along `fingers` projected on the tangent plane.
fn palm_rotation(n: &Unit<Vector3<f32>>, fingers: &Vector3<f32>) -> UnitQuaternion<f32> {
    let x = -n.into_inner();
    let mut z = fingers - x * fingers.dot(&x);
    if z.norm() < 1e-3 {
        // The tangent is (almost) the normal: any perpendicular direction.
        let other = if x.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        z = other - x * other.dot(&x);
    }
    let z = z.normalize();
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// Places the hand for `action`, or `None` when the approach line misses the
/// hull (the grasp then fails: every finger reports "no intersection").
/// `aim` shifts the point of the hand put over the hit point from the
/// middle fingertip's sensor, in the palm's plane (hand frame y and z,
/// metres); the palm's distance from the surface is unchanged.
pub fn place_hand(
    hand: &HandModel,
    hull: &ConvexHull,
    action: &Action,
    standoff: f32,
    aim: [f32; 2],
) -> Option<Placement> {
    let start = Point3::from(action.direction.into_inner());
    let hit = hull.cast_ray(&start, &(-action.direction.into_inner()))?;
    let rotation = palm_rotation(&hit.normal, &action.meridian_tangent());
    let sensor_in_hand = hand.sensor_poses(&hand.open_angles())[MIDDLE_FINGER]
        .translation
        .vector
        + Vector3::new(0.0, aim[0], aim[1]);
    let target = hit.point + hit.normal.into_inner() * standoff;
    let translation = target.coords - rotation * sensor_in_hand;
    Some(Placement {
        hit_point: hit.point,
        hit_normal: hit.normal,
        base_pose: Isometry3::from_parts(Translation3::from(translation), rotation),
    })
}
