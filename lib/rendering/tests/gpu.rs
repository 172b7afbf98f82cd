//! The wgpu depth renderer against the ray-cast renderer (its independent
//! reference) on many random sensor poses around generated objects. They
//! need a Vulkan adapter (on a CPU machine Mesa's lavapipe, from
//! `mesa-vulkan-drivers`), so they are `#[ignore]`d: a plain `cargo test`
//! says they were skipped, and `.ci/run` installs the driver and runs them
//! with `--include-ignored`, where a missing adapter fails them.

use activetouch_geometry::rng::rng;
use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_rendering::camera::Camera;
use activetouch_rendering::gpu::GpuRenderer;
use activetouch_rendering::raycast::RayCaster;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::RngExt;

const NEEDS_VULKAN: &str = "needs a Vulkan adapter (lavapipe: apt-get install mesa-vulkan-drivers; .ci/run runs these tests with --include-ignored)";

fn renderer() -> GpuRenderer {
    match GpuRenderer::new() {
        Ok(r) => {
            eprintln!("wgpu adapter: {}", r.adapter);
            r
        }
        Err(e) => panic!("no Vulkan adapter ({e}): {NEEDS_VULKAN}"),
    }
}

/// Sensor-like poses: a point on the surface, the camera 3–30 mm out along
/// the triangle's normal, looking back at it, with a random roll.
fn sensor_poses(
    mesh: &activetouch_geometry::TriMesh,
    count: usize,
    seed: u64,
) -> Vec<Isometry3<f32>> {
    let mut r = rng(seed);
    (0..count)
        .map(|_| {
            let t = r.random_range(0..mesh.triangle_count());
            let [a, b, c] = mesh
                .triangle_corners(t)
                .map(|v| Vector3::new(v[0], v[1], v[2]));
            let n = (b - a).cross(&(c - a)).normalize();
            let centre = (a + b + c) / 3.0;
            let eye = centre + n * r.random_range(0.003..0.03);
            let up = n
                .cross(&Vector3::new(
                    r.random::<f32>() - 0.5,
                    r.random::<f32>() - 0.5,
                    r.random::<f32>() - 0.5,
                ))
                .normalize();
            // face_towards puts +z along the first argument: the camera looks along −z = −n.
            let rotation = UnitQuaternion::face_towards(&n, &up);
            Isometry3::from_parts(Translation3::from(eye), rotation)
        })
        .collect()
}

#[test]
#[ignore = "needs a Vulkan adapter (lavapipe); .ci/run runs it"]
fn wgpu_depth_agrees_with_ray_casting() {
    depth_agrees(&Camera::TOUCH, 1.0 / 3.0);
}

/// The far plane cut to the sensing range, as touch readings render (and
/// the per-view triangle culling that makes cheap).
#[test]
#[ignore = "needs a Vulkan adapter (lavapipe); .ci/run runs it"]
fn wgpu_depth_agrees_with_ray_casting_at_the_sensing_range() {
    depth_agrees(&activetouch_rendering::touch::SENSING_CAMERA, 0.05);
}

fn depth_agrees(camera: &Camera, min_hit_share: f64) {
    let gpu = renderer();
    let camera = *camera;
    let (mut pixels, mut disagree, mut worst, mut both) = (0usize, 0usize, 0f32, 0usize);
    // Pixels both renderers hit whose depths differ by more than 10 µm.
    let mut far = 0usize;
    for index in 0..4 {
        let o = generate_object(99, index, &ProceduralSettings::default()).unwrap();
        let poses = sensor_poses(&o.mesh, 50, index);
        let gpu_images = gpu.depths(&o.mesh, &camera, &poses);
        let caster = RayCaster::new(&o.mesh);
        for (pose, g) in poses.iter().zip(&gpu_images) {
            let c = caster.depth(&camera, pose);
            for (a, b) in g.depth.iter().zip(&c.depth) {
                pixels += 1;
                match (*a > 0.0, *b > 0.0) {
                    (true, true) => {
                        both += 1;
                        far += usize::from((a - b).abs() > 10e-6);
                        worst = worst.max((a - b).abs())
                    }
                    (false, false) => {}
                    _ => disagree += 1,
                }
            }
        }
    }
    let share = disagree as f64 / pixels as f64;
    eprintln!(
        "{pixels} pixels: hit/miss disagreement {:.4} %, {far} of {both} depths more than 10 µm apart, \
         worst depth difference {:.2} µm",
        share * 100.0,
        worst * 1e6
    );
    assert!(
        both as f64 > pixels as f64 * min_hit_share,
        "only {both} of {pixels} pixels hit: the views miss the objects"
    );
    assert!(share < 0.005, "hit/miss disagreement {share}");
    // A pixel on a crease seen edge-on can take the other triangle in one
    // renderer than in the other (one of 2.9 million pixels, 83 µm, on the
    // default object mix with its thin families).
    assert!(
        (far as f64) < 1e-5 * both as f64,
        "{far} of {both} depths more than 10 µm apart"
    );
    assert!(worst < 5e-4, "depth difference {worst} m");
}

#[test]
#[ignore = "needs a Vulkan adapter (lavapipe); .ci/run runs it"]
fn vision_image_shows_the_object_and_its_silhouette_matches_ray_casting() {
    use activetouch_rendering::vision::VisionSetup;
    let gpu = renderer();
    let setup = VisionSetup::default();
    for index in 0..4 {
        let o = generate_object(7, index, &ProceduralSettings::default()).unwrap();
        let color = [0.8, 0.4, 0.2];
        let g = gpu.vision(&o.mesh, &setup, color);
        let c = RayCaster::new(&o.mesh).vision(&setup, color);
        let (w, h) = (g.width, g.height);
        let mut object = 0;
        let mut differ = 0;
        let (mut rmin, mut rmax, mut cmin, mut cmax) = (usize::MAX, 0, usize::MAX, 0);
        for r in 0..h {
            for col in 0..w {
                if g.is_object(r, col) {
                    object += 1;
                    rmin = rmin.min(r);
                    rmax = rmax.max(r);
                    cmin = cmin.min(col);
                    cmax = cmax.max(col);
                }
                if g.is_object(r, col) != c.is_object(r, col) {
                    differ += 1;
                }
            }
        }
        // In the frame: the camera looks at the object's centre, so the
        // image centre shows the object, and it covers a sizeable share.
        // (At assets/paper.md §6's 0.42 m and 60° a 0.5 m object may overflow the frame.)
        assert!(
            g.is_object(h / 2, w / 2),
            "object {index}: not at the image centre"
        );
        assert!(object > w * h / 20, "object {index}: only {object} pixels");
        assert!(rmax > rmin && cmax > cmin);
        let share = differ as f64 / (w * h) as f64;
        eprintln!(
            "object {index}: {object} object pixels, silhouettes differ on {:.3} %",
            share * 100.0
        );
        assert!(
            share < 0.01,
            "object {index}: silhouettes differ on {share}"
        );
    }
}
