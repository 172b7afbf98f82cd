//! The CPU rasteriser against the ray caster (one ray per pixel centre) on
//! the 200 touch-sensor views of a procedural object's 50 grasps: the same
//! contact pixels but for a few on silhouettes, and the same depths (but
//! for a few where the view grazes the surface).

use activetouch_objects::{ProceduralSettings, generate_object};
use activetouch_rendering::raster::Rasteriser;
use activetouch_rendering::raycast::RayCaster;
use activetouch_rendering::touch::{MAX_DEPTH, SENSING_CAMERA, in_contact};
use activetouch_simulation::grasp::GraspWorld;
use activetouch_simulation::hand::HandModel;

#[test]
fn the_rasteriser_sees_what_the_ray_caster_sees() {
    let hand = HandModel::allegro_right().unwrap();
    let (mut views, mut pixels, mut contact, mut differ) = (0, 0usize, 0usize, 0usize);
    // Contact pixels whose depths differ by more than 2 µm.
    let mut far = 0usize;
    let mut worst = 0.0f32;
    for id in [1, 4] {
        let o = generate_object(2021, id, &ProceduralSettings::default()).unwrap();
        let poses = GraspWorld::default_sensor_views(&hand, &o.mesh, "o").unwrap();
        let (caster, raster) = (RayCaster::new(&o.mesh), Rasteriser::new(&o.mesh));
        for pose in &poses {
            let (a, b) = (
                caster.depth(&SENSING_CAMERA, pose),
                raster.depth(&SENSING_CAMERA, pose),
            );
            views += 1;
            let mut view_differ = 0;
            for (&x, &y) in a.depth.iter().zip(&b.depth) {
                pixels += 1;
                let (cx, cy) = (in_contact(x, MAX_DEPTH), in_contact(y, MAX_DEPTH));
                contact += usize::from(cx);
                if cx != cy {
                    view_differ += 1;
                } else if cx {
                    worst = worst.max((x - y).abs());
                    far += usize::from((x - y).abs() > 2e-6);
                }
            }
            assert!(
                view_differ <= 30,
                "a view differs in {view_differ} contact pixels"
            );
            differ += view_differ;
        }
    }
    println!(
        "{views} views, {contact} of {pixels} pixels in contact, {differ} differ in contact, \
         {far} depths more than 2 µm apart, all within {worst:e} m"
    );
    assert!(
        contact > 100_000,
        "too few contact pixels to compare: {contact}"
    );
    assert!(
        (differ as f64) < 1e-3 * contact as f64,
        "{differ} of {contact} contact pixels differ"
    );
    // Where a view grazes the surface the depth changes by millimetres
    // across a pixel and f32 interpolation differs from the exact hit by
    // up to 15 µm (13 of 3.9 million pixels on these objects).
    assert!(
        (far as f64) < 1e-5 * contact as f64,
        "{far} of {contact} depths more than 2 µm apart"
    );
    assert!(worst < 3e-5, "depths differ by up to {worst} m");
}
