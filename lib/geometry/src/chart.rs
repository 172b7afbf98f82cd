//! The touch chart (assets/paper.md §4): 25 vertices on a 5 × 5 grid, 4.36 mm apart
//! (≈ 1.74 cm square), 32 triangles, in the sensor frame. The touch CNN
//! predicts offsets of these vertices from the template; the sensor pose
//! moves the chart to the object frame.

/// Vertices per side.
pub const SIDE: usize = 5;
/// Vertices of a chart.
pub const VERTICES: usize = SIDE * SIDE;
/// Grid spacing (metres).
pub const SPACING: f32 = 0.00436;
/// Depth of the template in front of the sensor camera (metres, along its
/// −z): the median depth of a contact's nearest pixel on the quickstart
/// objects is 17.5 mm.
pub const TEMPLATE_DEPTH: f32 = 0.0175;
/// Index of the centre vertex.
pub const CENTRE: usize = 12;

/// The template's vertices (sensor frame, metres), row-major, row 0 at the
/// top of the image (+y).
pub fn template() -> [[f32; 3]; VERTICES] {
    let mut v = [[0.0; 3]; VERTICES];
    for r in 0..SIDE {
        for c in 0..SIDE {
            v[r * SIDE + c] = [
                (c as f32 - 2.0) * SPACING,
                (2.0 - r as f32) * SPACING,
                -TEMPLATE_DEPTH,
            ];
        }
    }
    v
}

/// The 32 triangles (two per grid square), counter-clockwise seen from the
/// camera.
pub fn triangles() -> Vec<[usize; 3]> {
    let mut t = Vec::with_capacity(32);
    for r in 0..SIDE - 1 {
        for c in 0..SIDE - 1 {
            let (a, b, d, e) = (
                r * SIDE + c,
                r * SIDE + c + 1,
                (r + 1) * SIDE + c,
                (r + 1) * SIDE + c + 1,
            );
            t.push([a, d, b]);
            t.push([b, d, e]);
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_template_is_a_5_by_5_grid_of_32_triangles() {
        let v = template();
        assert_eq!(v.len(), 25);
        assert_eq!(triangles().len(), 32);
        assert_eq!(v[CENTRE], [0.0, 0.0, -TEMPLATE_DEPTH]);
        let side = v[4][0] - v[0][0];
        assert!((side - 0.01744).abs() < 1e-5, "{side}");
        // Every triangle has area spacing²/2.
        for t in triangles() {
            let [a, b, c] = t.map(|i| v[i]);
            let u = [b[0] - a[0], b[1] - a[1]];
            let w = [c[0] - a[0], c[1] - a[1]];
            let area = (u[0] * w[1] - u[1] * w[0]) / 2.0;
            assert!((area.abs() - SPACING * SPACING / 2.0).abs() < 1e-9);
        }
    }
}
