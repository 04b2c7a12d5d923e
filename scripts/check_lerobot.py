#!/usr/bin/env python3
"""An independent reader of a LeRobotDataset v3.0 folder, for the tests: pyarrow reads every
parquet file, and each file is checked against what LeRobot's loader (lerobot 0.6) relies on:
info.json's keys and features, the data columns exactly the features (its cast is strict),
vectors of the declared length, a global contiguous `index`, `timestamp = frame_index / fps`,
PNG images of the declared size, tasks.parquet's pandas index metadata, the episodes' ranges,
and stats.json's keys and shapes. Prints a JSON summary of what it read on stdout; any
mismatch is an AssertionError (exit 1).

Usage: check_lerobot.py DATASET_DIR
"""

import json
import struct
import sys
import zlib
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

INFO_KEYS = [
    "codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
    "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
    "data_path", "video_path", "features",
]
DEFAULTS = ["timestamp", "frame_index", "episode_index", "index", "task_index"]
STATS = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]
EPISODE_COLUMNS = [
    "episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
    "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index", "meta/episodes/file_index",
]


def png_header(data):
    """(width, height, bit depth, colour type) from a PNG's IHDR."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    width, height, depth, colour = struct.unpack(">IIBB", data[16:26])
    return width, height, depth, colour


def png_pixels(data):
    """A non-interlaced 8-bit RGB or 16-bit grey PNG's samples, row-major, decoded here."""
    width, height, depth, colour = png_header(data)
    channels = {2: 3, 0: 1}[colour]
    bpp = channels * depth // 8
    stream, at = b"", 8
    while at < len(data):
        length, kind = struct.unpack(">I4s", data[at:at + 8])
        if kind == b"IDAT":
            stream += data[at + 8:at + 8 + length]
        at += 12 + length
    raw = zlib.decompress(stream)
    stride = width * bpp
    rows, previous = [], bytearray(stride)
    for r in range(height):
        kind, line = raw[r * (stride + 1)], bytearray(raw[r * (stride + 1) + 1:(r + 1) * (stride + 1)])
        for i in range(stride):
            left = line[i - bpp] if i >= bpp else 0
            up = previous[i]
            corner = previous[i - bpp] if i >= bpp else 0
            if kind == 1:
                line[i] = (line[i] + left) & 0xFF
            elif kind == 2:
                line[i] = (line[i] + up) & 0xFF
            elif kind == 3:
                line[i] = (line[i] + (left + up) // 2) & 0xFF
            elif kind == 4:
                p = left + up - corner
                pa_, pb, pc = abs(p - left), abs(p - up), abs(p - corner)
                predictor = left if pa_ <= pb and pa_ <= pc else (up if pb <= pc else corner)
                line[i] = (line[i] + predictor) & 0xFF
        rows.append(bytes(line))
        previous = line
    flat = b"".join(rows)
    if depth == 16:
        return list(struct.unpack(f">{width * height}H", flat)), width, height
    return list(flat), width, height


def shape_of(value):
    shape = []
    while isinstance(value, list):
        shape.append(len(value))
        value = value[0] if value else None
    return shape


def main(root):
    root = Path(root)
    info = json.loads((root / "meta/info.json").read_text())
    assert list(info) == INFO_KEYS, list(info)
    assert info["codebase_version"] == "v3.0"
    assert info["video_path"] is None
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["splits"] == {"train": f"0:{info['total_episodes']}"}
    assert isinstance(info["fps"], int) and info["fps"] > 0
    features = info["features"]
    assert list(features)[-5:] == DEFAULTS, list(features)
    for name in DEFAULTS:
        assert features[name]["shape"] == [1] and features[name]["names"] is None

    files = sorted((root / "data").glob("*/*.parquet"))
    assert [f.relative_to(root).as_posix() for f in files] == ["data/chunk-000/file-000.parquet"]
    data = pq.read_table(files[0])
    assert data.column_names == list(features), data.column_names
    assert data.num_rows == info["total_frames"]
    images = {}
    for name, feature in features.items():
        column = data.schema.field(name).type
        if feature["dtype"] == "image":
            assert column == pa.struct([("bytes", pa.binary()), ("path", pa.string())]), column
            height, width, channels = feature["shape"]
            depth_map = feature.get("info", {}).get("is_depth_map", False)
            want = (width, height, 16, 0) if depth_map else (width, height, 8, 2)
            assert channels == (1 if depth_map else 3)
            first = []
            for cell in data.column(name).to_pylist():
                assert png_header(cell["bytes"]) == want, (name, png_header(cell["bytes"]), want)
                assert cell["path"].startswith("frame-") and cell["path"].endswith(".png")
                if not first:
                    first, _, _ = png_pixels(cell["bytes"])
            images[name] = {"shape": feature["shape"], "info": feature.get("info"), "first_frame": first}
        elif feature["shape"] == [1]:
            want = {"float32": pa.float32(), "int64": pa.int64()}[feature["dtype"]]
            assert column == want, (name, column)
        else:
            assert pa.types.is_list(column) or pa.types.is_fixed_size_list(column), column
            assert column.value_type == pa.float32(), column
            assert len(feature["names"]) == feature["shape"][0]
            lengths = {len(v) for v in data.column(name).to_pylist()}
            assert lengths == {feature["shape"][0]}, (name, lengths)
    hf = json.loads(data.schema.metadata[b"huggingface"])
    assert list(hf["info"]["features"]) == list(features)

    rows = data.to_pydict()
    assert rows["index"] == list(range(info["total_frames"]))
    fps = info["fps"]
    for frame, stamp in zip(rows["frame_index"], rows["timestamp"]):
        assert abs(stamp - frame / fps) < 1e-6, (frame, stamp)

    tasks_file = pq.read_table(root / "meta/tasks.parquet")
    assert tasks_file.column_names == ["task_index", "task"], tasks_file.column_names
    pandas = json.loads(tasks_file.schema.metadata[b"pandas"])
    assert pandas["index_columns"] == ["task"], pandas
    tasks = tasks_file.to_pydict()
    assert tasks["task_index"] == list(range(info["total_tasks"]))

    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    assert episodes.column_names == EPISODE_COLUMNS, episodes.column_names
    assert episodes.schema.field("tasks").type == pa.list_(pa.string())
    episodes = episodes.to_pydict()
    assert episodes["episode_index"] == list(range(info["total_episodes"]))
    start = 0
    for e in range(info["total_episodes"]):
        begin, end = episodes["dataset_from_index"][e], episodes["dataset_to_index"][e]
        assert begin == start and end - begin == episodes["length"][e] > 0
        assert set(rows["episode_index"][begin:end]) == {e}
        assert rows["frame_index"][begin:end] == list(range(end - begin))
        task = tasks["task"][rows["task_index"][begin]]
        assert episodes["tasks"][e] == [task]
        start = end
    assert start == info["total_frames"]

    stats = json.loads((root / "meta/stats.json").read_text())
    assert set(stats) == set(features), set(stats) ^ set(features)
    for name, feature in features.items():
        assert list(stats[name]) == STATS, (name, list(stats[name]))
        if feature["dtype"] == "image":
            want = [feature["shape"][2], 1, 1]
        else:
            want = [feature["shape"][0]]
        for stat in STATS:
            got = shape_of(stats[name][stat])
            assert got == ([1] if stat == "count" else want), (name, stat, got, want)
        if feature["dtype"] == "image" and not feature.get("info", {}).get("is_depth_map"):
            assert all(0 <= v[0][0] <= 1 for v in stats[name]["max"]), stats[name]["max"]
    assert stats["index"]["count"] == [info["total_frames"]]

    print(json.dumps({
        "episodes": info["total_episodes"],
        "frames": info["total_frames"],
        "tasks": tasks["task"],
        "robot_type": info["robot_type"],
        "images": images,
        "state": rows["observation.state"],
        "action": rows["action"],
        "episode_of_frame": rows["episode_index"],
        "state_mean": stats["observation.state"]["mean"],
    }))


if __name__ == "__main__":
    main(sys.argv[1])
