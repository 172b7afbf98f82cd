use super::*;
use crate::data::SlotChart;
use crate::layers::MASK_NO_TOUCH;
use crate::model::{Setting, setting_graph_with};
use activetouch_geometry::primitives::{cuboid, icosphere};
use activetouch_geometry::sample::sample_surface;

/// An object with `truth` as its ground truth and one action whose first
/// slot holds `touched` (as a touch) and whose second a no-touch chart.
fn object(id: u64, truth: Vec<Point>, touched: Vec<Point>) -> ObjectData {
    ObjectData {
        id,
        ground_truth: truth,
        image: None,
        camera: None,
        charts: vec![vec![
            SlotChart {
                class: MASK_TOUCH,
                vertices: touched,
            },
            SlotChart {
                class: MASK_NO_TOUCH,
                vertices: vec![[9.0, 9.0, 9.0]; 25],
            },
        ]],
    }
}

fn config() -> ReconConfig {
    ReconConfig {
        eval_points: 3000,
        eval_samplings: 1,
        ..ReconConfig::default()
    }
}

/// The hull of touches at a box's 8 corners is the box: its CD against
/// the box's own surface is the sampling noise's, far below a sphere's
/// through the same corners; a no-touch chart adds nothing, and no touch
/// gives no hull.
#[test]
fn the_hull_of_a_boxs_corners_is_the_box() {
    let box_mesh = cuboid([0.1, 0.05, 0.02]);
    let truth = sample_surface(&box_mesh, 20_000, 1);
    let corners: Vec<Point> = box_mesh.positions.clone();
    assert_eq!(corners.len(), 8);
    let o = object(1, truth.clone(), corners);
    assert_eq!(
        touched_points(&o, &[0]).len(),
        8,
        "the no-touch chart is left out"
    );
    let hull = convex_hull_chamfer(&o, &[0], &config(), 5).unwrap();
    let ball = mesh_chamfer(&icosphere(0.113, 3), &truth, &config(), 5);
    assert!(hull < 2e-5, "hull CD {hull}");
    assert!(hull < ball / 20.0, "hull {hull} ball {ball}");
    // No touch, no hull.
    let none = object(2, truth, Vec::new());
    assert_eq!(convex_hull_chamfer(&none, &[0], &config(), 5), None);
}

/// Touches on a box retrieve the box, not the ball, among training shapes;
/// its CD is then the sampling noise's.
#[test]
fn touches_retrieve_the_training_shape_they_lie_on() {
    let box_mesh = cuboid([0.1, 0.03, 0.03]);
    let ball = icosphere(0.06, 3);
    let training = vec![
        object(10, sample_surface(&ball, 5000, 2), Vec::new()),
        object(11, sample_surface(&box_mesh, 5000, 3), Vec::new()),
    ];
    let shapes = TrainingShapes::new(&training);
    assert_eq!(shapes.len(), 2);
    let test = object(
        20,
        sample_surface(&box_mesh, 5000, 4),
        sample_surface(&box_mesh, 40, 5),
    );
    assert_eq!(nearest_training_shape(&shapes, &test, &[0]), Some(11));
    let cd = nearest_training_shape_chamfer(&shapes, &test, &[0], &config(), 6).unwrap();
    assert!(cd < 2e-5, "retrieved CD {cd}");
    let none = object(21, test.ground_truth.clone(), Vec::new());
    assert_eq!(nearest_training_shape(&shapes, &none, &[0]), None);
}

/// The sphere fitted to a box takes its shape: the CD falls by more than
/// 20× from the sphere's, and the fit is deterministic.
#[test]
fn the_direct_fit_takes_the_objects_shape() {
    let graph = setting_graph_with(Setting::TG, 0.16);
    let truth = sample_surface(&cuboid([0.12, 0.04, 0.02]), 20_000, 7);
    let sphere = TriMesh::new(
        graph.initial[..graph.vision_vertices].to_vec(),
        graph.faces[..graph.vision_faces].to_vec(),
    );
    let fit = DirectFit {
        steps: 300,
        ..DirectFit::default()
    };
    let fitted = direct_fit(&graph, &truth, fit, 8);
    let before = mesh_chamfer(&sphere, &truth, &config(), 9);
    let after = mesh_chamfer(&fitted, &truth, &config(), 9);
    assert!(after < before / 20.0, "before {before}, after {after}");
    assert_eq!(
        fitted.positions,
        direct_fit(&graph, &truth, fit, 8).positions
    );
}
