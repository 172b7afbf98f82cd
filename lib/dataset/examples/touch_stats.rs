//! Sensor touches against physics contacts over a recipe's first objects:
//! how many physics contacts the sensor sees, how often each finger touches
//! (share of all grasps, failed placements included) and how big the
//! patches are.
//! `touch_stats RECIPE [OBJECTS]`.
use activetouch_dataset::recipe::load_recipe;
use activetouch_geometry::MeshSource;
use activetouch_objects::ObjectCatalog;
use activetouch_rendering::renderer::DepthRenderer;
use activetouch_rendering::touch::{MAX_DEPTH, SENSING_CAMERA, in_contact};
use activetouch_simulation::actions::paper_actions;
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
    let (mut physics, mut sensor, mut both) = ([0usize; 4], [0usize; 4], [0usize; 4]);
    let mut sizes: Vec<usize> = Vec::new();
    let mut nearest: Vec<f32> = Vec::new();
    let mut grasps = 0usize;
    // Grasps whose open hand was still inside the object after the longest
    // back-off: they start penetrating, and their touches mean little.
    let mut started_inside = 0usize;
    for id in 0..count {
        let o = catalog.object(id)?;
        let mut world = GraspWorld::new(&hand, &o.mesh, &MeshSource::generated("o"), &r.grasps)?;
        for a in paper_actions() {
            let g = world.grasp(&a);
            grasps += 1;
            if g.placement.is_none() {
                continue;
            }
            if g.backoff >= r.grasps.max_backoff {
                started_inside += 1;
            }
            let depths = renderer.depths(&o.mesh, &SENSING_CAMERA, &g.sensor_poses);
            for f in 0..4 {
                let d = &depths[f].depth;
                let contact = d.iter().filter(|&&v| in_contact(v, MAX_DEPTH)).count();
                let p = g.physics_contact[f];
                physics[f] += p as usize;
                sensor[f] += (contact > 0) as usize;
                both[f] += (p && contact > 0) as usize;
                if contact > 0 {
                    sizes.push(contact);
                    nearest.push(d.iter().copied().filter(|&v| v > 0.0).fold(1.0, f32::min));
                }
            }
        }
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
