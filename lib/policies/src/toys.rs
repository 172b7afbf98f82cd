//! CD sources for the policies' tests.

use anyhow::Result;

use crate::environment::ChamferSource;

/// Action 17 lowers the CD by 0.5, every other by 0.01, on every object.
pub struct AlwaysBest;

impl ChamferSource for AlwaysBest {
    fn chamfer(&mut self, _object: u64, actions: &[usize]) -> Result<f64> {
        Ok(1.0
            - actions
                .iter()
                .map(|&a| if a == 17 { 0.5 } else { 0.01 })
                .sum::<f64>())
    }
}

/// Each action lowers the CD by ((7a + object) mod 11) / 100: a table with
/// some structure, for determinism tests.
pub struct Scattered;

impl ChamferSource for Scattered {
    fn chamfer(&mut self, object: u64, actions: &[usize]) -> Result<f64> {
        Ok(1.0
            - actions
                .iter()
                .map(|&a| ((a as u64 * 7 + object) % 11) as f64 * 0.01)
                .sum::<f64>())
    }
}
