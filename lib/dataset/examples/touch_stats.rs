//! Sensor touches against physics contacts over a recipe's first objects:
//! how many physics contacts the sensor sees, how often each finger touches
//! (share of all grasps, failed placements included), how big the patches
//! are, the share of grasps with a hand link more than 1 mm inside the
//! object (the `grasp_quality` example's measure), and the objects'
//! thinness (smallest over largest principal extent of the surface), with
//! the touches of the thin (< 0.3) and the other objects apart, and how
//! far they reach from their centre (against the 0.25 m chart sphere).
//! `touch_stats RECIPE [OBJECTS]`.
use activetouch_config::protocol::FINGER_COUNT;
use activetouch_dataset::recipe::load_recipe;
use activetouch_geometry::MeshSource;
use activetouch_geometry::actions::paper_actions;
use activetouch_geometry::extent::thinness;
use activetouch_geometry::math::to_parry;
use activetouch_geometry::sample::sample_surface;
use activetouch_objects::ObjectCatalog;
use activetouch_rendering::renderer::DepthRenderer;
use activetouch_rendering::touch::{MAX_DEPTH, SENSING_CAMERA, in_contact};
use activetouch_simulation::grasp::GraspWorld;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or("datasets/quickstart.toml".into());
    let count: u64 = args.next().map(|s| s.parse().unwrap()).unwrap_or(8);
    let recipe = load_recipe(std::path::Path::new(&path))?;
    let r = &recipe.recipe;
    let catalog = ObjectCatalog::new(&r.objects, r.seed, recipe.dir())?;
    let hand = r.hand.load(recipe.dir())?;
    let renderer = DepthRenderer::new(true);
    let (mut physics, mut sensor, mut both) = (
        [0usize; FINGER_COUNT],
        [0usize; FINGER_COUNT],
        [0usize; FINGER_COUNT],
    );
    let mut sizes: Vec<usize> = Vec::new();
    let mut nearest: Vec<f32> = Vec::new();
    let mut grasps = 0usize;
    // Grasps whose open hand was still inside the object after the longest
    // back-off: they start penetrating, and their touches mean little.
    let mut started_inside = 0usize;
    // Grasps with a link more than 1 mm inside the object.
    let mut penetrating = 0usize;
    // Grasps whose approach line missed the hull, by object.
    let mut missed: std::collections::BTreeMap<String, usize> = Default::default();
    // Grasps by the open pose they started from (0: the open pose; k: fallback k).
    let mut open_poses: std::collections::BTreeMap<usize, usize> = Default::default();
    let mut by_link: std::collections::BTreeMap<String, usize> = Default::default();
    // The farthest vertex from the object's centre, per object (metres).
    let mut reach: Vec<f32> = Vec::new();
    // (thinness, touches, grasps) per object.
    let mut objects: Vec<(f32, usize, usize)> = Vec::new();
    for id in 0..count {
        let o = catalog.object(id)?;
        let surface = sample_surface(&o.mesh, 4000, id);
        let thin = thinness(&surface);
        reach.push(
            o.mesh
                .positions
                .iter()
                .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
                .fold(0.0f32, f32::max),
        );
        let (mut object_touches, mut object_grasps) = (0usize, 0usize);
        let shape = parry3d::shape::TriMesh::new(
            o.mesh.positions.iter().map(|&p| to_parry(p)).collect(),
            o.mesh.triangles.clone(),
        )?;
        let mut world = GraspWorld::new(&hand, &o.mesh, &MeshSource::generated("o"), &r.grasps)?;
        for a in paper_actions() {
            let g = world.grasp(&a);
            grasps += 1;
            object_grasps += 1;
            if g.placement.is_none() {
                *missed
                    .entry(format!("{} {}", id, o.describe()))
                    .or_insert(0usize) += 1;
                continue;
            }
            let mut depth = 0.0f32;
            let names = world.group_names();
            for (group, inside) in world.link_penetrations(&shape) {
                if inside > 1e-3 {
                    *by_link.entry(names[group].to_string()).or_insert(0usize) += 1;
                }
                depth = depth.max(inside);
            }
            penetrating += (depth > 1e-3) as usize;
            if g.backoff >= r.grasps.max_backoff {
                started_inside += 1;
            }
            *open_poses.entry(g.open_pose).or_insert(0usize) += 1;
            let depths = renderer.depths(&o.mesh, &SENSING_CAMERA, &g.sensor_poses);
            for f in 0..FINGER_COUNT {
                let d = &depths[f].depth;
                let contact = d.iter().filter(|&&v| in_contact(v, MAX_DEPTH)).count();
                let p = g.physics_contact[f];
                physics[f] += p as usize;
                sensor[f] += (contact > 0) as usize;
                object_touches += (contact > 0) as usize;
                both[f] += (p && contact > 0) as usize;
                if contact > 0 {
                    sizes.push(contact);
                    nearest.push(d.iter().copied().filter(|&v| v > 0.0).fold(1.0, f32::min));
                }
            }
        }
        objects.push((thin, object_touches, object_grasps));
    }
    let pct = sensor.map(|t| 100.0 * t as f64 / grasps.max(1) as f64);
    println!(
        "sensor touches per finger over {grasps} grasps: index {:.1}%, middle {:.1}%, ring {:.1}%, thumb {:.1}%; {:.2} touches per grasp",
        pct[0],
        pct[1],
        pct[2],
        pct[3],
        sensor.iter().sum::<usize>() as f64 / grasps.max(1) as f64
    );
    println!(
        "grasps whose open hand started inside the object (back-off at its maximum): {started_inside}"
    );
    println!(
        "grasps with a hand link more than 1 mm inside the object: {penetrating} of {grasps} ({:.1}%)",
        100.0 * penetrating as f64 / grasps.max(1) as f64
    );
    println!("  links more than 1 mm inside, by the hand's rigid groups: {by_link:?}");
    println!(
        "grasps whose approach line missed the hull: {} on {} objects {missed:?}",
        missed.values().sum::<usize>(),
        missed.len()
    );
    println!(
        "grasps by the open pose they started from (0: the open pose, k: fallback k): {open_poses:?}"
    );
    let edges = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0001];
    let histogram: Vec<String> = edges
        .windows(2)
        .map(|w| {
            let n = objects.iter().filter(|o| o.0 >= w[0] && o.0 < w[1]).count();
            format!("{:.1}–{:.1}: {n}", w[0], w[1].min(1.0))
        })
        .collect();
    println!(
        "thinness (smallest / largest principal extent) of the objects: {}",
        histogram.join(", ")
    );
    reach.sort_by(f32::total_cmp);
    println!(
        "farthest vertex from the centre: median {:.3} m, largest {:.3} m; {} of {} objects within the 0.25 m chart sphere",
        reach.get(reach.len() / 2).unwrap_or(&0.0),
        reach.last().unwrap_or(&0.0),
        reach.iter().filter(|&&r| r <= 0.25).count(),
        reach.len()
    );
    for (name, thin) in [("thin (< 0.3)", true), ("the others", false)] {
        let part: Vec<_> = objects.iter().filter(|o| (o.0 < 0.3) == thin).collect();
        let (t, g) = part.iter().fold((0, 0), |(t, g), o| (t + o.1, g + o.2));
        println!(
            "  {name}: {} objects, {:.2} touches per grasp",
            part.len(),
            t as f64 / g.max(1) as f64
        );
    }
    sizes.sort();
    nearest.sort_by(f32::total_cmp);
    let q = |v: &[usize], p: f64| v.get((v.len() as f64 * p) as usize).copied().unwrap_or(0);
    println!(
        "per finger (index, middle, ring, thumb): physics contacts {physics:?}, sensor touches {sensor:?}, both {both:?}"
    );
    println!(
        "contact pixels per touch: quartiles {} / {} / {}, max {}; nearest depth median {:.1} mm",
        q(&sizes, 0.25),
        q(&sizes, 0.5),
        q(&sizes, 0.75),
        sizes.last().unwrap_or(&0),
        nearest.get(nearest.len() / 2).unwrap_or(&0.0) * 1e3
    );
    Ok(())
}
