//! The touch readings of grasp records: every sensor pose of a batch of
//! grasps rendered in one submission, and each finger's outcome set from its
//! sensor (the physics contact stays in the record as a diagnostic).

use activetouch_config::protocol::FINGER_COUNT;
use activetouch_geometry::TriMesh;
use activetouch_rendering::renderer::{DepthRenderer, TouchReading, read_touches};
use activetouch_simulation::grasp::GraspRecord;

/// Renders the 4 sensors of every record with a placement (one batch) and
/// sets each record's finger outcomes from them. Returns the readings in
/// record order, fingers in the order index, middle, ring, thumb.
pub fn sense_grasps(
    renderer: &DepthRenderer,
    mesh: &TriMesh,
    records: &mut [GraspRecord],
) -> Vec<[TouchReading; FINGER_COUNT]> {
    let poses: Vec<_> = records
        .iter()
        .filter(|r| r.placement.is_some())
        .flat_map(|r| r.sensor_poses)
        .collect();
    let mut rendered = read_touches(renderer, mesh, &poses).into_iter();
    records
        .iter_mut()
        .map(|record| {
            if record.placement.is_none() {
                return std::array::from_fn(|f| TouchReading::no_contact(record.sensor_poses[f]));
            }
            let readings: [TouchReading; FINGER_COUNT] =
                std::array::from_fn(|_| rendered.next().expect("one reading per sensor pose"));
            record.set_sensor_touches(readings.each_ref().map(|r| r.touch()));
            readings
        })
        .collect()
}
