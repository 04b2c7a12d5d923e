"""Writes the small HDF5 fixtures used by the Rust tests, plus one
`<fixture>.expected` file per fixture in a simple tab-separated line format
(no JSON, so the Rust tests need no parser dependency):

    members <TAB> group path <TAB> space-separated sorted names
    kind    <TAB> path <TAB> group|dataset
    f64     <TAB> path <TAB> shape <TAB> space-separated float reprs
    i64     <TAB> path <TAB> shape <TAB> space-separated integers
    bytes   <TAB> path <TAB> shape <TAB> hex of the raw element bytes
    str     <TAB> path <TAB> shape <TAB> space-separated 'x'+hex(utf-8) items
    err     <TAB> path <TAB> operation <TAB> substring of the error message

A shape is comma-separated dimensions, or `scalar` for rank 0.

Run:  PYTHONPATH=.deps/pytools python3 shared/tests/hdf5/data/make_fixtures.py (from the repository root)
"""

import os

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
rng = np.random.default_rng(20240306)


class Expect:
    def __init__(self):
        self.lines = []

    def shape(self, s):
        return "scalar" if len(s) == 0 else ",".join(str(d) for d in s)

    def members(self, f, path):
        names = sorted(f[path].keys())
        self.lines.append(f"members\t{path}\t{' '.join(names)}")

    def kind(self, path, k):
        self.lines.append(f"kind\t{path}\t{k}")

    def f64(self, path, arr):
        arr = np.asarray(arr)
        vals = " ".join(repr(float(v)) for v in arr.reshape(-1))
        self.lines.append(f"f64\t{path}\t{self.shape(arr.shape)}\t{vals}")

    def i64(self, path, arr):
        arr = np.asarray(arr)
        vals = " ".join(str(int(v)) for v in arr.reshape(-1))
        self.lines.append(f"i64\t{path}\t{self.shape(arr.shape)}\t{vals}")

    def raw(self, path, arr):
        arr = np.asarray(arr)
        self.lines.append(f"bytes\t{path}\t{self.shape(arr.shape)}\t{arr.tobytes().hex()}")

    def strs(self, path, shape, items):
        vals = " ".join("x" + s.encode("utf-8").hex() for s in items)
        self.lines.append(f"str\t{path}\t{self.shape(shape)}\t{vals}")

    def err(self, path, op, substring):
        self.lines.append(f"err\t{path}\t{op}\t{substring}")

    def write(self, name):
        with open(os.path.join(HERE, name + ".expected"), "w") as out:
            out.write("\n".join(self.lines) + "\n")


def numeric(f, e, prefix):
    """Integer and float datasets in both byte orders."""
    g = f.require_group(prefix)
    specs = {
        "f32le": "<f4", "f32be": ">f4", "f64le": "<f8", "f64be": ">f8",
        "i64le": "<i8", "i64be": ">i8", "u16le": "<u2", "u16be": ">u2",
        "i8": "i1", "u8": "u1", "i32be": ">i4", "u32le": "<u4",
    }
    for name, dt in specs.items():
        dt = np.dtype(dt)
        if dt.kind == "f":
            data = (rng.standard_normal((3, 4)) * 100).astype(dt)
            data[0, 0] = -0.0
            data[0, 1] = np.inf
        elif dt.kind == "i":
            info = np.iinfo(dt)
            data = rng.integers(info.min, info.max, size=(3, 4), dtype=dt.newbyteorder("="), endpoint=True).astype(dt)
            data[0, 0], data[0, 1] = info.min, info.max
        else:
            info = np.iinfo(dt)
            data = rng.integers(0, info.max, size=(3, 4), dtype=dt.newbyteorder("="), endpoint=True).astype(dt)
            data[0, 0] = info.max
        g.create_dataset(name, data=data)
        path = f"/{prefix}/{name}"
        e.f64(path, data.astype(np.float64))
        if dt.kind in "iu":
            e.i64(path, data)
        else:
            e.err(path, "i64", "floating point")
        e.raw(path, data)
    g["scalar_f64"] = np.float64(2.5)
    e.f64(f"/{prefix}/scalar_f64", np.float64(2.5))
    g["f16"] = np.array([1.5, -2.0, 65504.0, 6.1035156e-05], dtype="<f2")
    e.f64(f"/{prefix}/f16", np.array([1.5, -2.0, 65504.0, 6.1035156e-05], dtype="<f2").astype(np.float64))
    g["empty"] = np.zeros((0, 3), dtype="<f8")
    e.f64(f"/{prefix}/empty", np.zeros((0, 3)))
    g["bools"] = np.array([True, False, True])
    e.i64(f"/{prefix}/bools", np.array([1, 0, 1]))
    g["complex"] = np.array([1 + 2j], dtype="<c16")
    e.err(f"/{prefix}/complex", "f64", "compound")
    e.members(f, "/" + prefix)


def strings(f, e, prefix):
    g = f.require_group(prefix)
    g["fixed_scalar"] = np.bytes_(b"hello")
    e.strs(f"/{prefix}/fixed_scalar", (), ["hello"])
    fixed = np.array([b"ab", b"cde", b"", b"fghij"], dtype="S5")
    g["fixed_1d"] = fixed
    e.strs(f"/{prefix}/fixed_1d", (4,), ["ab", "cde", "", "fghij"])
    g["vlen_scalar"] = "plumb_bob"
    e.strs(f"/{prefix}/vlen_scalar", (), ["plumb_bob"])
    items = ["q", "dq", "", "héllo wörld ✓", "x" * 300]
    g.create_dataset("vlen_1d", data=items, dtype=h5py.string_dtype())
    e.strs(f"/{prefix}/vlen_1d", (5,), items)
    g.create_dataset("vlen_ascii", data=[b"rgb", b"depth"], dtype=h5py.string_dtype("ascii"))
    e.strs(f"/{prefix}/vlen_ascii", (2,), ["rgb", "depth"])
    e.err(f"/{prefix}/vlen_scalar", "f64", "string")
    e.err(f"/{prefix}/fixed_1d", "i64", "string")
    e.members(f, "/" + prefix)


def opaque(f, e, prefix):
    g = f.require_group(prefix)
    blob = b"\x89PNG\r\n\x1a\n" + bytes(range(256)) + b"IEND"
    g["0"] = np.void(blob)
    g["1"] = np.void(b"\x00\x01\x02")
    e.raw(f"/{prefix}/0", np.void(blob))
    e.raw(f"/{prefix}/1", np.void(b"\x00\x01\x02"))
    e.err(f"/{prefix}/0", "f64", "opaque")
    e.members(f, "/" + prefix)


def chunked(f, e, prefix):
    g = f.require_group(prefix)
    a = (np.arange(35, dtype="<f4").reshape(7, 5) * 1.25 - 3).astype("<f4")
    g.create_dataset("gzip_shuffle", data=a, chunks=(3, 2), compression="gzip", shuffle=True)
    b = np.arange(-50, 50, dtype=">i8").reshape(10, 10)
    g.create_dataset("gzip", data=b, chunks=(4, 4), compression="gzip", compression_opts=9)
    c = np.arange(24, dtype="<u2").reshape(2, 3, 4)
    g.create_dataset("plain", data=c, chunks=(1, 2, 3))
    d = rng.standard_normal(6).astype("<f8")
    g.create_dataset("single", data=d, chunks=(6,), compression="gzip")
    for name, arr in [("gzip_shuffle", a), ("gzip", b), ("plain", c), ("single", d)]:
        e.f64(f"/{prefix}/{name}", arr.astype(np.float64))


def earliest():
    e = Expect()
    with h5py.File(os.path.join(HERE, "earliest.h5"), "w", libver="earliest") as f:
        f.create_group("a/b/c")
        f["a/b/c/deep"] = np.array([[1.0, 2.0], [3.0, 4.0]])
        e.f64("/a/b/c/deep", np.array([[1.0, 2.0], [3.0, 4.0]]))
        e.kind("/a", "group")
        e.kind("/a/b/c", "group")
        e.kind("a/b/c/deep", "dataset")
        e.members(f, "/a")
        e.members(f, "/a/b/c")
        numeric(f, e, "num")
        strings(f, e, "str")
        opaque(f, e, "void")
        # Compact layout through the low-level API.
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        dcpl.set_layout(h5py.h5d.COMPACT)
        dcpl.set_obj_track_times(False)  # keeps the fixture byte-for-byte reproducible
        space = h5py.h5s.create_simple((3,))
        dsid = h5py.h5d.create(f.id, b"compact", h5py.h5t.STD_I32LE, space, dcpl=dcpl)
        dsid.write(h5py.h5s.ALL, h5py.h5s.ALL, np.array([7, -8, 9], dtype="<i4"))
        e.i64("/compact", np.array([7, -8, 9]))
        f["soft"] = h5py.SoftLink("/a/b/c/deep")
        e.f64("/soft", np.array([[1.0, 2.0], [3.0, 4.0]]))
        f["hard"] = f["a/b/c/deep"]
        e.f64("/hard", np.array([[1.0, 2.0], [3.0, 4.0]]))
        f["ext"] = h5py.ExternalLink("other.h5", "/x")
        e.err("/ext", "dataset", "external link")
        e.err("/nope", "dataset", "no such object /nope")
        e.err("/a/b/nope/x", "kind", "no such object /a/b/nope")
        e.err("/a/b/c/deep/x", "kind", "not a group")
        e.err("/a", "dataset", "is a group")
        e.members(f, "/")
    e.write("earliest.h5")


def chunked_earliest():
    e = Expect()
    with h5py.File(os.path.join(HERE, "chunked_earliest.h5"), "w", libver="earliest") as f:
        chunked(f, e, "chunk")
        # 200 two-byte chunks: more than 64 children, so the v1 chunk B-tree
        # gets a second level.
        many_chunks = np.arange(200, dtype="u1")
        f.create_dataset("chunk/many", data=many_chunks, chunks=(2,))
        e.i64("/chunk/many", many_chunks)
        e.members(f, "/chunk")
    e.write("chunked_earliest.h5")


def many_earliest():
    """Old-style group of 40 datasets: several SNODs under one B-tree node."""
    e = Expect()
    with h5py.File(os.path.join(HERE, "many_earliest.h5"), "w", libver="earliest") as f:
        g = f.create_group("many")
        for i in range(40):
            g[f"d{i}"] = np.array([i], dtype="<i8")
        e.members(f, "/many")
        for i in (0, 7, 8, 17, 39):
            e.i64(f"/many/d{i}", np.array([i]))
        e.err("/many/d40", "dataset", "no such object /many/d40")
    e.write("many_earliest.h5")


def links_earliest():
    """150 hard links to one dataset: more than 32 SNODs, so the group
    B-tree gets a second level."""
    e = Expect()
    with h5py.File(os.path.join(HERE, "links_earliest.h5"), "w", libver="earliest") as f:
        f["target"] = np.array([3], dtype="<i8")
        h = f.create_group("links")
        for i in range(150):
            h[f"{i:03}"] = f["target"]
        e.members(f, "/links")
        for i in (0, 1, 64, 75, 149):
            e.i64(f"/links/{i:03}", np.array([3]))
        e.err("/links/150", "dataset", "no such object /links/150")
        e.err("/links/", "dataset", "is a group")
    e.write("links_earliest.h5")


def latest():
    e = Expect()
    with h5py.File(os.path.join(HERE, "latest.h5"), "w", libver="latest") as f:
        f.create_group("a/b/c")
        f["a/b/c/deep"] = np.array([[1.0, 2.0], [3.0, 4.0]])
        e.f64("/a/b/c/deep", np.array([[1.0, 2.0], [3.0, 4.0]]))
        e.kind("/a/b", "group")
        e.members(f, "/a/b/c")
        numeric(f, e, "num")
        strings(f, e, "str")
        opaque(f, e, "void")
        f["soft"] = h5py.SoftLink("a/b/c/deep")
        e.f64("/soft", np.array([[1.0, 2.0], [3.0, 4.0]]))
        f["ext"] = h5py.ExternalLink("other.h5", "/x")
        e.err("/ext", "kind", "external link")
        e.err("/nope", "dataset", "no such object /nope")
        e.members(f, "/")
    e.write("latest.h5")


def chunked_latest():
    """Layout v4/v5 chunk indexes: single chunk, implicit, fixed array
    (plain and paged), v2 B-tree; the extensible array is unsupported."""
    e = Expect()
    with h5py.File(os.path.join(HERE, "chunked_latest.h5"), "w", libver="latest") as f:
        chunked(f, e, "chunk")
        whole = np.arange(6, dtype="<i2")
        f.create_dataset("chunk/single_plain", data=whole, chunks=(6,))
        e.i64("/chunk/single_plain", whole)
        # More than 1024 chunks: the fixed array data block is paged.
        paged = (np.arange(1100) % 251).astype("u1")
        f.create_dataset("chunk/paged", data=paged, chunks=(1,))
        e.i64("/chunk/paged", paged)
        grid = np.arange(15, dtype="<f8").reshape(5, 3)
        f.create_dataset("chunk/btree2", data=grid, chunks=(2, 2), maxshape=(None, None))
        e.f64("/chunk/btree2", grid)
        f.create_dataset("chunk/btree2_gzip", data=grid, chunks=(2, 2), maxshape=(None, None), compression="gzip")
        e.f64("/chunk/btree2_gzip", grid)
        # Early allocation without filters gives the implicit index.
        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
        dcpl.set_chunk((2, 2))
        dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
        dcpl.set_obj_track_times(False)
        space = h5py.h5s.create_simple((3, 3))
        dsid = h5py.h5d.create(f.id, b"chunk/implicit", h5py.h5t.STD_U16BE, space, dcpl=dcpl)
        implicit = np.arange(9, dtype=">u2").reshape(3, 3)
        dsid.write(h5py.h5s.ALL, h5py.h5s.ALL, implicit)
        e.i64("/chunk/implicit", implicit)
        f.create_dataset("chunk/growable", data=np.arange(10.0), chunks=(4,), maxshape=(None,))
        e.err("/chunk/growable", "f64", "extensible array chunk index is not supported")
        e.kind("/chunk/growable", "dataset")
        e.members(f, "/chunk")
    e.write("chunked_latest.h5")


def many_latest():
    """New-style groups with more than 8 links go dense (fractal heap +
    v2 B-tree); a group of 3 stays compact (link messages)."""
    e = Expect()
    with h5py.File(os.path.join(HERE, "many_latest.h5"), "w", libver="latest") as f:
        g = f.create_group("many")
        for i in range(40):
            g[f"d{i}"] = np.array([i], dtype="<i8")
        e.members(f, "/many")
        for i in (0, 7, 8, 39):
            e.i64(f"/many/d{i}", np.array([i]))
        small = f.create_group("small")
        for i in range(3):
            small[f"s{i}"] = np.array([i * 1.5])
        e.members(f, "/small")
        e.members(f, "/")
    e.write("many_latest.h5")


def links_latest():
    """200 links with long names: the fractal heap needs an indirect block
    and the v2 name-index B-tree a second level."""
    e = Expect()
    with h5py.File(os.path.join(HERE, "links_latest.h5"), "w", libver="latest") as f:
        f["target"] = np.array([5], dtype="<i8")
        h = f.create_group("links")
        for i in range(200):
            h[f"link_with_a_longer_name_{i:03}"] = f["target"]
        e.members(f, "/links")
        for i in (0, 99, 199):
            e.i64(f"/links/link_with_a_longer_name_{i:03}", np.array([5]))
        e.err("/links/link_with_a_longer_name_200", "kind", "no such object")
    e.write("links_latest.h5")


def userblock():
    """A 512-byte user block: the signature is at 512, not 0."""
    e = Expect()
    path = os.path.join(HERE, "userblock.h5")
    with h5py.File(path, "w", libver="earliest", userblock_size=512) as f:
        f["x"] = np.array([1.0, -1.0])
        f.create_group("g")["y"] = np.array([5], dtype="<i8")
        e.f64("/x", np.array([1.0, -1.0]))
        e.i64("/g/y", np.array([5]))
        e.members(f, "/")
    with open(path, "r+b") as raw:
        raw.write(b"user block text, not HDF5")
    e.write("userblock.h5")


def small_offsets():
    """4-byte offsets and lengths (superblock 0, via the low-level API)."""
    e = Expect()
    path = os.path.join(HERE, "offsets4.h5")
    fcpl = h5py.h5p.create(h5py.h5p.FILE_CREATE)
    fcpl.set_sizes(4, 4)
    fcpl.set_obj_track_times(False)
    fid = h5py.h5f.create(path.encode(), h5py.h5f.ACC_TRUNC, fcpl=fcpl)
    with h5py.File(fid) as f:
        f["x"] = np.array([1.0, 2.0, 3.0])
        f["s"] = "four"
        f.create_dataset("c", data=np.arange(12, dtype="<i4"), chunks=(5,), compression="gzip")
        e.f64("/x", np.array([1.0, 2.0, 3.0]))
        e.strs("/s", (), ["four"])
        e.i64("/c", np.arange(12))
        e.members(f, "/")
    e.write("offsets4.h5")


if __name__ == "__main__":
    for name in os.listdir(HERE):
        if name.endswith((".h5", ".expected")):
            os.remove(os.path.join(HERE, name))
    earliest()
    chunked_earliest()
    many_earliest()
    links_earliest()
    latest()
    chunked_latest()
    many_latest()
    links_latest()
    userblock()
    small_offsets()
    for name in sorted(os.listdir(HERE)):
        if name.endswith(".h5"):
            print(f"{name}: {os.path.getsize(os.path.join(HERE, name))} bytes")
