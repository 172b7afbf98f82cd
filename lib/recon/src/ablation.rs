//! Diagnostics of the reconstruction model (issue 19's ablations): what
//! fills the touch slots, and which objects pick the best epoch.
//!
//! Neither is part of the paper's method. They exist to tell a training
//! budget limit from an architectural one: if the model cannot fit even
//! its own training objects from clean ground-truth support points, no
//! better touch chart will help it.

use serde::{Deserialize, Serialize};

use super::data::{ACTIONS, ObjectData, SlotChart};
use super::graph::SLOT_VERTICES;
use super::layers::MASK_TOUCH;
use super::sphere::fibonacci_points;
use activetouch_config::protocol::FINGER_COUNT;

/// What fills the slot of finger k in action a.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SlotSource {
    /// The touch CNN's charts (the `touch-charts` stage), the paper's method.
    #[default]
    TouchCharts,
    /// An oracle: every slot is a touch, a flat 5 × 5 chart (4 mm pitch,
    /// in the plane normal to d) centred on the ground-truth point that is
    /// farthest along a fixed unit direction d, one of 4 × 50 directions
    /// of a Fibonacci lattice (index 4a + k). It is a clean, strong shape
    /// code: 20 support points of the object after 5 grasps.
    GroundTruthSupport,
}

/// The `[ablation]` table of a reconstruction config.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReconAblation {
    pub slots: SlotSource,
    /// Validate (and keep the best epoch) on the training objects, not the
    /// validation split: a memorisation test.
    pub validate_on_training: bool,
    /// n > 0: every training and validation instance of an object takes
    /// the same first n actions of one seeded order (the memorisation test
    /// with fixed grasps); 0 = the paper's random count and order per
    /// epoch. The test evaluation is unchanged.
    pub fixed_actions: usize,
}

impl activetouch_config::Validate for ReconAblation {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.between(
            "fixed_actions",
            self.fixed_actions,
            0,
            activetouch_config::protocol::BUDGET,
        );
    }
}

/// Pitch of the oracle's chart grid (metres).
const SUPPORT_PITCH: f32 = 0.004;

/// Replaces every slot chart of `object` as `source` says.
pub fn apply_slot_source(object: &mut ObjectData, source: SlotSource, fingers: &[usize]) {
    match source {
        SlotSource::TouchCharts => {}
        SlotSource::GroundTruthSupport => {
            let directions = fibonacci_points(FINGER_COUNT * ACTIONS);
            for (a, per_finger) in object.charts.iter_mut().enumerate() {
                for (slot, &finger) in per_finger.iter_mut().zip(fingers) {
                    let d = directions[FINGER_COUNT * a + finger];
                    *slot = support_chart(&object.ground_truth, d);
                }
            }
        }
    }
}

/// The flat chart at the support point of `cloud` along unit `d`.
fn support_chart(cloud: &[[f32; 3]], d: [f32; 3]) -> SlotChart {
    let dot = |p: &[f32; 3]| p[0] * d[0] + p[1] * d[1] + p[2] * d[2];
    let centre = cloud
        .iter()
        .copied()
        .max_by(|a, b| dot(a).total_cmp(&dot(b)))
        .unwrap_or([0.0; 3]);
    // An orthonormal pair spanning the plane normal to d.
    let helper = if d[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let normalise = |v: [f32; 3]| {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    };
    let u = normalise(cross(d, helper));
    let w = cross(d, u);
    let side = (SLOT_VERTICES as f64).sqrt() as usize;
    let half = (side as f32 - 1.0) / 2.0;
    let vertices = (0..SLOT_VERTICES)
        .map(|i| {
            let (s, t) = ((i % side) as f32 - half, (i / side) as f32 - half);
            [0, 1, 2].map(|c| centre[c] + SUPPORT_PITCH * (s * u[c] + t * w[c]))
        })
        .collect();
    SlotChart {
        class: MASK_TOUCH,
        vertices,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a cube's corners the support chart sits on the farthest corner,
    /// flat and normal to the direction.
    #[test]
    fn the_support_chart_is_centred_on_the_farthest_point() {
        let cloud: Vec<[f32; 3]> = (0..8)
            .map(|i| [0, 1, 2].map(|c| if i >> c & 1 == 1 { 0.1 } else { -0.1 }))
            .collect();
        let d = {
            let v = [0.3f32, 0.5, 0.8];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / n)
        };
        let chart = support_chart(&cloud, d);
        assert_eq!(chart.class, MASK_TOUCH);
        let mean = [0, 1, 2].map(|c| chart.vertices.iter().map(|v| v[c]).sum::<f32>() / 25.0);
        for c in 0..3 {
            assert!((mean[c] - 0.1).abs() < 1e-6, "{mean:?}");
        }
        for v in &chart.vertices {
            let along: f32 = (0..3).map(|c| (v[c] - 0.1) * d[c]).sum();
            assert!(along.abs() < 1e-6);
        }
    }
}
