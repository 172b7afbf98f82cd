//! The stored depth code's alternatives, measured on a dataset's touches:
//! bytes per touch and decode microseconds per touch of a 16-bit PNG with
//! each row filter and deflate level, and of zstd over the raw samples.
//!
//!     cargo run --release -p activetouch-shards --example depth_codecs -- DATASET [TOUCHES]

use std::path::PathBuf;
use std::time::Instant;

use activetouch_shards::Dataset;
use activetouch_shards::foxglove_convert::depth_of_png_image;
use activetouch_shards::schema::Outcome;
use foxglove::messages::CompressedImage;

fn png(samples: &[u16], filter: png::Filter, compression: png::DeflateCompression) -> Vec<u8> {
    let mut out = Vec::new();
    let mut e = png::Encoder::new(&mut out, 121, 121);
    e.set_color(png::ColorType::Grayscale);
    e.set_depth(png::BitDepth::Sixteen);
    e.set_deflate_compression(compression);
    e.set_filter(filter);
    let bytes: Vec<u8> = samples.iter().flat_map(|v| v.to_be_bytes()).collect();
    let mut w = e.write_header().unwrap();
    w.write_image_data(&bytes).unwrap();
    drop(w);
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(&args[1]);
    let wanted: usize = args.get(2).map_or(500, |n| n.parse().unwrap());
    let dataset = Dataset::open(&dir).unwrap();
    let mut depths = Vec::new();
    'objects: for id in 0..dataset.manifest().objects {
        for a in 0..50 {
            let g = dataset.grasp(id, a).unwrap();
            for (f, finger) in g.fingers.iter().enumerate() {
                if finger.outcome() == Outcome::Touch {
                    depths.push(dataset.touch_depth(id, a, f).unwrap().unwrap().0);
                    if depths.len() == wanted {
                        break 'objects;
                    }
                }
            }
        }
    }
    let n = depths.len() as f64;
    println!("{} touches of {}", depths.len(), dir.display());
    use png::{DeflateCompression as C, Filter as F};
    for (name, filter) in [
        ("none", F::NoFilter),
        ("sub", F::Sub),
        ("up", F::Up),
        ("avg", F::Avg),
        ("paeth", F::Paeth),
        ("adaptive", F::Adaptive),
    ] {
        for (level, compression) in [
            ("fdeflate", C::FdeflateUltraFast),
            ("1", C::Level(1)),
            ("2", C::Level(2)),
            ("3", C::Level(3)),
            ("4", C::Level(4)),
            ("6", C::Level(6)),
            ("9", C::Level(9)),
        ] {
            let start = Instant::now();
            let encoded: Vec<Vec<u8>> = depths
                .iter()
                .map(|d| png(&d.micrometres, filter, compression))
                .collect();
            let encode = start.elapsed().as_secs_f64() / n * 1e6;
            let bytes: usize = encoded.iter().map(Vec::len).sum();
            let start = Instant::now();
            for e in &encoded {
                let image = CompressedImage {
                    timestamp: None,
                    frame_id: String::new(),
                    data: e.clone().into(),
                    format: "png".into(),
                };
                std::hint::black_box(depth_of_png_image(&image, 121, 121).unwrap());
            }
            println!(
                "png {name:>8} {level:>8}: {:7.0} bytes/touch, encode {encode:6.1} µs, decode {:5.1} µs",
                bytes as f64 / n,
                start.elapsed().as_secs_f64() / n * 1e6
            );
        }
    }
    for level in [3, 19] {
        let start = Instant::now();
        let encoded: Vec<Vec<u8>> = depths
            .iter()
            .map(|d| {
                let raw: Vec<u8> = d.micrometres.iter().flat_map(|v| v.to_le_bytes()).collect();
                zstd::bulk::compress(&raw, level).unwrap()
            })
            .collect();
        let encode = start.elapsed().as_secs_f64() / n * 1e6;
        let bytes: usize = encoded.iter().map(Vec::len).sum();
        let start = Instant::now();
        for e in &encoded {
            std::hint::black_box(zstd::bulk::decompress(e, 121 * 121 * 2).unwrap());
        }
        println!(
            "raw u16 + zstd {level:>2}: {:7.0} bytes/touch, encode {encode:6.1} µs, decode {:5.1} µs",
            bytes as f64 / n,
            start.elapsed().as_secs_f64() / n * 1e6
        );
    }
}
