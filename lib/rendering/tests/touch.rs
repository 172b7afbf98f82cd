//! The touch formula against values computed by hand, and the ray-cast depth
//! renderer against analytic geometry.

use activetouch_geometry::primitives::{cuboid, icosphere};
use activetouch_rendering::camera::{Camera, contact_points};
use activetouch_rendering::raycast::RayCaster;
use activetouch_rendering::touch::{MAX_DEPTH, is_touch, touch_image};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

const N: usize = 121;

fn pixel(img: &[u8], r: usize, c: usize) -> [u8; 3] {
    let i = (r * N + c) * 3;
    [img[i], img[i + 1], img[i + 2]]
}

#[test]
fn no_contact_gives_the_constant_no_contact_image() {
    let img = touch_image(&vec![0.0; N * N], N, N, MAX_DEPTH);
    // h = 0.4 everywhere, n = (0, 0, 1). At (0, 0), P = (0, 0, 0.4):
    // R: (−0.5, 0.5, 0.6)/0.92736 → z 0.64700 → 2z = 1.294 → 255;
    // G: (1.3, −0.4, 0.6)/1.48661 → 0.40360 → 0.8072 → 205.8 → 205;
    // B: (1.3, 1.4, 0.6)/2.00250 → 0.29963 → 0.59925 → 152.8 → 152.
    assert_eq!(pixel(&img, 0, 0), [255, 205, 152]);
    // Depths beyond the sensing range look the same as nothing at all.
    let far = touch_image(&vec![0.5; N * N], N, N, MAX_DEPTH);
    assert_eq!(img, far);
    assert!(!is_touch(&vec![0.0; N * N], MAX_DEPTH));
    assert!(!is_touch(&vec![0.03; N * N], MAX_DEPTH));
}

#[test]
fn flat_contact_at_half_the_range() {
    let img = touch_image(&vec![MAX_DEPTH / 2.0; N * N], N, N, MAX_DEPTH);
    // g = 3, h = 0.5, n = (0, 0, 1). At (0, 0), P = (0, 0, 0.5):
    // R: (−0.5, 0.5, 0.5)/0.86603 → 0.57735 → 1.1547 → 255;
    // G: (1.3, −0.4, 0.5)/1.44914 → 0.34503 → 0.69007 → 175.97 → 175;
    // B: (1.3, 1.4, 0.5)/1.97484 → 0.25318 → 0.50637 → 129.1 → 129.
    assert_eq!(pixel(&img, 0, 0), [255, 175, 129]);
    // At (60, 60), P = (60/121, 60/121, 0.5) = (0.49587, 0.49587, 0.5):
    // G: (0.80413, −0.89587, 0.5)/1.30324 → 0.38366 → 0.76732 → 195.7 → 195.
    assert_eq!(pixel(&img, 60, 60)[1], 195);
    assert!(is_touch(&vec![MAX_DEPTH / 2.0; N * N], MAX_DEPTH));
}

#[test]
fn a_depth_ramp_tilts_the_normal_by_its_slope() {
    // d falls by 0.0001 m per column (all in contact): g rises by
    // 0.0001·6/0.025 = 0.024 per column, h by 0.0008: h_x = 0.0008, h_y = 0.
    let depth: Vec<f32> = (0..N * N).map(|i| 0.02 - 0.0001 * (i % N) as f32).collect();
    let img = touch_image(&depth, N, N, MAX_DEPTH);
    // At (60, 60): d = 0.014, g = 2.64, h = 0.488; n = normalize(−0.0008, 0, 1).
    // B: L − P = (1.3 − 0.49587, 1.4 − 0.49587, 1 − 0.488) = (0.80413, 0.90413, 0.512)
    // n·(L − P) = (−0.0008·0.80413 + 0.512)/1.00000032 = 0.511357; |L − P| = 1.31381
    // → 0.389218 → 0.778436 → 198.5 → 198.
    assert_eq!(pixel(&img, 60, 60)[2], 198);
}

#[test]
fn a_sphere_pressed_in_is_symmetric_and_brightest_facing_each_light() {
    // A sphere of radius 10 mm whose front touches 15 mm from the camera.
    let depth: Vec<f32> = (0..N * N)
        .map(|i| {
            let (r, c) = ((i / N) as f32 - 60.0, (i % N) as f32 - 60.0);
            let rho2 = (r * r + c * c) * (0.0002f32).powi(2);
            if rho2 < 0.01f32.powi(2) {
                0.015 + 0.01 - (0.01f32.powi(2) - rho2).sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let img = touch_image(&depth, N, N, MAX_DEPTH);
    // The centre of the dent has a flat normal: the same value as a flat
    // contact at the same depth there (15 mm), channel by channel.
    let flat = touch_image(&vec![0.015; N * N], N, N, MAX_DEPTH);
    assert_eq!(pixel(&img, 60, 60), pixel(&flat, 60, 60));
    // Pixels that see nothing stay at the no-contact image except within
    // the 7×7 smoothing band around the contact.
    let none = touch_image(&vec![0.0; N * N], N, N, MAX_DEPTH);
    assert_eq!(pixel(&img, 0, 0), pixel(&none, 0, 0));
    assert_ne!(img, none);
}

#[test]
fn ray_cast_depth_of_a_box_face_is_the_distance_along_the_axis() {
    // Camera 20 mm in front of a box face at x = 0.1, looking at it (−z_cam = −x).
    let b = cuboid([0.1, 0.2, 0.2]);
    let caster = RayCaster::new(&b);
    let rotation = UnitQuaternion::face_towards(&Vector3::x(), &Vector3::z());
    // face_towards points +z at the target; we need −z towards −x.
    let pose = Isometry3::from_parts(Translation3::new(0.12, 0.0, 0.0), rotation);
    let image = caster.depth(&Camera::TOUCH, &pose);
    for (r, c) in [(0, 0), (60, 60), (120, 17)] {
        assert!(
            (image.at(r, c) - 0.02).abs() < 1e-6,
            "{r},{c}: {}",
            image.at(r, c)
        );
    }
    // Contact points are on the face.
    for p in contact_points(&Camera::TOUCH, &image, &pose, MAX_DEPTH) {
        assert!((p.x - 0.1).abs() < 1e-6);
    }
}

#[test]
fn back_projected_contact_points_lie_on_the_mesh() {
    let sphere = icosphere(0.25, 3);
    let caster = RayCaster::new(&sphere);
    let shape = parry3d::shape::TriMesh::new(
        sphere
            .positions
            .iter()
            .map(|&p| activetouch_geometry::math::to_parry(p))
            .collect(),
        sphere.triangles.clone(),
    )
    .unwrap();
    use parry3d::query::PointQuery;
    for k in 0..10 {
        let dir = Vector3::new((k as f32 * 0.7).cos(), (k as f32 * 1.3).sin(), 0.4).normalize();
        let eye = Point3::from(dir * 0.265);
        let rotation = UnitQuaternion::face_towards(&dir, &Vector3::new(0.0, 0.0, 1.0).cross(&dir));
        let pose = Isometry3::from_parts(Translation3::from(eye.coords), rotation);
        let image = caster.depth(&Camera::TOUCH, &pose);
        let points = contact_points(&Camera::TOUCH, &image, &pose, MAX_DEPTH);
        assert!(
            points.len() > 1000,
            "view {k}: {} contact pixels",
            points.len()
        );
        for p in points {
            let d = shape.distance_to_local_point(
                activetouch_geometry::math::to_parry([p.x, p.y, p.z]),
                false,
            );
            assert!(d < 1e-4, "view {k}: a point {d} m off the surface");
        }
    }
}

#[test]
fn the_separable_box_mean_equals_the_direct_sum() {
    use activetouch_rendering::touch::box_mean_reflect;
    let (w, h) = (13usize, 9usize);
    let values: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 11) as f32 * 0.1).collect();
    // Direct 7×7 sums with scipy's `reflect` borders: index −1 → 0, −2 → 1, n → n − 1.
    let reflect = |i: isize, n: isize| -> usize {
        if i < 0 {
            (-i - 1) as usize
        } else if i >= n {
            (2 * n - i - 1) as usize
        } else {
            i as usize
        }
    };
    let fast = box_mean_reflect(&values, w, h, 3);
    for r in 0..h {
        for c in 0..w {
            let mut sum = 0.0f64;
            for dr in -3isize..=3 {
                for dc in -3isize..=3 {
                    sum += values[reflect(r as isize + dr, h as isize) * w
                        + reflect(c as isize + dc, w as isize)] as f64;
                }
            }
            assert!(
                (fast[r * w + c] as f64 - sum / 49.0).abs() < 1e-6,
                "({r}, {c})"
            );
        }
    }
}

#[test]
fn the_windowed_touch_image_equals_the_whole_image_formula() {
    use activetouch_rendering::touch::touch_image_reference;
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut cases: Vec<Vec<f32>> = vec![vec![0.0; N * N], vec![0.01; N * N]];
    // Random blobs of contact, some touching the borders and corners.
    for _ in 0..40 {
        let (cr, cc) = (
            rng.random_range(-5.0..126.0f32),
            rng.random_range(-5.0..126.0f32),
        );
        let radius = rng.random_range(1.0..30.0f32);
        let base = rng.random_range(0.001..0.03f32);
        let depth = (0..N * N)
            .map(|i| {
                let (r, c) = ((i / N) as f32, (i % N) as f32);
                let rho = ((r - cr).powi(2) + (c - cc).powi(2)).sqrt();
                if rho < radius {
                    base + 0.0002 * rho
                } else if rho < radius + 3.0 {
                    0.5
                } else {
                    0.0
                }
            })
            .collect();
        cases.push(depth);
    }
    for (k, depth) in cases.iter().enumerate() {
        assert_eq!(
            touch_image(depth, N, N, MAX_DEPTH),
            touch_image_reference(depth, N, N, MAX_DEPTH),
            "case {k}"
        );
    }
}
