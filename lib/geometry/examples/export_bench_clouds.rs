//! Writes the clouds of `benches/chamfer.rs` as raw little-endian f32 triples,
//! for `benches/chamfer_scipy.py`.
use activetouch_geometry::primitives::icosphere;
use activetouch_geometry::sample::sample_surface;

fn main() {
    let dir = std::path::PathBuf::from(
        std::env::args()
            .nth(1)
            .expect("usage: export_bench_clouds DIR"),
    );
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, pts: &[[f32; 3]]| {
        let bytes: Vec<u8> = pts.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
        std::fs::write(dir.join(format!("{name}.f32")), bytes).unwrap();
    };
    write("a", &sample_surface(&icosphere(0.25, 4), 30_000, 1));
    for (name, radius) in [
        ("same_surface", 0.25f32),
        ("gap_5mm", 0.245),
        ("gap_3cm", 0.22),
    ] {
        write(name, &sample_surface(&icosphere(radius, 4), 30_000, 2));
    }
}
