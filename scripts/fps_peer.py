"""Time the Python package fpsample on the clouds `cargo bench --bench cloud` wrote, and check
which of its methods pick exactly what Saner's FPS picks from the same start.

Usage: fps_peer.py DIR   (DIR holds fps_<n>_<count>.xyz.f32 and .picks.u32)
"""

import pathlib
import sys
import timeit

import fpsample
import numpy as np


def methods(count):
    yield "fps_sampling", lambda p: fpsample.fps_sampling(p, count, start_idx=0)
    yield "bucket_fps_kdtree_sampling", lambda p: fpsample.bucket_fps_kdtree_sampling(p, count, start_idx=0)
    for h in (3, 5, 7):
        yield f"bucket_fps_kdline_sampling h={h}", (
            lambda p, h=h: fpsample.bucket_fps_kdline_sampling(p, count, h=h, start_idx=0)
        )
    yield "fps_npdu_sampling (approximate)", lambda p: fpsample.fps_npdu_sampling(p, count, start_idx=0)
    yield "fps_npdu_kdtree_sampling (approximate)", (
        lambda p: fpsample.fps_npdu_kdtree_sampling(p, count, start_idx=0)
    )


def main():
    folder = pathlib.Path(sys.argv[1])
    files = sorted(folder.glob("fps_*.xyz.f32"))
    if not files:
        sys.exit(f"no fps_*.xyz.f32 in {folder}: run cargo bench -p saner-shared --bench cloud first")
    print(f"fpsample {fpsample.__version__ if hasattr(fpsample, '__version__') else ''}".strip())
    for xyz_path in files:
        name = xyz_path.name.removesuffix(".xyz.f32")
        _, n, count = name.split("_")
        points = np.fromfile(xyz_path, dtype="<f4").reshape(-1, 3)
        ours = np.fromfile(folder / f"{name}.picks.u32", dtype="<u4").astype(np.int64)
        assert points.shape[0] == int(n) and ours.shape[0] == int(count)
        print(f"\n{count} of {n} points (Saner's picks from index 0 as the reference)")
        for label, run in methods(int(count)):
            picks = np.asarray(run(points)).astype(np.int64)
            mismatch = np.nonzero(picks[: len(ours)] != ours)[0]
            agreement = "identical" if len(mismatch) == 0 else f"same for the first {mismatch[0]}"
            repeats = 20
            best = min(timeit.repeat(lambda: run(points), number=repeats, repeat=5)) / repeats
            print(f"  {label:<42} {best * 1e3:8.3f} ms   picks {agreement}")


if __name__ == "__main__":
    main()
