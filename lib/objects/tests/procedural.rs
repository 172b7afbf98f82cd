//! The procedural generator: deterministic, and every family yields valid,
//! closed, normalised meshes within the vertex budget over many seeds.

use activetouch_geometry::MeshSource;
use activetouch_objects::procedural::draw_shape;
use activetouch_objects::{Family, ProceduralSettings, generate_object, generate_object_of_family};

fn bytes(mesh: &activetouch_geometry::TriMesh) -> Vec<u8> {
    let mut out = Vec::new();
    for p in &mesh.positions {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        for i in t {
            out.extend_from_slice(&i.to_le_bytes());
        }
    }
    out
}

#[test]
fn same_seed_and_index_give_identical_bytes() {
    let settings = ProceduralSettings::default();
    for index in 0..6 {
        let a = generate_object(42, index, &settings).unwrap();
        let b = generate_object(42, index, &settings).unwrap();
        assert_eq!(bytes(&a.mesh), bytes(&b.mesh), "object {index}");
        assert_eq!(a.shape, b.shape);
    }
    let a = generate_object(42, 0, &settings).unwrap();
    let c = generate_object(43, 0, &settings).unwrap();
    assert_ne!(bytes(&a.mesh), bytes(&c.mesh));
}

#[test]
fn objects_do_not_depend_on_thread_or_order() {
    let settings = ProceduralSettings::default();
    let forward: Vec<_> = (0..4)
        .map(|i| bytes(&generate_object(7, i, &settings).unwrap().mesh))
        .collect();
    let parallel: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..4u64)
            .rev()
            .map(|i| {
                let settings = &settings;
                s.spawn(move || (i, bytes(&generate_object(7, i, settings).unwrap().mesh)))
            })
            .collect();
        let mut v: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        v.sort_by_key(|(i, _)| *i);
        v.into_iter().map(|(_, b)| b).collect()
    });
    assert_eq!(forward, parallel);
}

#[test]
fn every_family_yields_valid_closed_meshes_over_many_seeds() {
    let settings = ProceduralSettings::default();
    let seeds_per_family = 12;
    for family in Family::ALL {
        let mut vertex_counts = Vec::new();
        for index in 0..seeds_per_family {
            let o = generate_object_of_family(1000 + index, index, family, &settings)
                .unwrap_or_else(|e| panic!("{family} seed {index}: {e}"));
            let m = &o.mesh;
            let src = MeshSource::generated(format!("{family} {index}"));
            m.validate(&src).unwrap();
            assert!(m.is_closed(), "{family} {index}: {:?}", m.edge_report());
            assert_eq!(m.connected_components(), 1, "{family} {index}");
            assert!(m.signed_volume() > 0.0, "{family} {index}: inside out");
            assert!(m.vertex_count() <= settings.vertex_budget);
            let b = m.aabb().unwrap();
            assert!(
                (b.longest_side() - 1.0 / 3.1).abs() < 1e-5,
                "{family} {index}: {b:?}"
            );
            assert!(b.center().iter().all(|c| c.abs() < 1e-5));
            vertex_counts.push(m.vertex_count());
        }
        let mean = vertex_counts.iter().sum::<usize>() as f64 / vertex_counts.len() as f64;
        assert!(
            mean > 0.8 * settings.vertex_budget as f64,
            "{family}: mean {mean} vertices"
        );
        if family == Family::Union {
            let shape = draw_shape(
                family,
                5,
                &activetouch_objects::procedural::part_families(&Family::ALL),
            );
            assert!((2..=4).contains(&shape.parts.len()));
        }
    }
}

#[test]
fn families_are_mixed_in_a_dataset() {
    let settings = ProceduralSettings::default();
    let mut seen = std::collections::HashSet::new();
    for index in 0..60 {
        let family = activetouch_objects::procedural::draw_family(
            activetouch_objects::procedural::shape_seed(3, index, u64::MAX),
            &settings.families,
            settings.union_probability,
        );
        seen.insert(family);
    }
    assert!(seen.len() >= 9, "only {seen:?}");
}

/// A cylinder whose caps hold many coplanar vertices (object 815 of the
/// mid recipe's seed at 1,200 objects) once made a hull parry's polyhedron
/// refused, and stopped the grasp stage; its hull now builds (from the
/// points snapped to 10 µm) and has the cylinder's volume.
#[test]
fn a_cylinder_with_coplanar_caps_has_a_hull() {
    let settings = ProceduralSettings {
        vertex_budget: 500,
        ..ProceduralSettings::default()
    };
    let object = generate_object_of_family(2021, 815, Family::Cylinder, &settings).unwrap();
    let hull = activetouch_geometry::hull::ConvexHull::of_mesh(
        &object.mesh,
        &MeshSource::generated("object 815"),
    )
    .expect("a hull");
    let (hull_volume, volume) = (hull.mesh().signed_volume(), object.mesh.signed_volume());
    assert!(
        (hull_volume - volume).abs() < 0.01 * volume,
        "hull {hull_volume} m³, mesh {volume} m³"
    );
}

/// Every ray from outside towards an object's centre enters its hull, for
/// the families whose hulls hold many coplanar points (caps, faces): the
/// hull's planes once took slivers' NaN or flipped normals as given, and
/// every ray missed such objects (so every grasp of them failed).
#[test]
fn rays_towards_the_centre_hit_the_hull_of_flat_faced_objects() {
    use nalgebra::{Point3, Vector3};
    let settings = ProceduralSettings::default();
    let mut objects = 0;
    for family in [
        Family::Box,
        Family::Cylinder,
        Family::ChamferedCylinder,
        Family::Prism,
        Family::Disc,
        Family::Plate,
    ] {
        for index in 0..8 {
            let Ok(o) = generate_object_of_family(2021, index, family, &settings) else {
                continue;
            };
            objects += 1;
            let hull = activetouch_geometry::hull::ConvexHull::of_mesh(
                &o.mesh,
                &MeshSource::generated("o"),
            )
            .unwrap();
            for k in 0..200 {
                let z = -1.0 + 2.0 * (k as f32 + 0.5) / 200.0;
                let phi = k as f32 * 2.399_963;
                let s = (1.0 - z * z).sqrt();
                let origin = Point3::new(s * phi.cos(), s * phi.sin(), z);
                let direction: Vector3<f32> = -origin.coords;
                assert!(
                    hull.cast_ray(&origin, &direction).is_some(),
                    "{family} {index}: ray {k} misses the hull"
                );
            }
        }
    }
    assert!(objects >= 40, "{objects} objects made");
}

/// The families' names (recipes, metadata, the shards) are the snake_case
/// of their variants, and `Display` is the name.
#[test]
fn family_names_are_the_recipes_names() {
    let names: Vec<&str> = Family::ALL.iter().map(|f| f.name()).collect();
    assert_eq!(
        names,
        [
            "box",
            "rounded_box",
            "chamfered_box",
            "cylinder",
            "rounded_cylinder",
            "chamfered_cylinder",
            "cone",
            "prism",
            "capsule",
            "superquadric",
            "union",
            "plate",
            "rod",
            "disc"
        ]
    );
    assert!(Family::ALL.iter().all(|f| f.to_string() == f.name()));
}
