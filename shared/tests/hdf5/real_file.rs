//! The real one-frame demonstration file written by the home-robot system.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::float_cmp)]

use saner_shared::hdf5::{DataType, Hdf5Error, Hdf5File, ObjectKind};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-7 * b.abs().max(1.0)
}

#[test]
fn structure() {
    let bytes = crate::common::real_file();
    let file = Hdf5File::parse(&bytes).unwrap();
    assert_eq!(file.superblock_version(), 0);
    assert_eq!(file.members("/").unwrap(), ["0"]);
    assert_eq!(
        file.members("/0").unwrap(),
        [
            "base_pose",
            "camera_pose",
            "color_camera_info",
            "config_keys_",
            "depth",
            "depth_camera_info",
            "dq",
            "ee_pose",
            "image_keys_",
            "q",
            "rgb",
            "task_name",
            "temporal_keys_",
            "user_keyframe",
        ]
    );
    assert_eq!(
        file.members("0/color_camera_info").unwrap(),
        ["D", "K", "P", "R", "distortion_model"]
    );
    assert_eq!(file.members("/0/rgb").unwrap(), ["0"]);
    assert_eq!(file.kind("/0/rgb").unwrap(), ObjectKind::Group);
    assert_eq!(file.kind("/0/rgb/0").unwrap(), ObjectKind::Dataset);
}

#[test]
fn joint_state_and_poses() {
    let bytes = crate::common::real_file();
    let file = Hdf5File::parse(&bytes).unwrap();
    let q = file.dataset("/0/q").unwrap();
    assert_eq!(q.shape, [1, 11]);
    let q = q.read_f64().unwrap();
    assert_eq!(q.len(), 11);
    assert!(close(q[0], 2.980_354_81e-05), "{}", q[0]);
    assert!(close(q[3], 8.869_699_68e-01), "{}", q[3]);

    let pose = file.dataset("/0/camera_pose").unwrap();
    assert_eq!(pose.shape, [1, 4, 4]);
    let pose = pose.read_f64().unwrap();
    for (got, want) in pose[..4]
        .iter()
        .zip([-0.084138, 0.962_999_25, 0.256_033_68, 0.015_267_9])
    {
        assert!(close(*got, want), "{got} vs {want}");
    }
    assert_eq!(file.dataset("/0/base_pose").unwrap().shape, [1, 4]);
    assert_eq!(file.dataset("/0/ee_pose").unwrap().read_f64().unwrap().len(), 7);
    assert_eq!(file.dataset("/0/dq").unwrap().read_f64().unwrap().len(), 11);
    let keyframe = file.dataset("/0/user_keyframe").unwrap();
    assert_eq!(keyframe.shape, [1, 1]);
    assert_eq!(keyframe.read_i64().unwrap(), [0]);
}

#[test]
fn camera_info() {
    let bytes = crate::common::real_file();
    let file = Hdf5File::parse(&bytes).unwrap();
    for cam in ["color_camera_info", "depth_camera_info"] {
        let k = file.dataset(&format!("/0/{cam}/K")).unwrap();
        assert_eq!(k.shape, [3, 3]);
        let k = k.read_f64().unwrap();
        assert!(
            close(k[0], 605.200_744_63) && close(k[2], 316.629_272_46),
            "{k:?}"
        );
        assert!(
            close(k[4], 605.379_028_32) && close(k[5], 248.587_326_05),
            "{k:?}"
        );
        assert_eq!(k[8], 1.0);
        assert_eq!(file.dataset(&format!("/0/{cam}/D")).unwrap().shape, [5]);
        assert_eq!(file.dataset(&format!("/0/{cam}/P")).unwrap().shape, [3, 4]);
        assert_eq!(
            file.dataset(&format!("/0/{cam}/R")).unwrap().read_f64().unwrap()[0],
            1.0
        );
        let model = file.dataset(&format!("/0/{cam}/distortion_model")).unwrap();
        assert!(matches!(model.dtype, DataType::VarString { .. }));
        assert_eq!(model.read_strings().unwrap(), ["plumb_bob"]);
    }
}

#[test]
fn images_are_png_blobs() {
    const PNG: &[u8] = b"\x89PNG\r\n\x1a\n";
    let bytes = crate::common::real_file();
    let file = Hdf5File::parse(&bytes).unwrap();
    let rgb = file.dataset("/0/rgb/0").unwrap();
    assert!(rgb.shape.is_empty());
    assert!(
        matches!(rgb.dtype, DataType::Opaque { size: 329_040, .. }),
        "{:?}",
        rgb.dtype
    );
    let rgb = rgb.read_bytes().unwrap();
    assert_eq!(rgb.len(), 329_040);
    assert!(rgb.starts_with(PNG));
    let depth = file.dataset("/0/depth/0").unwrap().read_bytes().unwrap();
    assert_eq!(depth.len(), 55_465);
    assert!(depth.starts_with(PNG));
}

#[test]
fn strings() {
    let bytes = crate::common::real_file();
    let file = Hdf5File::parse(&bytes).unwrap();
    let read = |p: &str| file.dataset(p).unwrap().read_strings().unwrap();
    assert_eq!(read("/0/task_name"), ["test"]);
    assert_eq!(read("/0/image_keys_"), ["rgb,depth"]);
    assert_eq!(
        read("/0/temporal_keys_"),
        ["q,dq,ee_pose,base_pose,camera_pose,user_keyframe"]
    );
    assert!(read("/0/config_keys_")[0].starts_with("color_camera_info/distortion_model,"));
}

#[test]
fn clear_errors() {
    let bytes = crate::common::real_file();
    let file = Hdf5File::parse(&bytes).unwrap();
    let msg = |e: Hdf5Error| e.to_string();
    assert_eq!(
        msg(file.dataset("/0/rgb/3").unwrap_err()),
        "no such object /0/rgb/3"
    );
    assert_eq!(
        msg(file.dataset("/0/rgb").unwrap_err()),
        "/0/rgb is a group, not a dataset"
    );
    assert_eq!(msg(file.members("/0/q").unwrap_err()), "/0/q is not a group");
    assert_eq!(
        msg(file.dataset("/0/q").unwrap().read_strings().unwrap_err()),
        "dataset /0/q: datatype is 64-bit little-endian floating point, expected a string"
    );
    assert_eq!(
        msg(file.dataset("/0/task_name").unwrap().read_f64().unwrap_err()),
        "dataset /0/task_name: datatype is variable-length string, expected a number"
    );
    assert_eq!(
        msg(file.dataset("/0/q").unwrap().read_i64().unwrap_err()),
        "dataset /0/q: datatype is 64-bit little-endian floating point, expected an integer"
    );
}
