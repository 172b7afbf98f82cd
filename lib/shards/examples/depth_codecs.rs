//! The stored depth code's alternatives, measured on a dataset's touches:
//! bytes per touch and encode and decode microseconds per touch of a 16-bit
//! PNG with each row filter and deflate level, and of zstd over the raw
//! samples; then, for the stored choice (Sub, level 4), the inflate alone
//! with png's decoder (fdeflate) and with zlib-rs, so the rest of a PNG
//! decode (unfiltering, row handling, checksums) is the difference. Each
//! time is the best of [`PASSES`] passes over the touches, since a shared
//! VM's speed drifts within a run.
//!
//!     cargo run --release -p activetouch-shards --example depth_codecs -- DATASET [TOUCHES]

use std::path::PathBuf;
use std::time::Instant;

use activetouch_shards::Dataset;
use activetouch_shards::foxglove_convert::depth_of_png_image;
use activetouch_shards::schema::Outcome;
use foxglove::messages::CompressedImage;

/// Passes over the touches per timing; the fastest counts.
const PASSES: usize = 3;

/// Microseconds per item of the fastest of [`PASSES`] runs of `work` over
/// `items` items.
fn best_micros(items: usize, mut work: impl FnMut()) -> f64 {
    (0..PASSES)
        .map(|_| {
            let start = Instant::now();
            work();
            start.elapsed().as_secs_f64() / items as f64 * 1e6
        })
        .fold(f64::INFINITY, f64::min)
}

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

/// The zlib stream of a PNG: its IDAT chunks' data, concatenated.
fn zlib_stream(png: &[u8]) -> Vec<u8> {
    let (mut at, mut stream) = (8, Vec::new());
    while at + 12 <= png.len() {
        let length = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
        if &png[at + 4..at + 8] == b"IDAT" {
            stream.extend_from_slice(&png[at + 8..at + 8 + length]);
        }
        at += 12 + length;
    }
    stream
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(&args[1]);
    let wanted: usize = args.get(2).map_or(500, |n| n.parse().unwrap());
    let dataset = Dataset::open(&dir).unwrap();
    let mut depths = Vec::new();
    'objects: for id in 0..dataset.manifest().identity.objects {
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
            let mut encoded = Vec::new();
            let encode = best_micros(depths.len(), || {
                encoded = depths
                    .iter()
                    .map(|d| png(&d.micrometres, filter, compression))
                    .collect();
            });
            let bytes: usize = encoded.iter().map(Vec::len).sum();
            let images: Vec<CompressedImage> = encoded
                .iter()
                .map(|e| CompressedImage {
                    timestamp: None,
                    frame_id: String::new(),
                    data: e.clone().into(),
                    format: "png".into(),
                })
                .collect();
            let decode = best_micros(depths.len(), || {
                for image in &images {
                    std::hint::black_box(depth_of_png_image(image, 121, 121).unwrap());
                }
            });
            println!(
                "png {name:>8} {level:>8}: {:7.0} bytes/touch, encode {encode:6.1} µs, decode {decode:5.1} µs",
                bytes as f64 / n
            );
        }
    }
    for level in [3, 19] {
        let mut encoded = Vec::new();
        let encode = best_micros(depths.len(), || {
            encoded = depths
                .iter()
                .map(|d| {
                    let raw: Vec<u8> = d.micrometres.iter().flat_map(|v| v.to_le_bytes()).collect();
                    zstd::bulk::compress(&raw, level).unwrap()
                })
                .collect();
        });
        let bytes: usize = encoded.iter().map(Vec::len).sum();
        let decode = best_micros(depths.len(), || {
            for e in &encoded {
                std::hint::black_box(zstd::bulk::decompress(e, 121 * 121 * 2).unwrap());
            }
        });
        println!(
            "raw u16 + zstd {level:>2}: {:7.0} bytes/touch, encode {encode:6.1} µs, decode {decode:5.1} µs",
            bytes as f64 / n
        );
    }
    // The stored choice's inflate alone, by two decoders.
    let streams: Vec<Vec<u8>> = depths
        .iter()
        .map(|d| zlib_stream(&png(&d.micrometres, F::Sub, C::Level(4))))
        .collect();
    let fdeflate = best_micros(depths.len(), || {
        for s in &streams {
            std::hint::black_box(fdeflate::decompress_to_vec(s).unwrap());
        }
    });
    let zlib_rs = best_micros(depths.len(), || {
        for s in &streams {
            let mut out = Vec::with_capacity(121 * (1 + 121 * 2));
            flate2::Decompress::new(true)
                .decompress_vec(s, &mut out, flate2::FlushDecompress::Finish)
                .unwrap();
            std::hint::black_box(out);
        }
    });
    println!("png sub 4, inflate alone: fdeflate {fdeflate:5.1} µs, zlib-rs {zlib_rs:5.1} µs");
}
