#!/usr/bin/env python3
"""Reference CDR bytes and message definitions for the Rust golden tests, from rosbags.

rosbags 0.11.9 (pure Python, its own CDR serializer and the ROS 2 Humble message definitions)
is an implementation independent of cdr-encoding. Run

    PYTHONPATH=.deps/pytools python3 shared/tests/ros/golden_cdr.py > shared/tests/ros/golden/data.rs

The message values here must match the ones the Rust test builds (tests/golden.rs).
"""

import json
import sys

import numpy as np
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types

Time = T['builtin_interfaces/msg/Time']
Duration = T['builtin_interfaces/msg/Duration']
Header = T['std_msgs/msg/Header']
Image = T['sensor_msgs/msg/Image']
CameraInfo = T['sensor_msgs/msg/CameraInfo']
RegionOfInterest = T['sensor_msgs/msg/RegionOfInterest']
JointState = T['sensor_msgs/msg/JointState']
Vector3 = T['geometry_msgs/msg/Vector3']
Quaternion = T['geometry_msgs/msg/Quaternion']
Transform = T['geometry_msgs/msg/Transform']
TransformStamped = T['geometry_msgs/msg/TransformStamped']
TFMessage = T['tf2_msgs/msg/TFMessage']
JointTrajectory = T['trajectory_msgs/msg/JointTrajectory']
JointTrajectoryPoint = T['trajectory_msgs/msg/JointTrajectoryPoint']
Point = T['geometry_msgs/msg/Point']
Pose = T['geometry_msgs/msg/Pose']
ColorRGBA = T['std_msgs/msg/ColorRGBA']
String = T['std_msgs/msg/String']
CompressedImage = T['sensor_msgs/msg/CompressedImage']
Marker = T['visualization_msgs/msg/Marker']
MarkerArray = T['visualization_msgs/msg/MarkerArray']
MeshFile = T['visualization_msgs/msg/MeshFile']
UVCoordinate = T['visualization_msgs/msg/UVCoordinate']


def f64(values):
    return np.array(values, dtype=np.float64)


header = Header(stamp=Time(sec=1700000000, nanosec=123456789), frame_id='camera_color_optical_frame')

image = Image(
    header=Header(stamp=Time(sec=12, nanosec=500), frame_id='camera_color_optical_frame'),
    height=2, width=2, encoding='rgb8', is_bigendian=0, step=6,
    data=np.arange(1, 13, dtype=np.uint8),
)

camera_info = CameraInfo(
    header=Header(stamp=Time(sec=5, nanosec=6), frame_id='camera_color_optical_frame'),
    height=480, width=640, distortion_model='plumb_bob',
    d=f64([0.1, -0.2, 0.0, 0.0, 0.05]),
    k=f64([605.2, 0.0, 316.63, 0.0, 605.38, 248.59, 0.0, 0.0, 1.0]),
    r=f64([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
    p=f64([605.2, 0.0, 316.63, 0.0, 0.0, 605.38, 248.59, 0.0, 0.0, 0.0, 1.0, 0.0]),
    binning_x=0, binning_y=0,
    roi=RegionOfInterest(x_offset=1, y_offset=2, height=3, width=4, do_rectify=True),
)

joint_state = JointState(
    header=Header(stamp=Time(sec=7, nanosec=8), frame_id=''),
    name=['joint_lift', 'joint_arm_l0', 'joint_gripper_finger_left'],
    position=f64([0.5, 0.1, -0.25]),
    velocity=f64([0.0, 0.01, 0.0]),
    effort=f64([]),
)

tf = TFMessage(transforms=[
    TransformStamped(
        header=Header(stamp=Time(sec=9, nanosec=10), frame_id='base_link'),
        child_frame_id='camera_color_optical_frame',
        transform=Transform(
            translation=Vector3(x=0.0454, y=-0.0029, z=1.3222),
            rotation=Quaternion(x=0.5, y=-0.5, z=0.5, w=-0.5),
        ),
    ),
    TransformStamped(
        header=Header(stamp=Time(sec=9, nanosec=10), frame_id='base_link'),
        child_frame_id='link_grasp_center',
        transform=Transform(
            translation=Vector3(x=-0.021, y=-0.35, z=0.026),
            rotation=Quaternion(x=0.0, y=0.0, z=0.7071067811865476, w=0.7071067811865476),
        ),
    ),
])

trajectory = JointTrajectory(
    header=Header(stamp=Time(sec=0, nanosec=0), frame_id=''),
    joint_names=['joint_lift', 'wrist_extension'],
    points=[
        JointTrajectoryPoint(positions=f64([0.5, 0.1]), velocities=f64([]), accelerations=f64([]),
                             effort=f64([]), time_from_start=Duration(sec=0, nanosec=0)),
        JointTrajectoryPoint(positions=f64([0.6, 0.2]), velocities=f64([0.1, 0.1]),
                             accelerations=f64([]), effort=f64([]),
                             time_from_start=Duration(sec=2, nanosec=500000000)),
    ],
)

compressed = CompressedImage(
    header=Header(stamp=Time(sec=3, nanosec=4), frame_id='camera_color_optical_frame'),
    format='jpeg', data=np.array([0xFF, 0xD8, 0xFF, 0xD9], dtype=np.uint8),
)

status = String(data='{"version":1,"module":2}')


def marker(id_, type_, pose, scale, color, points=(), colors=(), text=''):
    return Marker(
        header=Header(stamp=Time(sec=11, nanosec=12), frame_id='base_link'),
        ns='saner', id=id_, type=type_, action=0, pose=pose,
        scale=Vector3(x=scale[0], y=scale[1], z=scale[2]),
        color=ColorRGBA(r=color[0], g=color[1], b=color[2], a=color[3]),
        lifetime=Duration(sec=0, nanosec=0), frame_locked=False,
        points=list(points), colors=list(colors), texture_resource='',
        texture=CompressedImage(header=Header(stamp=Time(sec=0, nanosec=0), frame_id=''), format='',
                                data=np.array([], dtype=np.uint8)),
        uv_coordinates=[], text=text, mesh_resource='',
        mesh_file=MeshFile(filename='', data=np.array([], dtype=np.uint8)),
        mesh_use_embedded_materials=False,
    )


markers = MarkerArray(markers=[
    marker(0, 2, Pose(position=Point(x=0.5, y=-0.25, z=0.75),
                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
           (0.04, 0.04, 0.04), (0.0, 1.0, 0.5, 1.0)),
    marker(1, 0, Pose(position=Point(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
           (0.01, 0.02, 0.0), (1.0, 0.0, 0.0, 0.75),
           points=[Point(x=0.1, y=0.2, z=0.3), Point(x=0.4, y=0.5, z=0.625)],
           colors=[ColorRGBA(r=0.5, g=0.25, b=0.125, a=1.0)], text='gripper 0.25'),
])

CASES = [
    ('HEADER', header, 'std_msgs/msg/Header'),
    ('IMAGE', image, 'sensor_msgs/msg/Image'),
    ('CAMERA_INFO', camera_info, 'sensor_msgs/msg/CameraInfo'),
    ('JOINT_STATE', joint_state, 'sensor_msgs/msg/JointState'),
    ('TF_MESSAGE', tf, 'tf2_msgs/msg/TFMessage'),
    ('JOINT_TRAJECTORY', trajectory, 'trajectory_msgs/msg/JointTrajectory'),
    ('COMPRESSED_IMAGE', compressed, 'sensor_msgs/msg/CompressedImage'),
    ('STRING', status, 'std_msgs/msg/String'),
    ('MARKER_ARRAY', markers, 'visualization_msgs/msg/MarkerArray'),
]
BIG_ENDIAN = {'HEADER', 'JOINT_STATE', 'CAMERA_INFO', 'MARKER_ARRAY'}

# Every type the Rust crate defines that rosbags' Humble store has (it has no services or
# actions, so std_srvs and control_msgs are not here).
DEFINED = [
    'builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration', 'std_msgs/msg/Header',
    'sensor_msgs/msg/Image', 'sensor_msgs/msg/RegionOfInterest', 'sensor_msgs/msg/CameraInfo',
    'sensor_msgs/msg/JointState', 'sensor_msgs/msg/PointField', 'sensor_msgs/msg/PointCloud2',
    'geometry_msgs/msg/Vector3', 'geometry_msgs/msg/Quaternion', 'geometry_msgs/msg/Transform',
    'geometry_msgs/msg/TransformStamped', 'geometry_msgs/msg/Twist', 'tf2_msgs/msg/TFMessage',
    'trajectory_msgs/msg/JointTrajectoryPoint', 'trajectory_msgs/msg/JointTrajectory',
    'trajectory_msgs/msg/MultiDOFJointTrajectoryPoint',
    'trajectory_msgs/msg/MultiDOFJointTrajectory',
    'geometry_msgs/msg/Point', 'geometry_msgs/msg/Pose', 'std_msgs/msg/ColorRGBA',
    'std_msgs/msg/String', 'sensor_msgs/msg/CompressedImage', 'visualization_msgs/msg/UVCoordinate',
    'visualization_msgs/msg/MeshFile', 'visualization_msgs/msg/Marker',
    'visualization_msgs/msg/MarkerArray',
]


def main():
    out = sys.stdout
    out.write('// @generated by tests/golden_cdr.py with rosbags 0.11.9 (typestore ROS2_HUMBLE):\n')
    out.write('// CDR from `ts.serialize_cdr(msg, typename)`, definitions from\n')
    out.write('// `ts.generate_msgdef(typename, ros_version=2)`. Do not edit; rerun the script.\n\n')
    for name, msg, typename in CASES:
        le = bytes(ts.serialize_cdr(msg, typename, little_endian=True)).hex()
        out.write(f'pub const {name}_LE: &str = "{le}";\n')
        if name in BIG_ENDIAN:
            be = bytes(ts.serialize_cdr(msg, typename, little_endian=False)).hex()
            out.write(f'pub const {name}_BE: &str = "{be}";\n')
    out.write('\n/// `(type, definition text, md5)`.\npub const DEFINITIONS: &[(&str, &str, &str)] = &[\n')
    for typename in DEFINED:
        text, md5 = ts.generate_msgdef(typename, ros_version=2)
        out.write(f'    ({json.dumps(typename)}, {json.dumps(text)}, "{md5}"),\n')
    out.write('];\n')


if __name__ == '__main__':
    main()
