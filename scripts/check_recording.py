#!/usr/bin/env python3
"""Read a Saner recording (a rosbag2 folder with MCAP storage) with two independent readers
and print what each saw as JSON.

    PYTHONPATH=.deps/pytools python3 scripts/check_recording.py RECORDING_DIR

* "mcap": the `mcap` package (1.6) reading NAME_0.mcap with `mcap_ros2`'s decoder, which
  parses the ros2msg schemas stored in the file to decode every message;
* "rosbags": `rosbags.highlevel.AnyReader` opening the folder through metadata.yaml (with the
  ROS 2 Humble typestore as the fallback), deserializing every message.

For each: per topic the type and message count; the first colour image's width, height,
encoding and first 12 data bytes; the first joint state's names and positions; the frames
and translations of the first /tf message; the keyframe marks' stamps (ns). Exits 2 with a
hint if the packages are missing (scripts/setup installs them).
"""

import json
import sys
from pathlib import Path

COLOR = '/camera/color/image_raw'
JOINTS = '/stretch/joint_states'
TF = '/tf'
KEYFRAME = '/saner/keyframe'

try:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
except ImportError as exc:  # pragma: no cover - environment problem
    print(f'check_recording.py: {exc}; run scripts/setup to install the Python tools '
          '(mcap, mcap-ros2-support, rosbags) and set PYTHONPATH', file=sys.stderr)
    sys.exit(2)


def stamp_ns(header):
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class Summary:
    def __init__(self):
        self.topics = {}
        self.first_image = None
        self.first_joint_state = None
        self.tf = None
        self.keyframe_stamps = []

    def topic(self, name, typename):
        self.topics.setdefault(name, {'type': typename, 'count': 0})

    def add(self, topic, typename, msg):
        self.topic(topic, typename)
        self.topics[topic]['count'] += 1
        if topic == COLOR and self.first_image is None:
            self.first_image = {
                'width': int(msg.width),
                'height': int(msg.height),
                'encoding': str(msg.encoding),
                'data_head': [int(b) for b in bytes(msg.data[:12])],
            }
        elif topic == JOINTS and self.first_joint_state is None:
            self.first_joint_state = {
                'names': [str(n) for n in msg.name],
                'positions': [float(p) for p in msg.position],
            }
        elif topic == TF and self.tf is None:
            self.tf = [
                {
                    'parent': str(t.header.frame_id),
                    'child': str(t.child_frame_id),
                    'translation': [float(t.transform.translation.x),
                                    float(t.transform.translation.y),
                                    float(t.transform.translation.z)],
                }
                for t in msg.transforms
            ]
        elif topic == KEYFRAME:
            self.keyframe_stamps.append(stamp_ns(msg))

    def json(self):
        return {
            'topics': self.topics,
            'first_image': self.first_image,
            'first_joint_state': self.first_joint_state,
            'tf': self.tf,
            'keyframe_stamps': sorted(self.keyframe_stamps),
        }


def read_with_mcap(bag):
    files = sorted(bag.glob('*.mcap'))
    if not files:
        raise SystemExit(f'{bag}: no .mcap file')
    out = Summary()
    for path in files:
        with path.open('rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            if summary is not None:
                for channel in summary.channels.values():
                    schema = summary.schemas.get(channel.schema_id)
                    out.topic(channel.topic, schema.name if schema else '')
            for schema, channel, _message, msg in reader.iter_decoded_messages():
                out.add(channel.topic, schema.name if schema else '', msg)
    return out.json()


def read_with_rosbags(bag):
    out = Summary()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn in reader.connections:
            out.topic(conn.topic, conn.msgtype)
        for conn, _timestamp, rawdata in reader.messages(connections=reader.connections):
            out.add(conn.topic, conn.msgtype, reader.deserialize(rawdata, conn.msgtype))
    return out.json()


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    bag = Path(sys.argv[1])
    print(json.dumps({'mcap': read_with_mcap(bag), 'rosbags': read_with_rosbags(bag)}, indent=1))


if __name__ == '__main__':
    main()
