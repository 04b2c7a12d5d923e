#!/usr/bin/env python3
"""Write a small Stretch-style bag with rosbags' own rosbag2 writer (MCAP storage, metadata
version 8), for the Rust reader to open: an independent writer.

    PYTHONPATH=.deps/pytools python3 native/tests/recording/rosbags_bag.py OUT_DIR [compressed]

Two frames 4 x 3 (rgb8, 16UC1 mm), camera_info, joint states, a /tf chain
base_link -> link_head_pan -> link_head_tilt plus /tf_static link_head_tilt ->
camera_color_optical_frame, base_link -> link_grasp_center, and a keyframe mark at the
second frame. The values must match tests/python_readers.rs.

With `compressed`, the images go as image_transport publishes them instead: colour as
sensor_msgs/CompressedImage on /camera/color/image_raw/compressed ("rgb8; png compressed
bgr8"), depth on /camera/aligned_depth_to_color/image_raw/compressedDepth ("16UC1;
compressedDepth png": a 12-byte header, then a 16-bit grey PNG), each PNG written here with
zlib: the same pixels, losslessly.
"""

import struct
import sys
import zlib
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
Time = T['builtin_interfaces/msg/Time']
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
CompressedImage = T['sensor_msgs/msg/CompressedImage']

BASE = 1_700_000_000_000_000_000
STAMPS = [BASE + 100_000_000, BASE + 200_000_000]


def header(ns, frame):
    return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame)


def tf(ns, parent, child, t, q=(0.0, 0.0, 0.0, 1.0)):
    return TransformStamped(
        header=header(ns, parent), child_frame_id=child,
        transform=Transform(translation=Vector3(x=t[0], y=t[1], z=t[2]),
                            rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))


def png(width, height, rows, color_type, bit_depth):
    """A PNG (no filter, one IDAT) of `rows`, each row's bytes."""
    def chunk(kind, data):
        return (struct.pack('>I', len(data)) + kind + data
                + struct.pack('>I', zlib.crc32(kind + data) & 0xFFFFFFFF))
    ihdr = struct.pack('>IIBBBBB', width, height, bit_depth, color_type, 0, 0, 0)
    raw = b''.join(b'\x00' + row for row in rows)
    return (b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', ihdr) + chunk(b'IDAT', zlib.compress(raw))
            + chunk(b'IEND', b''))


def main():
    out = Path(sys.argv[1])
    compressed = len(sys.argv) > 2 and sys.argv[2] == 'compressed'
    color_topic, depth_topic, image_type = (
        ('/camera/color/image_raw/compressed',
         '/camera/aligned_depth_to_color/image_raw/compressedDepth',
         'sensor_msgs/msg/CompressedImage') if compressed else
        ('/camera/color/image_raw', '/camera/aligned_depth_to_color/image_raw',
         'sensor_msgs/msg/Image'))
    with Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, typ in [('/tf_static', 'tf2_msgs/msg/TFMessage'),
                           ('/camera/color/camera_info', 'sensor_msgs/msg/CameraInfo'),
                           ('/stretch/joint_states', 'sensor_msgs/msg/JointState'),
                           ('/tf', 'tf2_msgs/msg/TFMessage'),
                           (depth_topic, image_type),
                           (color_topic, image_type),
                           ('/saner/keyframe', 'std_msgs/msg/Header')]:
            conns[topic] = w.add_connection(topic, typ, typestore=ts)

        def put(topic, ns, msg):
            w.write(conns[topic], ns, ts.serialize_cdr(msg, conns[topic].msgtype))

        put('/tf_static', BASE, TFMessage(transforms=[
            tf(BASE, 'link_head_tilt', 'camera_color_optical_frame', (0.0, 0.0, 0.1),
               (0.5, -0.5, 0.5, -0.5))]))
        put('/camera/color/camera_info', BASE, CameraInfo(
            header=header(BASE, 'camera_color_optical_frame'), height=3, width=4,
            distortion_model='plumb_bob', d=np.zeros(5),
            k=np.array([3.1, 0, 1.6, 0, 3.2, 1.4, 0, 0, 1.0]),
            r=np.eye(3).flatten(), p=np.array([3.1, 0, 1.6, 0, 0, 3.2, 1.4, 0, 0, 0, 1.0, 0]),
            binning_x=0, binning_y=0,
            roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)))
        for i, ns in enumerate(STAMPS):
            put('/stretch/joint_states', ns - 3_000_000, JointState(
                header=header(ns - 3_000_000, ''),
                name=['joint_lift', 'joint_gripper_finger_left'],
                position=np.array([0.5 + i, 0.2 * (i + 1)]),
                velocity=np.zeros(0), effort=np.zeros(0)))
            put('/tf', ns - 2_000_000, TFMessage(transforms=[
                tf(ns - 2_000_000, 'base_link', 'link_head_pan', (0.1 * (i + 1), 0.0, 1.3)),
                tf(ns - 2_000_000, 'link_head_pan', 'link_head_tilt', (0.0, 0.02, 0.0)),
                tf(ns - 2_000_000, 'base_link', 'link_grasp_center', (-0.02, -0.3 - i, 0.7)),
            ]))
            depth_mm = np.array([0, 1, 1000, 6554, 6555, 65535, 12, 13, 14, 15, 16, 17 + i],
                                dtype='<u2')
            rgb = np.arange(36, dtype=np.uint8) + 10 * i
            if compressed:
                depth_png = png(4, 3, [depth_mm[r * 4:(r + 1) * 4].astype('>u2').tobytes()
                                       for r in range(3)], 0, 16)
                config = struct.pack('<iff', 0, 0.0, 0.0)
                put(depth_topic, ns, CompressedImage(
                    header=header(ns, 'camera_color_optical_frame'),
                    format='16UC1; compressedDepth png',
                    data=np.frombuffer(config + depth_png, dtype=np.uint8)))
                color_png = png(4, 3, [rgb[r * 12:(r + 1) * 12].tobytes() for r in range(3)], 2, 8)
                put(color_topic, ns, CompressedImage(
                    header=header(ns, 'camera_color_optical_frame'),
                    format='rgb8; png compressed bgr8',
                    data=np.frombuffer(color_png, dtype=np.uint8)))
                continue
            put(depth_topic, ns, Image(
                header=header(ns, 'camera_color_optical_frame'), height=3, width=4,
                encoding='16UC1', is_bigendian=0, step=8,
                data=np.frombuffer(depth_mm.tobytes(), dtype=np.uint8)))
            put(color_topic, ns, Image(
                header=header(ns, 'camera_color_optical_frame'), height=3, width=4,
                encoding='rgb8', is_bigendian=0, step=12,
                data=rgb))
        put('/saner/keyframe', STAMPS[1], header(STAMPS[1], 'key_frame_0'))


if __name__ == '__main__':
    main()
