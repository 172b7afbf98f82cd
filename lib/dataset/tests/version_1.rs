//! Datasets of format version 1 (touch images and local points stored, no
//! depth codes) still read: a generated version 2 dataset rewritten as
//! version 1 from what the reader derives gives the same touches, by
//! random access and streamed.

use activetouch_config::protocol::Split;
use activetouch_dataset::recipe::load_recipe;
use activetouch_dataset::stages::generate::{GenerateOptions, generate};
use activetouch_shards::foxglove_convert::{point_cloud, rgb8_image};
use activetouch_shards::layout::{frame, key_of_time, topic};
use activetouch_shards::manifest::{Manifest, file_sha256};
use activetouch_shards::reader::ShardReader;
use activetouch_shards::schema::GraspOutcome;
use activetouch_shards::writer::McapFile;
use activetouch_shards::{Dataset, Stage};
use foxglove::messages::{FrameTransforms, RawImage};
use prost::Message;

#[test]
fn a_version_1_dataset_reads_as_it_was_written() {
    let tmp = tempfile::tempdir().unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/v1.toml");
    let out = tmp.path().join("ds");
    generate(
        &load_recipe(&path).unwrap(),
        &GenerateOptions::everything(out.clone()),
    )
    .unwrap();
    let v2 = Dataset::open(&out).unwrap();
    let expected: Vec<_> = (0..2)
        .flat_map(|id| (0..50).flat_map(move |a| (0..4).map(move |f| (id, a, f))))
        .map(|(id, a, f)| v2.touch(id, a, f).unwrap())
        .collect();
    assert!(expected.iter().any(|t| !t.local_points.is_empty()));

    // The grasps shard rewritten in version 1's layout.
    let mut manifest = Manifest::load(&out).unwrap();
    let entry = manifest.stages.get_mut(Stage::Grasps.name()).unwrap();
    let entry = &mut entry[0];
    let shard_path = out.join(&entry.file);
    let reader = ShardReader::open(&shard_path).unwrap();
    let v1_path = tmp.path().join("v1.mcap");
    let mut file = McapFile::create_with_chunk_size(&v1_path, 1).unwrap();
    for m in reader.messages() {
        let m = m.unwrap();
        match m.topic.as_str() {
            topic::GRASP_OUTCOME => {
                let o = GraspOutcome::decode(m.data.as_slice()).unwrap();
                file.write(&m.topic, m.log_time, &o).unwrap();
            }
            topic::TF => {
                let tf = FrameTransforms::decode(m.data.as_slice()).unwrap();
                file.write(&m.topic, m.log_time, &tf).unwrap();
            }
            topic::NO_CONTACT_IMAGE => {
                let image = RawImage::decode(m.data.as_slice()).unwrap();
                file.write(&m.topic, m.log_time, &image).unwrap();
            }
            depth => {
                let f = (0..4).find(|&f| topic::touch_depth(f) == depth).unwrap();
                let (object, action) = key_of_time(m.log_time);
                let t = v2.touch(object, action.unwrap(), f).unwrap();
                let sensor = frame::sensor(f);
                file.write(
                    &topic::touch_image(f),
                    m.log_time,
                    &rgb8_image(&t.image, 121, 121, &sensor, m.log_time),
                )
                .unwrap();
                file.write(
                    &topic::touch_points(f),
                    m.log_time,
                    &point_cloud(&t.local_points, frame::OBJECT, m.log_time),
                )
                .unwrap();
            }
        }
    }
    let counts = file.counts().clone();
    file.finish().unwrap();
    drop(reader);
    std::fs::rename(&v1_path, &shard_path).unwrap();
    let (sha256, bytes) = file_sha256(&shard_path).unwrap();
    (entry.sha256, entry.bytes, entry.messages) = (sha256, bytes, counts);
    manifest.format_version = 1;
    manifest.save(&out).unwrap();

    let v1 = Dataset::open(&out).unwrap();
    assert_eq!(v1.manifest().format_version, 1);
    for t in &expected {
        assert_eq!(&v1.touch(t.object_id, t.action, t.finger).unwrap(), t);
    }
    let mut streamed: Vec<_> = [Split::ReconstructionTrain, Split::Test]
        .iter()
        .flat_map(|s| {
            v1.touches(*s)
                .unwrap()
                .map(|t| t.unwrap())
                .collect::<Vec<_>>()
        })
        .collect();
    streamed.sort_by_key(|t| (t.object_id, t.action, t.finger));
    assert_eq!(streamed, expected);
    assert!(
        v1.touch_depth(0, 0, 0).is_err(),
        "version 1 stores no depth codes"
    );
}
