//! The cloud pipeline end to end on full-size synthetic Stretch frames: rendering, both image
//! layouts, cropping, pooling, both streams, and A-PointNet's sampling on the result.

use saner_shared::camera::{DepthRange, ImageOrientation, to_base_frame, unproject};
use saner_shared::cloud::PointKind;
use saner_shared::pipeline::{CloudPipeline, FrameRole, PrismPose};
use saner_shared::rng::Rng;
use saner_shared::sampling::{FpsStart, furthest_point_sampling, radius_query, sample_count};
use saner_shared::synthetic::{Moment, SyntheticKitchen};

#[test]
fn portrait_and_sensor_layouts_give_the_same_base_frame_cloud() {
    let kitchen = SyntheticKitchen::new(4);
    let mut clouds = Vec::new();
    for orientation in [ImageOrientation::Sensor, ImageOrientation::RotatedClockwise] {
        let f = kitchen.render(Moment::Now, orientation);
        let image = f.image().unwrap();
        let mut points = unproject(&image, &f.intrinsics, DepthRange::default());
        to_base_frame(&mut points.camera_points, &f.base_from_camera);
        let mut keyed: Vec<([u32; 3], [u8; 3])> = points
            .camera_points
            .iter()
            .zip(&points.colors)
            .map(|(p, c)| (p.map(f32::to_bits), *c))
            .collect();
        keyed.sort_unstable();
        clouds.push(keyed);
    }
    assert!(clouds[0].len() > 50_000, "{} points within 1 m", clouds[0].len());
    assert_eq!(clouds[0], clouds[1]);
}

#[test]
fn a_step_of_the_kitchen_through_both_streams_and_sampling() {
    let kitchen = SyntheticKitchen::new(5);
    let pipeline = CloudPipeline::default();
    let mut rng = Rng::seed_from_u64(5);
    let mut frame_cloud = |moment, role| {
        let f = kitchen.render(moment, ImageOrientation::RotatedClockwise);
        let image = f.image().unwrap();
        let (cloud, report) = pipeline
            .frame_cloud(&image, &f.intrinsics, &f.base_from_camera, role, &mut rng)
            .unwrap();
        assert!(
            report.pooled < report.in_range / 2,
            "pooling must thin a 1 m crop: {report:?}"
        );
        (cloud, f)
    };
    let (context, start) = frame_cloud(Moment::Start, FrameRole::Context);
    let (current, now) = frame_cloud(Moment::Now, FrameRole::Current);

    // Everything kept lies within 1 m of the camera along its axis.
    let camera = now.base_from_camera;
    for p in current.positions() {
        let local = camera.inverse_transform_point(&(*p).into());
        assert!(local.z > 0.0 && local.z <= 1.0 + 1e-4, "{local:?}");
    }

    let streams_with = |pipeline: CloudPipeline| {
        pipeline
            .stream_clouds(
                &context,
                &start.base_from_ee,
                &current,
                &now.base_from_ee,
                now.gripper,
            )
            .unwrap()
    };
    // The points of the MRP stream of `kind` on the fingers of the gripper at `frame`'s pose;
    // the fingers sit at the grasp frame's y = +-0.045 m, from 0 to 0.12 m behind the grasp
    // centre.
    let on_fingers =
        |streams: &saner_shared::pipeline::StreamClouds, frame: &saner_shared::demo::Observation, kind| {
            let ee_from_base = frame.base_from_ee.inverse();
            streams
                .mrp
                .positions()
                .iter()
                .zip(streams.mrp.kinds())
                .filter(|(_, k)| **k == kind)
                .map(|(p, _)| ee_from_base.transform_point(&(*p).into()))
                .filter(|l| {
                    (-0.12..=0.0).contains(&l.x) && (0.037..=0.053).contains(&l.y.abs()) && l.z.abs() <= 0.012
                })
                .count()
        };
    let streams = streams_with(pipeline);
    assert!(
        streams.removed > 100,
        "the gripper's points are removed: {}",
        streams.removed
    );
    // No point of the current frame is left on the gripper's fingers.
    assert_eq!(on_fingers(&streams, &now, PointKind::Current), 0);
    // With the box cut at each frame's own pose, neither frame keeps its own fingers.
    let each_frame = streams_with(CloudPipeline {
        prism_pose: PrismPose::EachFrame,
        ..pipeline
    });
    assert_eq!(on_fingers(&each_frame, &now, PointKind::Current), 0);
    assert_eq!(on_fingers(&each_frame, &start, PointKind::Context), 0);
    assert_eq!(
        streams.action.count_by_kind()[PointKind::EndEffector as usize],
        120
    );

    // A-PointNet's first set abstraction on the MRP stream: every centre finds itself.
    let positions = streams.mrp.positions();
    let count = sample_count(positions.len(), 0.5).unwrap();
    let picks = furthest_point_sampling(positions, count, FpsStart::Seeded(1)).unwrap();
    let centres: Vec<[f32; 3]> = picks.iter().map(|&i| positions[i as usize]).collect();
    let neighbours = radius_query(positions, &centres, 0.05, 32).unwrap();
    assert_eq!(neighbours.len(), count);
    for (c, &pick) in picks.iter().enumerate() {
        assert!(neighbours.row(c).contains(&pick) || neighbours.hits[c] == 32);
    }
}
