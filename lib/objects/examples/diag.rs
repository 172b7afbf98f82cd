//! Failure reasons and timing of the generator's first draws, and the
//! simplification error: `cargo run --release -p activetouch-objects --example diag`.
use activetouch_geometry::MeshSource;
use activetouch_geometry::chamfer::{EvaluationProtocol, compare_meshes};
use activetouch_objects::ProceduralSettings;
use activetouch_objects::generate::{finish_mesh, mesh_shape};
use activetouch_objects::procedural::{draw_family, draw_shape, shape_seed};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

fn main() {
    let s = ProceduralSettings::default();
    let count: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(300);
    let mut outcomes: BTreeMap<String, usize> = BTreeMap::new();
    let (mut t_mesh, mut t_finish) = (Duration::ZERO, Duration::ZERO);
    let mut cd = Vec::new();
    for index in 0..count {
        let family = draw_family(
            shape_seed(1, index, u64::MAX),
            &s.families,
            s.union_probability,
        );
        let shape = draw_shape(
            family,
            shape_seed(1, index, 0),
            &activetouch_objects::procedural::part_families(&s.families),
        );
        let t = Instant::now();
        let raw = mesh_shape(&shape, s.grid_resolution);
        t_mesh += t.elapsed();
        let t = Instant::now();
        let finished = finish_mesh(
            &raw,
            s.vertex_budget,
            s.longest_side,
            &MeshSource::generated("diag"),
        );
        t_finish += t.elapsed();
        let key = match finished {
            Ok(m) if m.connected_components() == 1 => {
                if index % 10 == 0 {
                    // Simplification error: raw (normalised the same way) vs finished.
                    let (raw_n, _) = activetouch_geometry::normalize::normalize(&raw);
                    let p = EvaluationProtocol {
                        points: 10_000,
                        samplings: 1,
                        ..Default::default()
                    };
                    cd.push(compare_meshes(&m, &raw_n, &p, 0).chamfer);
                }
                "ok".to_string()
            }
            Ok(m) => format!("{family}: {} components", m.connected_components()),
            Err(e) => format!("{family}: {}", e.problem),
        };
        *outcomes.entry(key).or_default() += 1;
    }
    println!("outcomes of the first draw of {count} objects: {outcomes:?}");
    println!(
        "per object: marching tetrahedra {:.1} ms, simplify+normalise+checks {:.1} ms",
        t_mesh.as_secs_f64() * 1e3 / count as f64,
        t_finish.as_secs_f64() * 1e3 / count as f64
    );
    let mean = cd.iter().sum::<f64>() / cd.len().max(1) as f64;
    println!(
        "Chamfer (m²) simplified vs raw, mean of {}: {mean:.3e}",
        cd.len()
    );
}
