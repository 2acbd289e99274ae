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
degree-0 splats of that colour. Every problem is one :class:`~fogsim.errors.FogsimInputError`
naming the file (and the property).

The PLY format: G. Turk, "The PLY Polygon File Format" (Stanford, 1994).
"""

from __future__ import annotations

import os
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
_MAX_VERTICES = 200_000_000


class _Element:
    def __init__(self, name: str, count: int) -> None:
        self.name = name
        self.count = count
        self.props: list[tuple[str, str]] = []  # (name, numpy type code)
        self.has_list = False


def _header(path: Path, data: bytes) -> tuple[str, list[_Element], int, list[str]]:
    end = data.find(b"end_header", 0, _MAX_HEADER)
    if not data.startswith(b"ply") or end < 0:
        raise FogsimInputError(f"{path}: not a PLY file (no 'ply' magic or no end_header)")
    nl = data.find(b"\n", end)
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
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body
    for e in before:
        if e.has_list:
            raise FogsimInputError(f"{path}: a binary element with list properties ({e.name!r}) "
                                   "before the vertices is not supported")
        offset += e.count * int(np.dtype([(n, order + t) for n, t in e.props]).itemsize)
    dt = np.dtype([(n, order + t) for n, t in v.props])
    need = v.count * dt.itemsize
    if len(data) - offset < need:
        raise FogsimInputError(f"{path}: truncated: {max(0, len(data) - offset)} bytes of vertex "
                               f"data, expected {need} ({v.count} vertices x {dt.itemsize} bytes)")
    rec = np.frombuffer(data, dtype=dt, count=v.count, offset=offset)
    return {n: rec[n] for n, _ in v.props}, comments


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


def read_ply(path: str | os.PathLike[str], *, color_space: str | None = None) -> Splats:
    """Read 3DGS splats from a ``.ply`` (see the module docstring for the layout).

    Parameters
    ----------
    path : str or PathLike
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
    p = Path(path)
    if p.is_dir():
        raise FogsimInputError(f"{p}: expected a .ply file, found a directory")
    if not p.is_file():
        raise FogsimInputError(f"{p}: no such PLY file")
    data = p.read_bytes()
    cols, comments = _vertex_table(p, data)
    pos = _cols(p, cols, ["x", "y", "z"])
    n = pos.shape[0]
    if color_space is None:
        color_space = "srgb"
        for c in comments:
            w = c.split()
            if len(w) == 3 and w[0] == "fogsim" and w[1] == "color_space":
                color_space = w[2]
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
