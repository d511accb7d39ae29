"""PCD (PCL's Point Cloud Data, v0.7) files of labelled coloured points, read and written, PCL-compatible.

The writer produces exactly what PCL 1.13 writes for ``pcl::PointXYZRGBL`` (``FIELDS x y z rgba label``,
``SIZE 4 4 4 4 4``, ``TYPE F F F U U``, colour packed as ``0xAARRGGBB`` with alpha 255), so
``pcl::io::loadPCDFile<pcl::PointXYZRGBL>`` reads it. The reader takes ASCII, binary and
binary_compressed (LZF) files with any fields; it needs x y z, uses ``rgb``/``rgba`` (TYPE U, or F holding
the packed bits as older PCL wrote) and ``label`` when present, and ignores other fields.
Labels are int64 in Python; -1 ("unlabelled") is stored as 4294967295 (0xFFFFFFFF) and read back as -1.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.pointcloud import PointCloud

__all__ = ["PCDHeader", "read_pcd", "write_pcd", "read_pcd_header"]

_UNLABELLED_U32 = 0xFFFFFFFF
_TYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    ("U", 1): "<u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
    ("I", 1): "<i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
}


@dataclass(frozen=True)
class PCDHeader:
    """The parsed header of a PCD file."""

    fields: tuple[str, ...]
    sizes: tuple[int, ...]
    types: tuple[str, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    points: int
    data: str  # "ascii", "binary" or "binary_compressed"
    data_offset: int  # byte offset of the data section


def _parse_header(raw: bytes, path: str) -> PCDHeader:
    entries: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise ValueError(f"PCD file {path!r}: header ends without a DATA line")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        entries[key.upper()] = vals
        if key.upper() == "DATA":
            break

    def ints(key: str, default: list[str] | None = None) -> list[int]:
        vals = entries.get(key, default)
        if vals is None:
            raise ValueError(f"PCD file {path!r}: header has no {key} line")
        try:
            out = [int(v) for v in vals]
        except ValueError:
            raise ValueError(f"PCD file {path!r}: {key} must be integers, got {vals}") from None
        if any(v < 0 for v in out):
            raise ValueError(f"PCD file {path!r}: {key} must be non-negative, got {vals}")
        return out

    fields = entries.get("FIELDS")
    if not fields:
        raise ValueError(f"PCD file {path!r}: header has no FIELDS line")
    nf = len(fields)
    sizes = ints("SIZE")
    types = [t.upper() for t in entries.get("TYPE", [])]
    counts = ints("COUNT", ["1"] * nf)
    for name, vals in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(vals) != nf:
            raise ValueError(f"PCD file {path!r}: {name} has {len(vals)} entries for {nf} FIELDS")
    for f, t, s in zip(fields, types, sizes, strict=True):
        if (t, s) not in _TYPES:
            raise ValueError(f"PCD file {path!r}: field {f!r} has unsupported TYPE {t} SIZE {s}")
    (width,) = ints("WIDTH") if len(entries.get("WIDTH", [])) == 1 else (None,)
    (height,) = ints("HEIGHT", ["1"]) if len(entries.get("HEIGHT", ["1"])) == 1 else (None,)
    if width is None or height is None:
        raise ValueError(f"PCD file {path!r}: WIDTH and HEIGHT must be single integers")
    points = ints("POINTS", [str(width * height)])
    if len(points) != 1 or points[0] != width * height:
        raise ValueError(f"PCD file {path!r}: POINTS {points} != WIDTH {width} * HEIGHT {height}")
    data = entries["DATA"][0].lower() if entries["DATA"] else ""
    if data not in ("ascii", "binary", "binary_compressed"):
        raise ValueError(f"PCD file {path!r}: unsupported DATA {entries['DATA']}")
    return PCDHeader(
        tuple(fields), tuple(sizes), tuple(types), tuple(counts), width, height, points[0], data, pos
    )


def _record_dtype(h: PCDHeader) -> np.dtype:
    names, formats = [], []
    for i, (f, t, s, c) in enumerate(zip(h.fields, h.types, h.sizes, h.counts, strict=True)):
        names.append(f"{i}_{f}")  # unique even if a field name repeats (PCL's "_" padding fields)
        formats.append((_TYPES[(t, s)], (c,)) if c != 1 else _TYPES[(t, s)])
    return np.dtype({"names": names, "formats": formats})


def _lzf_decompress(src: bytes, out_len: int, path: str) -> bytes:
    out = bytearray(out_len)
    ip = op = 0
    n = len(src)
    while ip < n:
        ctrl = src[ip]
        ip += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            run = ctrl + 1
            if ip + run > n or op + run > out_len:
                raise ValueError(f"PCD file {path!r}: corrupt LZF data (literal run overflows)")
            out[op : op + run] = src[ip : ip + run]
            ip += run
            op += run
        else:  # back reference
            length = ctrl >> 5
            if length == 7:
                if ip >= n:
                    raise ValueError(f"PCD file {path!r}: corrupt LZF data (truncated length)")
                length += src[ip]
                ip += 1
            if ip >= n:
                raise ValueError(f"PCD file {path!r}: corrupt LZF data (truncated reference)")
            ref = op - ((ctrl & 0x1F) << 8) - src[ip] - 1
            ip += 1
            length += 2
            if ref < 0 or op + length > out_len:
                raise ValueError(f"PCD file {path!r}: corrupt LZF data (bad back reference)")
            for j in range(length):  # may overlap: copy byte by byte
                out[op + j] = out[ref + j]
            op += length
    if op != out_len:
        raise ValueError(f"PCD file {path!r}: LZF data decompressed to {op} bytes, expected {out_len}")
    return bytes(out)


def _read_records(raw: bytes, h: PCDHeader, path: str) -> np.ndarray:
    dt = _record_dtype(h)
    body = raw[h.data_offset :]
    n = h.points
    if h.data == "binary":
        if len(body) < n * dt.itemsize:
            raise ValueError(f"PCD file {path!r}: binary data has {len(body)} bytes, need {n * dt.itemsize}")
        return np.frombuffer(body, dtype=dt, count=n).copy()
    if h.data == "binary_compressed":
        if len(body) < 8:
            raise ValueError(f"PCD file {path!r}: binary_compressed data lacks its size words")
        csize, usize = np.frombuffer(body[:8], dtype="<u4")
        if usize != n * dt.itemsize or len(body) < 8 + int(csize):
            raise ValueError(
                f"PCD file {path!r}: binary_compressed sizes {csize}/{usize} do not fit {n} points"
            )
        flat = _lzf_decompress(body[8 : 8 + int(csize)], int(usize), path) if n else b""
        rec = np.empty(n, dtype=dt)
        off = 0  # decompressed data is stored field by field (column-major)
        for name in dt.names:
            sub = dt.fields[name][0]
            nbytes = sub.itemsize * n
            rec[name] = np.frombuffer(flat[off : off + nbytes], dtype=sub.base).reshape(rec[name].shape)
            off += nbytes
        return rec
    tokens = body.split()
    ncol = sum(h.counts)
    if len(tokens) < n * ncol:
        raise ValueError(f"PCD file {path!r}: ASCII data has {len(tokens)} values, need {n * ncol}")
    rec = np.empty(n, dtype=dt)
    col = 0
    for name, t, c in zip(dt.names, h.types, h.counts, strict=True):
        vals = tokens[col : n * ncol : ncol] if c == 1 else None
        if c == 1:
            arr = np.array(vals, dtype=np.float64 if t == "F" else np.int64 if t == "I" else np.uint64)
        else:
            arr = np.array([tokens[i * ncol + col : i * ncol + col + c] for i in range(n)], dtype=np.float64)
        rec[name] = arr.astype(rec[name].dtype).reshape(rec[name].shape)
        col += c
    return rec


def read_pcd_header(path: str | os.PathLike) -> PCDHeader:
    """Parse only the header of the PCD file at ``path``; ValueError names the file and the problem."""
    with open(path, "rb") as fh:
        return _parse_header(fh.read(65536), str(path))


def read_pcd(path: str | os.PathLike, *, remove_nan: bool = True) -> tuple[PointCloud, np.ndarray]:
    """Read a PCD file; returns the cloud and its labels (int64, -1 where unlabelled or no label field).

    Colours are black when the file has no rgb/rgba field. Pixels are ``(i % WIDTH, i // WIDTH)`` for an
    organised file (HEIGHT > 1), else (-1, -1). ``remove_nan`` drops points with non-finite x, y or z.
    """
    p = str(path)
    raw = Path(path).read_bytes()
    h = _parse_header(raw, p)
    rec = _read_records(raw, h, p)
    by_name = {f: name for f, name in zip(h.fields, rec.dtype.names, strict=True)}
    for axis in "xyz":
        if axis not in by_name or rec.dtype.fields[by_name[axis]][0].shape:
            raise ValueError(f"PCD file {p!r}: needs scalar fields x, y and z, got FIELDS {list(h.fields)}")
    n = h.points
    pts = np.stack([rec[by_name[a]].astype(np.float64) for a in "xyz"], axis=1).reshape(n, 3)
    colors = np.zeros((n, 3), np.uint8)
    cname = by_name.get("rgba", by_name.get("rgb"))
    if cname is not None:
        c = rec[cname]
        if c.dtype.itemsize != 4 or c.ndim != 1:
            raise ValueError(f"PCD file {p!r}: rgb/rgba field must be a single 4-byte value")
        packed = c.view("<u4") if c.dtype.kind == "f" else c.astype("<u4")  # F: packed bits in a float
        colors = np.stack([packed >> 16, packed >> 8, packed], axis=1).astype(np.uint8)  # keeps the low byte
    labels = np.full(n, -1, np.int64)
    if "label" in by_name:
        lab = rec[by_name["label"]].astype(np.int64).reshape(n)
        labels = np.where(lab == _UNLABELLED_U32, -1, lab)
    if h.height > 1:
        idx = np.arange(n)
        pixels = np.stack([idx % h.width, idx // h.width], axis=1).astype(np.int32)
    else:
        pixels = np.full((n, 2), -1, np.int32)
    cloud = PointCloud(pts, colors, pixels)
    if remove_nan:
        keep = np.all(np.isfinite(pts), axis=1)
        if not keep.all():
            cloud, labels = cloud.select(keep), labels[keep]
    return cloud, labels


def write_pcd(
    path: str | os.PathLike,
    cloud: PointCloud,
    labels: np.ndarray | None = None,
    *,
    binary: bool = True,
    shape: tuple[int, int] | None = None,
) -> None:
    """Write ``cloud`` (+ labels, default all -1) as a PointXYZRGBL PCD file, atomically (temp + os.replace).

    Args:
        path: destination file.
        cloud: points are stored as float32.
        labels: (N,) integers in [-1, 2**32 - 2]; -1 is stored as 4294967295.
        binary: binary data (default) or ASCII.
        shape: optional (height, width) of an organised cloud, height * width == N; default (1, N).
    """
    n = len(cloud)
    lab = np.full(n, -1, np.int64) if labels is None else np.asarray(labels)
    if lab.shape != (n,) or not (np.issubdtype(lab.dtype, np.integer) or lab.size == 0):
        raise ValueError(f"labels must be an integer array of shape ({n},), got {lab.dtype} {lab.shape}")
    lab = lab.astype(np.int64)
    if lab.size and (lab.min() < -1 or lab.max() >= _UNLABELLED_U32):
        raise ValueError(f"labels must lie in [-1, 2**32 - 2], got range [{lab.min()}, {lab.max()}]")
    height, width = (1, n) if shape is None else (int(shape[0]), int(shape[1]))
    if height * width != n or height < 0 or width < 0:
        raise ValueError(f"shape {shape} does not hold the cloud's {n} points")
    fmt = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgba", "<u4"), ("label", "<u4")]
    rec = np.empty(n, dtype=np.dtype(fmt))
    for i, a in enumerate("xyz"):
        rec[a] = cloud.points[:, i]
    c = cloud.colors.astype(np.uint32)
    rec["rgba"] = np.uint32(0xFF000000) | (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    rec["label"] = np.where(lab < 0, _UNLABELLED_U32, lab).astype(np.uint32)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgba label\n"
        "SIZE 4 4 4 4 4\nTYPE F F F U U\nCOUNT 1 1 1 1 1\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
        f"DATA {'binary' if binary else 'ascii'}\n"
    ).encode("ascii")
    if binary:
        body = rec.tobytes()
    else:
        # float32 printed with 9 significant digits round-trips exactly
        xyz = np.char.mod("%.9g", np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64))
        cols = [xyz[:, 0], xyz[:, 1], xyz[:, 2], rec["rgba"].astype(str), rec["label"].astype(str)]
        lines = [" ".join(row) for row in zip(*cols, strict=True)]
        body = ("\n".join(lines) + ("\n" if lines else "")).encode("ascii")
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(header)
            fh.write(body)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; a data file should be readable like open() makes it
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
