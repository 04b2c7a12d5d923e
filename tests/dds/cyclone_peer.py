"""An independent DDS peer for Saner's interop test: Cyclone DDS (the DDS inside ROS 2's
rmw_cyclonedds_cpp), through its Python binding, speaking ROS 2 Humble's topic and type
names.

It publishes, until it has what it waits for or the time runs out:
  /stretch/joint_states                    JOINT_NAMES at JOINT_POSITIONS
  /camera/color/image_raw                  a good 4 x 2 rgb8 image (bytes 0..23), and one whose
                                           encoding is yuv422 (Saner must drop it)
  /camera/aligned_depth_to_color/image_raw a 16UC1 image whose data is shorter than
                                           height x step (Saner must drop it)
and waits for one sensor_msgs/PointCloud2 on /camera/depth/color/points, whose data it
writes to OUT (a temporary file renamed into place).

Usage: cyclone_peer.py DOMAIN OUT [SECONDS]
CYCLONEDDS_URI must point at cyclonedds-loopback.xml, to keep Cyclone on loopback.
"""

import os
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from humble_idl import Header, Image, JointState, PointCloud2, Time

JOINT_NAMES = [
    "wrist_extension", "joint_lift", "joint_arm_l3", "joint_arm_l2", "joint_arm_l1", "joint_arm_l0",
    "joint_head_pan", "joint_head_tilt", "joint_wrist_yaw", "joint_wrist_pitch", "joint_wrist_roll",
    "joint_gripper_finger_left", "joint_gripper_finger_right",
]
JOINT_POSITIONS = [0.2, 0.6, 0.05, 0.05, 0.05, 0.05, -1.5, -0.5, 0.1, -0.2, 0.3, 0.25, 0.25]


def stamp():
    t = time.time()
    return Time(int(t), int((t % 1) * 1e9))


def main():
    domain, out = int(sys.argv[1]), sys.argv[2]
    seconds = float(sys.argv[3]) if len(sys.argv) > 3 else 60.0
    # ROS 2 puts plain (XCDR1) CDR on the wire.
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10),
                   Policy.Durability.Volatile, Policy.DataRepresentation(use_cdrv0_representation=True))
    dp = DomainParticipant(domain)
    joints = DataWriter(dp, Topic(dp, "rt/stretch/joint_states", JointState), qos=reliable)
    color = DataWriter(dp, Topic(dp, "rt/camera/color/image_raw", Image), qos=reliable)
    depth = DataWriter(dp, Topic(dp, "rt/camera/aligned_depth_to_color/image_raw", Image), qos=reliable)
    clouds = DataReader(dp, Topic(dp, "rt/camera/depth/color/points", PointCloud2), qos=reliable)
    deadline = time.time() + seconds
    while time.time() < deadline:
        joints.write(JointState(Header(stamp(), ""), JOINT_NAMES, JOINT_POSITIONS, [], []))
        color.write(Image(Header(stamp(), "camera_color_optical_frame"), 2, 4, "rgb8", 0, 12, list(range(24))))
        time.sleep(0.03)
        color.write(Image(Header(stamp(), "camera_color_optical_frame"), 2, 4, "yuv422", 0, 8, [0] * 16))
        depth.write(Image(Header(stamp(), "camera_color_optical_frame"), 2, 4, "16UC1", 0, 8, [0] * 10))
        for sample in clouds.take(N=5):
            data = bytes(sample.data)
            with open(out + ".partial", "wb") as f:
                f.write(data)
            os.replace(out + ".partial", out)
            print(f"CYCLONE RECEIVED PointCloud2 width={sample.width} bytes={len(data)} "
                  f"frame={sample.header.frame_id}", flush=True)
            return 0
        time.sleep(0.07)
    print("CYCLONE GAVE UP: no PointCloud2", flush=True)
    return 1


if __name__ == "__main__":
    sys.exit(main())
