"""An independent DDS reader of the agent's state on ROS 2, for Saner's interop test: Cyclone
DDS (the DDS inside ROS 2's rmw_cyclonedds_cpp) through its Python binding, with the IDL of
ROS 2 Humble's sensor_msgs/PointCloud2, visualization_msgs/MarkerArray and std_msgs/String
in humble_idl.py (written from the .msg files), as RViz2 or `ros2 topic echo` would read
them.

It subscribes to the three topics it is given, prints READY, and waits until it has a cloud
with points, a marker array and a status; then it decodes each and writes what it read as
JSON to OUT (a temporary file renamed into place): the cloud's layout and every point's
fields, every marker, and the status text.

Usage: cyclone_state_watcher.py DOMAIN OUT SECONDS CLOUD_TOPIC MARKERS_TOPIC STATUS_TOPIC
(ROS names, e.g. /kitchen/saner/cloud). CYCLONEDDS_URI must point at
cyclonedds-loopback.xml, to keep Cyclone on loopback.
"""

import json
import os
import struct
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from humble_idl import MarkerArray, PointCloud2, String


def dds_name(ros_name):
    return "rt" + ros_name


def cloud_json(cloud):
    data = bytes(cloud.data)
    fields = [{"name": f.name, "offset": f.offset, "datatype": f.datatype, "count": f.count}
              for f in cloud.fields]
    points = []
    for i in range(cloud.width * cloud.height):
        row = data[i * cloud.point_step:(i + 1) * cloud.point_step]
        point = {}
        for f in cloud.fields:
            # FLOAT32 (7): the only type the agent publishes; PCL's rgb is its bits as uint32.
            (value,) = struct.unpack_from("<f", row, f.offset)
            if f.name == "rgb":
                (value,) = struct.unpack_from("<I", row, f.offset)
            point[f.name] = value
        points.append(point)
    return {"frame": cloud.header.frame_id, "width": cloud.width, "height": cloud.height,
            "point_step": cloud.point_step, "row_step": cloud.row_step,
            "is_bigendian": cloud.is_bigendian, "bytes": len(data), "fields": fields,
            "points": points}


def marker_json(m):
    p = m.pose.position
    return {"ns": m.ns, "id": m.id, "type": m.type, "action": m.action, "frame": m.header.frame_id,
            "position": [p.x, p.y, p.z], "points": [[q.x, q.y, q.z] for q in m.points],
            "scale": [m.scale.x, m.scale.y, m.scale.z], "text": m.text}


def main():
    domain, out, seconds = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
    cloud_topic, markers_topic, status_topic = sys.argv[4:7]
    # ROS 2 puts plain (XCDR1) CDR on the wire.
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10),
                   Policy.Durability.Volatile, Policy.DataRepresentation(use_cdrv0_representation=True))
    dp = DomainParticipant(domain)
    clouds = DataReader(dp, Topic(dp, dds_name(cloud_topic), PointCloud2), qos=reliable)
    markers = DataReader(dp, Topic(dp, dds_name(markers_topic), MarkerArray), qos=reliable)
    statuses = DataReader(dp, Topic(dp, dds_name(status_topic), String), qos=reliable)
    # The readers are volatile: the test starts the agent only after this line, or a short
    # run could publish everything before the readers exist.
    print("READY", flush=True)
    got = {}
    deadline = time.time() + seconds
    while time.time() < deadline and len(got) < 3:
        for sample in clouds.take(N=5):
            if sample.width > 0:
                got["cloud"] = cloud_json(sample)
        for sample in markers.take(N=5):
            got["markers"] = [marker_json(m) for m in sample.markers]
        for sample in statuses.take(N=5):
            got["status"] = sample.data
        time.sleep(0.05)
    if len(got) < 3:
        print(f"CYCLONE GAVE UP: only {sorted(got)}", flush=True)
        return 1
    with open(out + ".partial", "w") as f:
        json.dump(got, f)
    os.replace(out + ".partial", out)
    print(f"CYCLONE RECEIVED the agent's state: {got['cloud']['width']} points, "
          f"{len(got['markers'])} markers", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
