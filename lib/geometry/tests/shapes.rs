//! Sampling, normalisation, simplification and convex hulls.

use activetouch_geometry::MeshSource;
use activetouch_geometry::hull::ConvexHull;
use activetouch_geometry::normalize::normalize;
use activetouch_geometry::point::{dot, norm};
use activetouch_geometry::primitives::{cuboid, icosphere};
use activetouch_geometry::sample::sample_surface;
use activetouch_geometry::simplify::simplify_to_vertex_budget;
use nalgebra::{Point3, Vector3};

#[test]
fn samples_lie_on_the_surface_and_are_area_weighted() {
    // A 2 × 1 × 1 box: the two 2×1 faces at z = ±0.5 hold 4/10 of the area.
    let b = cuboid([1.0, 0.5, 0.5]);
    let pts = sample_surface(&b, 20_000, 3);
    assert_eq!(pts.len(), 20_000);
    let on_z = pts
        .iter()
        .filter(|p| (p[2].abs() - 0.5).abs() < 1e-6)
        .count();
    let share = on_z as f64 / pts.len() as f64;
    assert!((share - 0.4).abs() < 0.015, "share on z faces {share}");
    for p in &pts {
        let on_face = (p[0].abs() - 1.0).abs() < 1e-5
            || (p[1].abs() - 0.5).abs() < 1e-5
            || (p[2].abs() - 0.5).abs() < 1e-5;
        assert!(
            on_face
                && p[0].abs() <= 1.0 + 1e-5
                && p[1].abs() <= 0.5 + 1e-5
                && p[2].abs() <= 0.5 + 1e-5
        );
    }
}

#[test]
fn sampling_is_reproducible_from_the_seed() {
    let s = icosphere(0.25, 2);
    assert_eq!(sample_surface(&s, 1000, 7), sample_surface(&s, 1000, 7));
    assert_ne!(sample_surface(&s, 1000, 7), sample_surface(&s, 1000, 8));
}

#[test]
fn simplification_keeps_the_mesh_closed_and_within_budget() {
    let dense = icosphere(0.25, 5); // 10,242 vertices
    let src = MeshSource::generated("icosphere");
    for budget in [500usize, 200, 50, 12] {
        let s = simplify_to_vertex_budget(&dense, budget, &src).unwrap();
        assert!(
            s.vertex_count() <= budget,
            "{} > {budget}",
            s.vertex_count()
        );
        assert!(
            s.vertex_count() >= budget * 8 / 10,
            "only {} of {budget}",
            s.vertex_count()
        );
        assert!(s.is_closed(), "budget {budget}: {:?}", s.edge_report());
        s.validate(&src).unwrap();
        // Still a sphere: every vertex near radius 0.25, volume close.
        for p in &s.positions {
            assert!((norm(*p) - 0.25).abs() < 0.02);
        }
    }
    let small = icosphere(0.25, 1);
    assert_eq!(simplify_to_vertex_budget(&small, 500, &src).unwrap(), small);
}

#[test]
fn normalised_meshes_have_longest_side_half_a_metre() {
    let mut b = cuboid([3.0, 1.0, 2.0]);
    b.map_positions(|p| [p[0] + 10.0, p[1] - 4.0, p[2]]);
    let (n, _) = normalize(&b);
    let aabb = n.aabb().unwrap();
    assert!((aabb.longest_side() - 0.5).abs() < 1e-6);
    assert!(aabb.center().iter().all(|c| c.abs() < 1e-6));
}

#[test]
fn rays_towards_the_centre_hit_the_hull_with_its_face_normal() {
    let src = MeshSource::generated("box");
    let b = cuboid([0.25, 0.1, 0.15]);
    let hull = ConvexHull::of_mesh(&b, &src).unwrap();
    assert!(hull.mesh().is_closed());
    // From +x: hits x = 0.25 with normal +x.
    let hit = hull
        .cast_ray(&Point3::new(1.0, 0.0, 0.0), &Vector3::new(-1.0, 0.0, 0.0))
        .unwrap();
    assert!((hit.distance - 0.75).abs() < 1e-6);
    assert!((hit.normal.into_inner() - Vector3::x()).norm() < 1e-6);
    // Many directions: the hit is on the hull, the normal is the plane's.
    for k in 0..200 {
        let z = -1.0 + 2.0 * (k as f32 + 0.5) / 200.0;
        let phi = k as f32 * 2.399_963;
        let s = (1.0 - z * z).sqrt();
        let origin = Point3::new(s * phi.cos(), s * phi.sin(), z);
        let h = hull
            .cast_ray(&origin, &(-origin.coords))
            .expect("a ray at the centre hits");
        let p = [h.point.x, h.point.y, h.point.z];
        let n = [h.normal.x, h.normal.y, h.normal.z];
        // On the box surface, and the normal is an axis whose face holds p.
        let axis = (0..3)
            .find(|&i| n[i].abs() > 0.999)
            .expect("axis-aligned normal");
        let half = [0.25, 0.1, 0.15][axis];
        assert!(
            (p[axis] - half * n[axis].signum()).abs() < 1e-5,
            "{p:?} {n:?}"
        );
        // Entering: the normal faces the ray's origin.
        assert!(dot(n, [origin.x - p[0], origin.y - p[1], origin.z - p[2]]) > 0.0);
    }
    // A ray pointing away misses; a ray from inside has no entry.
    assert!(
        hull.cast_ray(&Point3::new(1.0, 0.0, 0.0), &Vector3::x())
            .is_none()
    );
    assert!(hull.cast_ray(&Point3::origin(), &Vector3::x()).is_none());
}

#[test]
fn hull_of_a_sphere_agrees_with_parry_ray_casts() {
    use parry3d::query::{Ray, RayCast};
    let s = icosphere(0.25, 2);
    let hull = ConvexHull::of_mesh(&s, &MeshSource::generated("sphere")).unwrap();
    for k in 0..100 {
        let z = -1.0 + 2.0 * (k as f32 + 0.5) / 100.0;
        let phi = k as f32 * 2.399_963;
        let r = (1.0 - z * z).sqrt();
        let o = Point3::new(r * phi.cos(), r * phi.sin(), z);
        let ours = hull.cast_ray(&o, &(-o.coords)).unwrap();
        let ray = Ray::new(
            parry3d::math::Vector::new(o.x, o.y, o.z),
            parry3d::math::Vector::new(-o.x, -o.y, -o.z),
        );
        let theirs = hull
            .polyhedron()
            .cast_local_ray_and_get_normal(&ray, 10.0, true)
            .unwrap();
        assert!((ours.distance - theirs.time_of_impact).abs() < 1e-4);
        let n = theirs.normal;
        // parry reports an interpolated normal where the ray meets an edge
        // (feature Unknown); ours is always the entered face's.
        let dotn = ours.normal.dot(&Vector3::new(n.x, n.y, n.z));
        let on_face = matches!(theirs.feature, parry3d::shape::FeatureId::Face(_));
        assert!(
            dotn > if on_face { 0.9999 } else { 0.99 },
            "ray {k}: {dotn}"
        );
    }
}

#[test]
fn padded_area_cdf_accumulates_the_areas() {
    use activetouch_geometry::sample::padded_area_cdf;
    // A right triangle of legs 1 and 2 (area 1), a collapsed one (area 0)
    // and a unit one (area 0.5), against their hand-computed areas.
    let cdf = padded_area_cdf([
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]],
        [[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]],
        [[0.0, 0.0, 5.0], [0.0, 1.0, 5.0], [0.0, 0.0, 6.0]],
    ]);
    let expected = [1.0 + 1e-12, 1.0 + 2e-12, 1.5 + 3e-12];
    for (c, e) in cdf.iter().zip(expected) {
        assert!((c - e).abs() < 1e-15, "{cdf:?}");
    }
    assert!(cdf[1] > cdf[0], "a collapsed triangle keeps a chance");
    assert!(padded_area_cdf([]).is_empty());
}
