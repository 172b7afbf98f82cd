//! The action space: points on the unit sphere around the object by
//! Deserno's regular placement (assets/paper.md §1). For N = 50 it gives 6
//! rings (θ = 15°, 45°, …, 165°) of 3, 9, 13, 13, 9, 3 points. Action `k`
//! approaches the object along −p_k.

use nalgebra::{Unit, Vector3};

use activetouch_config::protocol::ACTIONS;

/// One action: a point on the unit sphere (object frame, metres from the
/// object's centre) and where it sits in Deserno's rings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    pub index: usize,
    /// Unit vector from the object centre to the action point.
    pub direction: Unit<Vector3<f32>>,
    /// Polar angle θ (radians from +z).
    pub polar: f32,
    /// Azimuth φ (radians from +x towards +y).
    pub azimuth: f32,
    /// Ring number (0 = nearest +z).
    pub ring: usize,
}

impl Action {
    /// Unit tangent of increasing polar angle at the action point (towards
    /// −z along the meridian): the hand's fingers point along it.
    pub fn meridian_tangent(&self) -> Vector3<f32> {
        let (st, ct) = self.polar.sin_cos();
        let (sp, cp) = self.azimuth.sin_cos();
        Vector3::new(ct * cp, ct * sp, -st)
    }
}

/// Why an action set could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActionError {
    #[error(
        "Deserno's placement for {requested} points produced {produced}; the action count must give exactly itself (50 does)"
    )]
    CountMismatch { requested: usize, produced: usize },
}

/// Deserno's regular placement of `count` points, failing when the
/// construction does not give exactly `count`.
pub fn deserno_actions(count: usize) -> Result<Vec<Action>, ActionError> {
    let n = count as f64;
    let a = 4.0 * std::f64::consts::PI / n;
    let d = a.sqrt();
    let m_theta = (std::f64::consts::PI / d).round() as usize;
    let d_theta = std::f64::consts::PI / m_theta as f64;
    let d_phi = a / d_theta;
    let mut actions = Vec::with_capacity(count);
    for ring in 0..m_theta {
        let theta = std::f64::consts::PI * (ring as f64 + 0.5) / m_theta as f64;
        let m_phi = (2.0 * std::f64::consts::PI * theta.sin() / d_phi).round() as usize;
        for j in 0..m_phi {
            let phi = 2.0 * std::f64::consts::PI * j as f64 / m_phi as f64;
            let p = Vector3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            actions.push(Action {
                index: actions.len(),
                direction: Unit::new_normalize(p.cast::<f32>()),
                polar: theta as f32,
                azimuth: phi as f32,
                ring,
            });
        }
    }
    if actions.len() != count {
        return Err(ActionError::CountMismatch {
            requested: count,
            produced: actions.len(),
        });
    }
    Ok(actions)
}

/// The paper's 50 actions.
pub fn paper_actions() -> Vec<Action> {
    deserno_actions(ACTIONS).expect("Deserno's placement gives exactly 50 points for 50")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifty_actions_in_rings_of_3_9_13_13_9_3() {
        let actions = paper_actions();
        let mut rings = vec![0; 6];
        for a in &actions {
            rings[a.ring] += 1;
            assert!((a.direction.norm() - 1.0).abs() < 1e-6);
        }
        assert_eq!(rings, vec![3, 9, 13, 13, 9, 3]);
        let thetas: Vec<f32> = (0..6)
            .map(|r| {
                actions
                    .iter()
                    .find(|a| a.ring == r)
                    .unwrap()
                    .polar
                    .to_degrees()
            })
            .collect();
        for (t, expected) in thetas.iter().zip([15.0, 45.0, 75.0, 105.0, 135.0, 165.0]) {
            assert!((t - expected).abs() < 1e-4, "{t} vs {expected}");
        }
        for a in &actions {
            assert!(a.meridian_tangent().dot(&a.direction).abs() < 1e-6);
        }
    }

    #[test]
    fn counts_that_do_not_come_out_exactly_fail_loudly() {
        // Deserno's construction gives 50 for 50 but not every count.
        let bad = (10..80).find(|&n| deserno_actions(n).is_err()).unwrap();
        let e = deserno_actions(bad).unwrap_err();
        assert!(e.to_string().contains(&bad.to_string()));
    }
}
