r"""Read and write 3D Gaussian-splatting ``.ply`` files (fogsim's own small PLY reader/writer).

The layout is the INRIA 3DGS one (Kerbl et al. 2023, ``GaussianModel.save_ply``): one ``vertex``
element with float properties ``x y z``, ``nx ny nz`` (unused, zero), ``f_dc_0..2``,
``f_rest_0..M-1`` (M = 0, 9, 24 or 45 for SH degree 0..3, *channel-major*: all of red's
higher-order coefficients, then green's, then blue's), ``opacity`` (a logit),
``scale_0..2`` (natural logs of the standard deviations) and ``rot_0..3`` (a quaternion
``w x y z``, not necessarily normalised). Splats are :class:`~fogsim.splat.model.Splats`:

.. math:: o = \frac{1}{1 + e^{-\mathrm{opacity}}}, \qquad s_k = e^{\mathrm{scale}_k},
   \qquad q = \mathrm{rot} / \lVert\mathrm{rot}\rVert .

The reader takes ``binary_little_endian``, ``binary_big_endian`` and ``ascii`` files, any order
and any numeric type of the vertex properties (found by name), extra properties (ignored) and
other elements after the vertices; fogsim's additions are an optional ``label`` property
(Cityscapes label id, ``uchar``) and a ``comment fogsim color_space linear|srgb`` header line.
A file without the 3DGS properties but with ``red green blue`` (``uchar`` or float) is read as
degree-0 splats of that colour. SuperSplat's / gsplat's compressed PLY (``element chunk`` and
``packed_*`` vertex properties) is decoded (:func:`_read_compressed`). Every problem is one
:class:`~fogsim.errors.FogsimInputError` naming the file (and the property).

The PLY format: G. Turk, "The PLY Polygon File Format" (Stanford, 1994).
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.io.atomic import atomic_path
from fogsim.splat.model import SH_C0, Splats, sh_degree

__all__ = ["read_ply", "write_ply"]

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_MAX_HEADER = 1 << 20
#: the header's last line: ``end_header`` on a line of its own (not the word in a comment)
_END_HEADER = re.compile(rb"^[ \t]*end_header[ \t\r]*$", re.MULTILINE)
_MAX_VERTICES = 200_000_000


class _Element:
    def __init__(self, name: str, count: int) -> None:
        self.name = name
        self.count = count
        self.props: list[tuple[str, str]] = []  # (name, numpy type code)
        self.has_list = False


def _header(path: Path, data: bytes) -> tuple[str, list[_Element], int, list[str]]:
    m = _END_HEADER.search(data, 0, _MAX_HEADER)
    end = -1 if m is None else m.start()
    if not data.startswith(b"ply") or end < 0:
        raise FogsimInputError(f"{path}: not a PLY file (no 'ply' magic or no end_header)")
    nl = data.find(b"\n", m.end()) if m.end() < len(data) else -1
    if nl < 0:
        raise FogsimInputError(f"{path}: truncated PLY header (nothing after end_header)")
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise FogsimInputError(f"{path}: PLY header is not ASCII text") from None
    fmt = None
    elements: list[_Element] = []
    comments: list[str] = []
    for ln in lines[1:]:
        w = ln.split()
        if not w:
            continue
        if w[0] == "format":
            if len(w) < 2 or w[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise FogsimInputError(f"{path}: unknown PLY format line {ln.strip()!r}")
            fmt = w[1]
        elif w[0] in ("comment", "obj_info"):
            comments.append(" ".join(w[1:]))
        elif w[0] == "element":
            if len(w) != 3 or not w[2].isdigit():
                raise FogsimInputError(f"{path}: bad PLY element line {ln.strip()!r}")
            elements.append(_Element(w[1], int(w[2])))
        elif w[0] == "property":
            if not elements:
                raise FogsimInputError(f"{path}: PLY property before any element")
            el = elements[-1]
            if len(w) >= 2 and w[1] == "list":
                if len(w) != 5 or w[2] not in _TYPES or w[3] not in _TYPES:
                    raise FogsimInputError(f"{path}: bad PLY list property {ln.strip()!r}")
                el.has_list = True
                el.props.append((w[4], "list"))
            elif len(w) == 3 and w[1] in _TYPES:
                if any(n == w[2] for n, _ in el.props):
                    raise FogsimInputError(f"{path}: property {w[2]!r} defined twice in element {el.name!r}")
                el.props.append((w[2], _TYPES[w[1]]))
            else:
                raise FogsimInputError(f"{path}: bad PLY property line {ln.strip()!r}")
        else:
            raise FogsimInputError(f"{path}: unknown PLY header line {ln.strip()!r}")
    if fmt is None:
        raise FogsimInputError(f"{path}: PLY header has no format line")
    return fmt, elements, nl + 1, comments


def _vertex_table(path: Path, data: bytes) -> tuple[dict[str, np.ndarray], list[str]]:
    fmt, elements, body, comments = _header(path, data)
    vert = [e for e in elements if e.name == "vertex"]
    if not vert:
        raise FogsimInputError(f"{path}: PLY file has no 'vertex' element")
    v = vert[0]
    if v.has_list:
        raise FogsimInputError(f"{path}: vertex element has list properties; expected scalar "
                               "splat properties")
    if v.count > _MAX_VERTICES:
        raise FogsimInputError(f"{path}: {v.count} vertices; at most {_MAX_VERTICES} are read")
    before = elements[:elements.index(v)]
    if fmt == "ascii":
        text = data[body:].decode("ascii", errors="replace").splitlines()
        skip = sum(e.count for e in before)
        rows = [ln for ln in text[skip:skip + v.count]]
        if len(rows) < v.count:
            raise FogsimInputError(f"{path}: truncated: {len(rows)} of {v.count} vertex lines")
        try:
            table = np.array([r.split()[:len(v.props)] for r in rows], dtype=np.float64)
        except ValueError:
            raise FogsimInputError(f"{path}: bad ASCII vertex line (non-numeric or missing values)") from None
        if v.count and table.shape != (v.count, len(v.props)):
            raise FogsimInputError(f"{path}: ASCII vertex lines have fewer than {len(v.props)} values")
        table = table.reshape(v.count, len(v.props))
        cols = {n: table[:, i] for i, (n, _) in enumerate(v.props)}
        return cols, comments
    return _binary_element(path, data, fmt, elements, body, v), comments


def _binary_element(path: Path, data: bytes, fmt: str, elements: list[_Element], body: int,
                    el: _Element) -> dict[str, np.ndarray]:
    """The columns of element ``el`` of a binary PLY (the elements before it: scalar ones)."""
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body
    for e in elements[:elements.index(el)]:
        if e.has_list:
            raise FogsimInputError(f"{path}: a binary element with list properties ({e.name!r}) "
                                   f"before the {el.name!r} element is not supported")
        offset += e.count * int(np.dtype([(n, order + t) for n, t in e.props]).itemsize)
    dt = np.dtype([(n, order + t) for n, t in el.props])
    if dt.itemsize == 0:  # an element without properties (a compressed PLY's empty 'sh')
        return {}
    what = "vertices" if el.name == "vertex" else f"{el.name!r} records"
    need = el.count * dt.itemsize
    if len(data) - offset < need:
        raise FogsimInputError(f"{path}: truncated: {max(0, len(data) - offset)} bytes of {el.name} "
                               f"data, expected {need} ({el.count} {what} x {dt.itemsize} bytes)")
    rec = np.frombuffer(data, dtype=dt, count=el.count, offset=offset)
    return {n: rec[n] for n, _ in el.props}


#: a compressed PLY's splats per chunk (SuperSplat and gsplat write 256)
_CHUNK = 256
_PACKED = ("packed_position", "packed_rotation", "packed_scale", "packed_color")
_CHUNK_BOUNDS = ("min_x", "min_y", "min_z", "max_x", "max_y", "max_z", "min_scale_x", "min_scale_y",
                 "min_scale_z", "max_scale_x", "max_scale_y", "max_scale_z")
_CHUNK_COLOURS = ("min_r", "min_g", "min_b", "max_r", "max_g", "max_b")


def _unorm(v: np.ndarray, shift: int, bits: int) -> np.ndarray:
    return ((v >> shift) & ((1 << bits) - 1)).astype(np.float64) / ((1 << bits) - 1)


def _unpack_111011(v: np.ndarray) -> np.ndarray:
    return np.stack([_unorm(v, 21, 11), _unorm(v, 11, 10), _unorm(v, 0, 11)], axis=1)


def _read_compressed(path: Path, data: bytes, color_space: str) -> Splats:
    r"""Splats of a compressed PLY (SuperSplat's format, gsplat's ``format="ply_compressed"``):
    an ``element chunk`` of per-256-splat bounds (floats ``min_x .. max_z``, ``min_scale_x ..
    max_scale_z`` and, when present, ``min_r .. max_b``), ``element vertex`` of uint
    ``packed_position`` / ``packed_scale`` (11-10-11 bit unorms between the chunk's bounds; the
    scales are logs), ``packed_rotation`` (2 bits: the index of the largest quaternion component,
    dropped; three 10-bit components :math:`(c \sqrt2 / 2 + 1/2)`), ``packed_color`` (8-8-8-8
    bits: :math:`0.5 + C_0 \mathrm{dc}` between the chunk's colour bounds, or as is without
    them, then the opacity itself), and an optional ``element sh`` of uchar ``f_rest_*``
    (:math:`(f / 8 + 1/2) \cdot 256`, truncated: decoded at the middle of the step)."""
    fmt, elements, body, _ = _header(path, data)
    if fmt == "ascii":
        raise FogsimInputError(f"{path}: an ASCII compressed PLY; expected the binary layout "
                               "SuperSplat and gsplat write")
    by = {e.name: e for e in elements}
    v = by["vertex"]
    ch = by.get("chunk")
    if ch is None:
        raise FogsimInputError(f"{path}: compressed PLY (packed_* vertex properties) without its "
                               "'chunk' element of bounds")
    cols = _binary_element(path, data, fmt, elements, body, v)
    missing = [n for n in _PACKED if n not in cols]
    if missing:
        raise FogsimInputError(f"{path}: compressed PLY without vertex property {missing[0]!r} "
                               f"(it needs {', '.join(_PACKED)})")
    if ch.count != -(-v.count // _CHUNK):
        raise FogsimInputError(f"{path}: compressed PLY with {ch.count} chunks for {v.count} splats; "
                               f"expected {-(-v.count // _CHUNK)} (one per {_CHUNK} splats)")
    bounds = _binary_element(path, data, fmt, elements, body, ch)
    b = _cols(path, bounds, list(_CHUNK_BOUNDS)).repeat(_CHUNK, axis=0)[:v.count]
    packed = {n: np.asarray(cols[n]).astype(np.uint32) for n in _PACKED}
    pos = b[:, 0:3] + _unpack_111011(packed["packed_position"]) * (b[:, 3:6] - b[:, 0:3])
    log_s = b[:, 6:9] + _unpack_111011(packed["packed_scale"]) * (b[:, 9:12] - b[:, 6:9])
    r = packed["packed_rotation"]
    abc = (np.stack([_unorm(r, 20, 10), _unorm(r, 10, 10), _unorm(r, 0, 10)], axis=1) - 0.5) * np.sqrt(2.0)
    largest = np.sqrt(np.maximum(0.0, 1.0 - (abc * abc).sum(axis=1)))
    which = (r >> 30).astype(np.int64)
    rot = np.empty((v.count, 4))
    others = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])[which]
    rows = np.arange(v.count)[:, None]
    rot[rows, others] = abc
    rot[np.arange(v.count), which] = largest
    c = packed["packed_color"]
    rgb = np.stack([_unorm(c, 24, 8), _unorm(c, 16, 8), _unorm(c, 8, 8)], axis=1)
    if all(n in bounds for n in _CHUNK_COLOURS):
        cb = _cols(path, bounds, list(_CHUNK_COLOURS)).repeat(_CHUNK, axis=0)[:v.count]
        rgb = cb[:, 0:3] + rgb * (cb[:, 3:6] - cb[:, 0:3])
    opacity = _unorm(c, 0, 8)
    sh_el = by.get("sh")
    rest = _binary_element(path, data, fmt, elements, body, sh_el) if sh_el is not None else {}
    m = len(rest)
    if sh_el is not None and m and sh_el.count != v.count:
        raise FogsimInputError(f"{path}: compressed PLY with {sh_el.count} 'sh' records for "
                               f"{v.count} splats")
    rest_names = [f"f_rest_{i}" for i in range(m)]
    if m % 3 or m // 3 + 1 not in (1, 4, 9, 16) or sorted(rest) != sorted(rest_names):
        raise FogsimInputError(f"{path}: compressed PLY 'sh' element with {m} properties; expected "
                               "f_rest_0 .. f_rest_M-1, M = 0, 9, 24 or 45 (SH degree 0..3)")
    k = m // 3 + 1
    sh = np.empty((v.count, k, 3), np.float32)
    sh[:, 0] = (rgb - 0.5) / SH_C0
    if m:
        q = np.stack([np.asarray(rest[n], np.float64) for n in rest_names], axis=1)
        f = ((q + 0.5) / 256.0 - 0.5) * 8.0
        sh[:, 1:] = np.transpose(f.reshape(v.count, 3, k - 1), (0, 2, 1))  # channel-major
    try:
        return Splats(pos, np.exp(log_s), rot, opacity, sh, None, color_space)
    except FogsimInputError as exc:
        raise FogsimInputError(f"{path}: {exc}") from None


def _cols(path: Path, cols: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    missing = [n for n in names if n not in cols]
    if missing:
        raise FogsimInputError(f"{path}: missing vertex property {missing[0]!r} "
                               f"(3DGS splats need {', '.join(names)})")
    out = np.stack([np.asarray(cols[n], dtype=np.float64) for n in names], axis=1)
    bad = ~np.isfinite(out)
    if bad.any():
        j = int(np.flatnonzero(bad.any(axis=0))[0])
        raise FogsimInputError(f"{path}: vertex property {names[j]!r} has {int(bad[:, j].sum())} "
                               "NaN or infinite values")
    return out


def _read_bytes(p: Path) -> bytes:
    """The bytes of ``p``: a regular file, or a FIFO (a shell's ``<(...)``: read once, to its
    end); anything else is one :class:`FogsimInputError` saying what it is."""
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise FogsimInputError(f"{p}: no such PLY file") from None
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read the PLY file ({exc.strerror or exc})") from None
    if stat.S_ISDIR(mode):
        raise FogsimInputError(f"{p}: expected a .ply file, found a directory")
    if not (stat.S_ISREG(mode) or stat.S_ISFIFO(mode)):
        from fogsim.io.images import file_kind

        raise FogsimInputError(f"{p}: not a regular file ({file_kind(mode)}); expected a .ply file "
                               "(or a pipe)")
    try:
        with open(p, "rb") as f:
            return f.read()
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read the PLY file ({exc.strerror or exc})") from None


def read_ply(path: str | os.PathLike[str], *, color_space: str | None = None) -> Splats:
    """Read 3DGS splats from a ``.ply`` (see the module docstring for the layout).

    Parameters
    ----------
    path : str or PathLike
        A regular file, or a pipe (a shell's ``<(...)``; its bytes are read once). A directory,
        a device or a missing file is a one-line :class:`FogsimInputError` saying which.
    color_space : {"srgb", "linear"} or None
        What the colours mean; ``None``: the file's ``comment fogsim color_space`` line, else
        ``"srgb"`` (what 3DGS trains on).

    Returns
    -------
    Splats

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from fogsim.splat import Splats, read_ply, write_ply
    >>> s = Splats(np.zeros((1, 3)), np.full((1, 3), 0.1), [[1.0, 0, 0, 0]], [0.5],
    ...            np.zeros((1, 1, 3)))
    >>> p = os.path.join(tempfile.mkdtemp(), "s.ply"); _ = write_ply(p, s)
    >>> r = read_ply(p); len(r), float(r.opacity[0]), r.scales[0].round(6).tolist()
    (1, 0.5, [0.1, 0.1, 0.1])
    """
    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise FogsimInputError(f"path={path!r}: expected a .ply file name (str or os.PathLike), got "
                               f"{type(path).__name__}")
    p = Path(path)
    data = _read_bytes(p)
    cols, comments = _vertex_table(p, data)
    if color_space is None:
        color_space = "srgb"
        for c in comments:
            w = c.split()
            if len(w) == 3 and w[0] == "fogsim" and w[1] == "color_space":
                color_space = w[2]
    if "x" not in cols and any(n in cols for n in _PACKED):
        return _read_compressed(p, data, color_space)
    pos = _cols(p, cols, ["x", "y", "z"])
    n = pos.shape[0]
    if "f_dc_0" in cols or "red" not in cols:
        dc = _cols(p, cols, ["f_dc_0", "f_dc_1", "f_dc_2"])
        rest_names = sorted((k for k in cols if k.startswith("f_rest_")), key=lambda k: int(k[7:])
                            if k[7:].isdigit() else -1)
        m = len(rest_names)
        if m % 3 or m // 3 + 1 not in (1, 4, 9, 16):
            raise FogsimInputError(f"{p}: {m} f_rest_* properties; expected 0, 9, 24 or 45 "
                                   "(SH degree 0..3)")
        if rest_names != [f"f_rest_{i}" for i in range(m)]:
            raise FogsimInputError(f"{p}: f_rest_* properties are not numbered 0..{m - 1}")
        k = m // 3 + 1
        sh = np.empty((n, k, 3), np.float32)
        sh[:, 0] = dc
        if m:
            rest = _cols(p, cols, rest_names).reshape(n, 3, k - 1)  # channel-major (INRIA)
            sh[:, 1:] = np.transpose(rest, (0, 2, 1))
        logit = _cols(p, cols, ["opacity"])[:, 0]
        log_s = _cols(p, cols, ["scale_0", "scale_1", "scale_2"])
        rot = _cols(p, cols, ["rot_0", "rot_1", "rot_2", "rot_3"])
    else:  # a coloured point cloud: degree-0 splats
        rgb = _cols(p, cols, ["red", "green", "blue"])
        if np.asarray(cols["red"]).dtype.kind in "ui":
            rgb = rgb / 255.0
        sh = ((rgb - 0.5) / SH_C0)[:, None, :].astype(np.float32)
        for name in ("opacity", "scale_0", "rot_0"):
            if name not in cols:
                raise FogsimInputError(f"{p}: missing vertex property {name!r} (a coloured point "
                                       "cloud is not a set of splats: it needs opacity, "
                                       "scale_0..2 and rot_0..3)")
        logit = _cols(p, cols, ["opacity"])[:, 0]
        log_s = _cols(p, cols, ["scale_0", "scale_1", "scale_2"])
        rot = _cols(p, cols, ["rot_0", "rot_1", "rot_2", "rot_3"])
    if (np.linalg.norm(rot, axis=1) < 1e-12).any():
        raise FogsimInputError(f"{p}: vertex property 'rot_0..3' has zero quaternions")
    if (log_s > 30).any():
        raise FogsimInputError(f"{p}: vertex property 'scale_*' has log-scales > 30 (not metres?)")
    labels = None
    if "label" in cols:
        lab = np.asarray(cols["label"], dtype=np.float64)
        if not np.isfinite(lab).all() or lab.min(initial=0) < 0 or lab.max(initial=0) > 255 \
                or (lab != np.round(lab)).any():
            raise FogsimInputError(f"{p}: vertex property 'label' must hold label ids 0..255")
        labels = lab.astype(np.uint8)
    with np.errstate(over="ignore"):
        opacity = 1.0 / (1.0 + np.exp(-logit))
    try:
        return Splats(pos, np.exp(log_s), rot, opacity, sh, labels, color_space)
    except FogsimInputError as exc:
        raise FogsimInputError(f"{p}: {exc}") from None


def _logit(o: np.ndarray) -> np.ndarray:
    o = np.clip(o, 1e-7, 1.0 - 1e-7)
    return np.log(o / (1.0 - o))


def write_ply(path: str | os.PathLike[str], splats: Splats, *, ascii: bool = False) -> Path:
    """Write splats as a 3DGS ``.ply`` (INRIA layout, ``binary_little_endian`` unless ``ascii``),
    atomically; with a ``label`` property when the splats have labels. Opacities 0 and 1 are
    stored as the logits of 1e-7 and 1 - 1e-7. The properties are float32: a position (or a
    log-scale) beyond the float32 range (about 3.4e38) is refused (:class:`FogsimInputError`),
    not written as an infinity that :func:`read_ply` would refuse."""
    if not isinstance(splats, Splats):
        raise FogsimInputError(f"splats: expected fogsim.splat.Splats, got {type(splats).__name__}")
    n = len(splats)
    k = splats.sh.shape[1]
    sh_degree(k)
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(3 * (k - 1))]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    cols = [splats.positions_m, np.zeros((n, 3)), splats.sh[:, 0]]
    if k > 1:
        cols.append(np.transpose(splats.sh[:, 1:], (0, 2, 1)).reshape(n, 3 * (k - 1)))
    cols += [_logit(splats.opacity)[:, None], np.log(splats.scales), splats.rotations]
    # (n, columns) each; explicit widths, so that zero splats make an empty table, not an error
    table = np.concatenate([np.asarray(c, np.float64).reshape(n, int(np.prod(np.shape(c)[1:])))
                            for c in cols], axis=1)
    f32 = float(np.finfo(np.float32).max)
    if table.size and np.abs(table).max() > f32:  # would be written as +-inf: refuse it
        col = int(np.argmax((np.abs(table) > f32).any(axis=0)))
        what = {"x": "positions_m", "y": "positions_m", "z": "positions_m",
                "scale_0": "scales", "scale_1": "scales", "scale_2": "scales"}.get(names[col], names[col])
        v = float(table[:, col][np.abs(table[:, col]) > f32][0])
        raise FogsimInputError(f"splats: {what} holds {v:.6g} (property {names[col]!r}), beyond the "
                               f"float32 range +-{f32:.4g} of a .ply; expected values a .ply can store")
    dt = [(nm, "<f4") for nm in names]
    if splats.labels is not None:
        dt.append(("label", "u1"))
    head = ["ply", f"format {'ascii' if ascii else 'binary_little_endian'} 1.0",
            "comment written by fogsim.splat", f"comment fogsim color_space {splats.color_space}",
            f"element vertex {n}"]
    head += [f"property float {nm}" for nm in names]
    if splats.labels is not None:
        head.append("property uchar label")
    head.append("end_header")
    header = ("\n".join(head) + "\n").encode("ascii")
    if ascii:
        lines = [" ".join(f"{v:.9g}" for v in row) for row in table.astype(np.float32)]
        if splats.labels is not None:
            lines = [f"{ln} {int(lb)}" for ln, lb in zip(lines, splats.labels)]
        body = ("\n".join(lines) + ("\n" if lines else "")).encode("ascii")
    else:
        rec = np.empty(n, dtype=dt)
        for i, nm in enumerate(names):
            rec[nm] = table[:, i]
        if splats.labels is not None:
            rec["label"] = splats.labels
        body = rec.tobytes()
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(header)
        f.write(body)
    return Path(path)
