//! Chamfer distance and F1 against independent truth: brute force, analytic
//! spheres, identities.

use std::f32::consts::TAU;

use activetouch_geometry::chamfer::{
    EvaluationProtocol, chamfer_distance, chamfer_distance_brute_force, compare_meshes, f1_score,
};
use activetouch_geometry::primitives::icosphere;
use activetouch_geometry::rng::rng;
use rand::RngExt;

fn random_cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut r = rng(seed);
    (0..n)
        .map(|_| {
            [
                r.random_range(-0.25..0.25),
                r.random_range(-0.25..0.25),
                r.random_range(-0.25..0.25),
            ]
        })
        .collect()
}

/// Uniform points on a sphere of `radius` (Archimedes: z uniform, angle uniform).
fn sphere_cloud(radius: f32, n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut r = rng(seed);
    (0..n)
        .map(|_| {
            let z: f32 = r.random_range(-1.0..1.0);
            let phi: f32 = r.random_range(0.0..TAU);
            let s = (1.0 - z * z).sqrt();
            [radius * s * phi.cos(), radius * s * phi.sin(), radius * z]
        })
        .collect()
}

#[test]
fn kd_tree_chamfer_equals_brute_force_on_random_sets() {
    for (seed, (na, nb)) in [
        (1u64, (500, 700)),
        (2, (1000, 300)),
        (3, (1, 50)),
        (4, (2000, 2000)),
    ] {
        let a = random_cloud(na, seed);
        let b = random_cloud(nb, seed + 100);
        let fast = chamfer_distance(&a, &b);
        let brute = chamfer_distance_brute_force(&a, &b);
        assert!(
            (fast - brute).abs() <= 1e-6 * brute.max(1e-12),
            "seed {seed}: kd {fast} vs brute {brute}"
        );
    }
}

#[test]
fn chamfer_of_a_set_with_itself_is_zero() {
    let a = random_cloud(3000, 9);
    assert_eq!(chamfer_distance(&a, &a), 0.0);
}

#[test]
fn chamfer_is_symmetric() {
    let a = random_cloud(1500, 10);
    let b = random_cloud(900, 11);
    assert_eq!(chamfer_distance(&a, &b), chamfer_distance(&b, &a));
}

#[test]
fn concentric_spheres_give_twice_the_squared_radius_gap() {
    let (r1, r2) = (0.25f32, 0.2f32);
    let a = sphere_cloud(r1, 30_000, 21);
    let b = sphere_cloud(r2, 30_000, 22);
    let cd = chamfer_distance(&a, &b);
    let expected = 2.0 * ((r1 - r2) as f64).powi(2);
    // Sampling adds the tangential nearest-neighbour offset, about 1e-5 m² here.
    assert!(
        (cd - expected).abs() / expected < 0.01,
        "CD {cd} vs 2(r1-r2)^2 = {expected}"
    );
    assert!(cd >= expected * 0.999, "sampling can only add distance");
}

#[test]
fn f1_of_identical_sets_is_one_and_of_far_sets_zero() {
    let a = random_cloud(2000, 30);
    let f = f1_score(&a, &a, 0.001);
    assert_eq!((f.precision, f.recall, f.f1), (1.0, 1.0, 1.0));
    let far: Vec<_> = a.iter().map(|p| [p[0] + 10.0, p[1], p[2]]).collect();
    assert_eq!(f1_score(&far, &a, 0.01).f1, 0.0);
}

#[test]
fn f1_counts_points_within_the_threshold() {
    // Ground truth: 4 points; prediction: 2 of them exactly, 2 shifted by 2 cm.
    let gt = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    let pred = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.02, 0.0],
        [0.0, 0.0, 1.02],
    ];
    let f = f1_score(&pred, &gt, 0.01);
    assert_eq!((f.precision, f.recall), (0.5, 0.5));
    assert_eq!(f1_score(&pred, &gt, 0.03).f1, 1.0);
}

#[test]
fn evaluation_protocol_of_a_mesh_with_itself_is_near_zero_and_f1_near_one() {
    let s = icosphere(0.25, 3);
    let c = compare_meshes(&s, &s, &EvaluationProtocol::default(), 5);
    // Two independent 30k samplings of the same surface: only sampling noise.
    assert!(c.chamfer < 5e-5, "{c:?}");
    assert!(c.f1_tau > 0.99 && c.f1_2tau > 0.999, "{c:?}");
    let smaller = icosphere(0.2, 3);
    let d = compare_meshes(&smaller, &s, &EvaluationProtocol::default(), 5);
    let expected = 2.0 * 0.05f64.powi(2);
    assert!((d.chamfer - expected).abs() / expected < 0.05, "{d:?}");
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let a = random_cloud(20_000, 40);
    let b = random_cloud(20_000, 41);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let x = one.install(|| chamfer_distance(&a, &b));
    let y = two.install(|| chamfer_distance(&a, &b));
    assert_eq!(x.to_bits(), y.to_bits());
}

#[test]
fn the_papers_percentage_is_the_mean_of_per_object_ratios() {
    use activetouch_geometry::chamfer::{mean_percent_of_initial, percent_of_mean_initial};
    // Object a halves its CD; object b, with three times a's CD, keeps it.
    let curves = vec![vec![1.0, 0.5], vec![3.0, 3.0]];
    assert_eq!(mean_percent_of_initial(&curves), [100.0, 75.0]);
    assert_eq!(percent_of_mean_initial(&curves), [100.0, 87.5]);
    // An object without a positive initial CD is left out.
    let with_zero = vec![vec![1.0, 0.5], vec![0.0, 0.0]];
    assert_eq!(mean_percent_of_initial(&with_zero), [100.0, 50.0]);
    assert!(mean_percent_of_initial(&[]).is_empty());
}
