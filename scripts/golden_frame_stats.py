#!/usr/bin/env python3
"""Independent numbers for the golden test on the original system's HDF5 demo frame.

Reads the file with h5py, decodes the PNGs with zlib (no imaging library), turns the stored
upright image back to the sensor's landscape layout with numpy, unprojects every valid depth
pixel with the colour camera's K, and prints JSON: the stored K, q and camera pose, and the
cloud's statistics in the camera frame and, through camera_pose, in the base frame.

    PYTHONPATH=.deps/pytools python3 scripts/golden_frame_stats.py FILE [TRIAL] [KEYFRAME]
"""
import json
import struct
import sys
import zlib

import h5py
import numpy as np


def png_decode(data):
    """8-bit RGB or 16-bit grey PNG, non-interlaced, as a numpy array (rows, cols[, 3])."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
    width, height, depth, colour, _, _, interlace = header
    if interlace:
        raise ValueError("interlaced PNG")
    channels = {0: 1, 2: 3, 6: 4}[colour]
    bpp = channels * depth // 8
    stride = width * bpp
    raw = zlib.decompress(idat)
    out = np.zeros((height, stride), dtype=np.int32)
    prev = np.zeros(stride, dtype=np.int32)
    for r in range(height):
        f = raw[r * (stride + 1)]
        line = np.frombuffer(raw, dtype=np.uint8, count=stride, offset=r * (stride + 1) + 1).astype(np.int32)
        cur = np.zeros(stride, dtype=np.int32)
        if f == 0:
            cur = line
        elif f == 2:
            cur = (line + prev) & 0xFF
        else:
            for i in range(stride):
                a = cur[i - bpp] if i >= bpp else 0
                b = prev[i]
                c = prev[i - bpp] if i >= bpp else 0
                if f == 1:
                    pred = a
                elif f == 3:
                    pred = (a + b) // 2
                else:
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[i] = (line[i] + pred) & 0xFF
        out[r] = cur
        prev = cur
    if depth == 16:
        pairs = out.reshape(height, width * channels, 2)
        values = (pairs[:, :, 0] << 8) | pairs[:, :, 1]
        return values.reshape(height, width) if channels == 1 else values.reshape(height, width, channels)
    return out.reshape(height, width, channels).astype(np.uint8)


def main():
    path = sys.argv[1]
    trial = sys.argv[2] if len(sys.argv) > 2 else "0"
    index = int(sys.argv[3]) if len(sys.argv) > 3 else 0
    with h5py.File(path, "r") as f:
        g = f[trial]
        k = np.array(g["color_camera_info/K"][()], dtype=np.float64).reshape(-1, 3, 3)
        k = k[index] if k.shape[0] > 1 else k[0]
        q = np.array(g["q"][()], dtype=np.float64)[index]
        pose = np.array(g["camera_pose"][()], dtype=np.float64)[index]
        rgb = png_decode(bytes(g["rgb/%d" % index][()].tobytes()))
        stored = png_decode(bytes(g["depth/%d" % index][()].tobytes()))
    # Stored upright = the sensor image turned 90 degrees clockwise; turn it back.
    sensor = np.rot90(stored, 1)
    v, u = np.nonzero(sensor > 0)
    z = sensor[v, u].astype(np.float64) * 1e-4
    x = (u - k[0, 2]) / k[0, 0] * z
    y = (v - k[1, 2]) / k[1, 1] * z
    camera = np.stack([x, y, z], axis=1)
    base = camera @ pose[:3, :3].T + pose[:3, 3]
    print(json.dumps({
        "rgb_shape": list(rgb.shape),
        "depth_shape": list(stored.shape),
        "k": k.reshape(-1).tolist(),
        "q": q.tolist(),
        "camera_pose": pose.reshape(-1).tolist(),
        "pixels": int(stored.size),
        "valid": int(z.size),
        "median_depth": float(np.median(z)),
        "camera_min": camera.min(axis=0).tolist(),
        "camera_max": camera.max(axis=0).tolist(),
        "base_min": base.min(axis=0).tolist(),
        "base_max": base.max(axis=0).tolist(),
        "first_rgb": rgb.reshape(-1)[:6].tolist(),
    }))


if __name__ == "__main__":
    main()
