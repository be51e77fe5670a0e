"""Reading PCL's ``.pcd`` point cloud files (v0.7; ``ascii``, ``binary``
and ``binary_compressed`` data).

``binary_compressed`` stores the fields one after another (all x, then all
y, ...), LZF-compressed. The LZF decoder is the 30 lines below (numba): the
format is tiny and fixed (liblzf's), and the PyPI readers that ship one
bring further dependencies (pypcd4 needs pydantic and a C extension).
"""

import dataclasses
from pathlib import Path

import numpy as np
from numba import njit

_TYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    ("U", 1): "u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
    ("I", 1): "i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
}


class PcdError(ValueError):
    """A .pcd file this reader cannot use; names the file and the field."""


@njit(cache=True)
def _lzf_decompress(src, out):
    """liblzf's format: a control byte c < 32 starts a literal run of c + 1
    bytes; otherwise a back reference of length (c >> 5) + 2 (the length
    field 7 continues in the next byte) at distance ((c & 31) << 8 | next
    byte) + 1 behind the output position (it may overlap the bytes it
    produces). Returns the number of bytes written, or -1 (corrupt)."""
    i = 0
    o = 0
    n_in = src.shape[0]
    n_out = out.shape[0]
    while i < n_in:
        c = np.int64(src[i])
        i += 1
        if c < 32:
            run = c + 1
            if i + run > n_in or o + run > n_out:
                return -1
            for k in range(run):
                out[o + k] = src[i + k]
            i += run
            o += run
        else:
            length = c >> 5
            if length == 7:
                if i >= n_in:
                    return -1
                length += np.int64(src[i])
                i += 1
            if i >= n_in:
                return -1
            ref = o - ((c & 31) << 8) - np.int64(src[i]) - 1
            i += 1
            length += 2
            if ref < 0 or o + length > n_out:
                return -1
            for k in range(length):
                out[o + k] = out[ref + k]
            o += length
    return o


def lzf_decompress(data, size):
    """Decompresses LZF ``data`` (bytes) to exactly ``size`` bytes."""
    src = np.frombuffer(data, np.uint8)
    out = np.empty(size, np.uint8)
    n = _lzf_decompress(src, out)
    if n != size:
        raise ValueError(
            f"LZF data corrupt: decoded {n} bytes, expected {size}"
            if n >= 0
            else "LZF data corrupt (a reference or run past the end)"
        )
    return out


@dataclasses.dataclass
class PcdCloud:
    """A point cloud file's contents.

    fields: {name: (points,) or (points, count) array} as stored.
    width, height: organised clouds have height > 1 (rows of width points,
      row-major).
    viewpoint: (7,) tx ty tz qw qx qy qz, the acquisition viewpoint.
    """

    fields: dict
    width: int
    height: int
    viewpoint: np.ndarray

    def xyz(self):
        """(points, 3) float64 x, y, z [m] (NaN where invalid)."""
        try:
            return np.stack(
                [self.fields[a].astype(np.float64) for a in "xyz"], axis=1
            )
        except KeyError as err:
            raise PcdError(f"the cloud has no field {err}") from None


def read_pcd(path):
    """Reads a .pcd file (v0.7 header; ascii, binary, binary_compressed)."""
    path = Path(path)
    raw = path.read_bytes()
    header = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise PcdError(f"{path}: header has no DATA line")
        line = raw[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, _, value = line.partition(" ")
        header[key.upper()] = value.split()
        if key.upper() == "DATA":
            break
    try:
        names = header["FIELDS"]
        sizes = [int(v) for v in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(v) for v in header.get("COUNT", ["1"] * len(names))]
        width = int(header["WIDTH"][0])
        height = int(header.get("HEIGHT", ["1"])[0])
        points = int(header.get("POINTS", [width * height])[0])
        data_kind = header["DATA"][0]
    except (KeyError, ValueError, IndexError) as err:
        raise PcdError(f"{path}: header field {err} missing or bad") from None
    if not (len(names) == len(sizes) == len(types) == len(counts)):
        raise PcdError(
            f"{path}: FIELDS {names}, SIZE {sizes}, TYPE {types}, COUNT "
            f"{counts} differ in length"
        )
    if points != width * height:
        raise PcdError(
            f"{path}: POINTS {points} != WIDTH {width} x HEIGHT {height}"
        )
    dtypes = []
    for name, t, s in zip(names, types, sizes):
        if (t, s) not in _TYPES:
            raise PcdError(f"{path}: field {name!r} TYPE {t} SIZE {s}")
        dtypes.append(np.dtype(_TYPES[(t, s)]))
    viewpoint = np.array(
        [float(v) for v in header.get("VIEWPOINT", "0 0 0 1 0 0 0".split())]
    )
    body = raw[pos:]
    if data_kind == "ascii":
        table = np.loadtxt(body.decode().splitlines(), ndmin=2)
        columns = _split_columns(table, counts, dtypes)
    elif data_kind == "binary":
        record = np.dtype(
            [
                (f"f{k}", d, (c,))
                for k, (d, c) in enumerate(zip(dtypes, counts))
            ]
        )
        if len(body) < record.itemsize * points:
            raise PcdError(
                f"{path}: {len(body)} data bytes, expected "
                f"{record.itemsize * points} (truncated?)"
            )
        table = np.frombuffer(body, record, count=points)
        columns = [table[f"f{k}"] for k in range(len(names))]
    elif data_kind == "binary_compressed":
        if len(body) < 8:
            raise PcdError(f"{path}: compressed data header missing")
        packed, unpacked = np.frombuffer(body[:8], "<u4")
        expected = sum(d.itemsize * c for d, c in zip(dtypes, counts))
        if unpacked != expected * points:
            raise PcdError(
                f"{path}: uncompressed size {unpacked}, expected "
                f"{expected * points}"
            )
        try:
            data = lzf_decompress(body[8 : 8 + int(packed)], int(unpacked))
        except ValueError as err:
            raise PcdError(f"{path}: {err}") from None
        columns, offset = [], 0
        for d, c in zip(dtypes, counts):
            n = d.itemsize * c * points
            columns.append(
                data[offset : offset + n].view(d).reshape(points, c)
            )
            offset += n
    else:
        raise PcdError(f"{path}: DATA {data_kind!r} not supported")
    fields = {
        name: (col[:, 0] if col.shape[1] == 1 else col).copy()
        for name, col in zip(names, columns)
    }
    return PcdCloud(fields, width, height, viewpoint)


def _split_columns(table, counts, dtypes):
    columns, k = [], 0
    for c, d in zip(counts, dtypes):
        columns.append(table[:, k : k + c].astype(d))
        k += c
    return columns
