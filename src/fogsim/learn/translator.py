r"""Learned fog translation with a physically structured output (images without depth).

A small U-Net (:data:`WIDTHS`, about 0.39 M parameters) looks at a clear sRGB image alone and,
for a requested density (MOR :math:`V` in metres, :math:`\beta = -\ln(0.05)/V`,
:func:`fogsim.physics.visibility.mor_to_extinction`, given to the network as the normalised
log-extinction :func:`beta_feature` through FiLM), predicts

* a per-pixel ray distance :math:`d` (metres; a sigmoid in log-distance between
  :data:`DISTANCE_BOUNDS_M`), from image features that do **not** see the density;
* a global airlight :math:`L` (linear RGB in [0, 1]; a pooled head that sees the density);
* a residual :math:`r = r_{max} \tanh(h)\,(1 - t)` in linear light, :math:`r_{max}` =
  :data:`RESIDUAL_MAX` = 0.05,

composed in **linear light** (IEC 61966-2-1 decoding of the clear image :math:`R`,
:func:`fogsim.torch.functional.srgb_to_linear`) by the scattering model
(``docs/physics.md#atmospheric-scattering-model-koschmieder``)

.. math:: I = t R + (1 - t) L + r, \qquad t = e^{-\beta d}.

So the output obeys Koschmieder's model up to :math:`|r| \le 0.05`; zero density gives
:math:`t = 1`, :math:`r = 0` and :math:`I = R` exactly; a denser request lowers :math:`t` at every
pixel (:math:`d` does not depend on :math:`\beta`); and the inverse is analytic
(:func:`defog_with`): :math:`R = (I - (1 - t) L - r) / t`.

:func:`build_translator` ``("baseline")`` is the unstructured comparison: the same backbone and
conditioned head predicting the foggy sRGB image directly (a sigmoid). Training
(``scripts/train_fog_translator.py``) and held-out evidence: ``docs/learned_fog.md``.

torch is imported only when a network is built or run (``pip install 'fogsim[learn]'``); without
it :class:`~fogsim.errors.FogsimDependencyError`.

>>> from fogsim.learn import translate                       # doctest: +SKIP
>>> res = translate(clear_uint8, mor_m=100.0)                # doctest: +SKIP
>>> res.foggy.shape, res.distance_m.shape                    # doctest: +SKIP
"""

from __future__ import annotations

import functools
import json
import math
import warnings
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.physics.checks import real_scalar

#: Channels of the U-Net levels (3 max-pools: image sides are padded to multiples of 8).
WIDTHS = (16, 32, 64, 96)
#: Width of the density embedding (FiLM and airlight heads).
COND_DIM = 32
#: Bound of the residual in linear light (times 1 - t, so 0 at zero density).
RESIDUAL_MAX = 0.05
#: Range of the predicted ray distance (m); the upper bound stands for the sky.
DISTANCE_BOUNDS_M = (0.5, 3000.0)
#: Initial distance of the untrained distance head (m).
DISTANCE_INIT_M = 40.0
#: MOR range of the training data (m); the density feature is -1 .. 1 over it.
MOR_RANGE_M = (30.0, 1000.0)
#: Smallest MOR :func:`translate` accepts (m). Below 1 m (:math:`\beta \approx 3` /m) no
#: natural fog exists (the densest fogs see a few metres) and the density feature (about 2.9 at
#: 1 m) lies far beyond what the network was trained on (-1 .. 1); smaller values end in
#: overflow (:math:`\beta` above float32's range below about 1e-38 m) and NaN. There is no upper
#: bound but finiteness: a large MOR is thin fog, its limit clear air (:func:`beta_feature` is
#: floored, at 1e6 m). Requests outside :data:`MOR_RANGE_M` warn (:class:`ExtrapolationWarning`).
MIN_MOR_M = 1.0
#: Working width of the shipped weights (px): inputs are resized to it, the fog parameters
#: upsampled back (:func:`translate`).
WORK_WIDTH = 96
#: Multiple that the working size is rounded to (2 ** number of max-pools).
SIZE_MULTIPLE = 2 ** (len(WIDTHS) - 1)
#: Largest working side (px), width and height alike: the U-Net's activations grow with the
#: working area, and the height follows the image's aspect ratio, so a very tall image would
#: otherwise run the network at millions of rows (:func:`translate` refuses it).
MAX_WORK_SIDE = 8192
#: Bounds of the architecture record of a weights file (:func:`load_translator`): at most this
#: many U-Net levels, channels per level and density-embedding width (the shipped networks:
#: 4 levels of 16-96 channels, an embedding of 32).
MAX_LEVELS = 8
MAX_CHANNELS = 4096
#: The shipped weights (package data).
WEIGHTS_DIR = Path(__file__).with_name("weights")
DEFAULT_WEIGHTS = WEIGHTS_DIR / "translator_structured.npz"
BASELINE_WEIGHTS = WEIGHTS_DIR / "translator_baseline.npz"
KINDS = ("structured", "baseline")


class ExtrapolationWarning(UserWarning):
    """A requested density outside the translator's training range :data:`MOR_RANGE_M`."""


def _torch():
    """torch, or a one-line :class:`FogsimDependencyError` saying what to install."""
    try:
        import torch
    except ImportError:
        raise FogsimDependencyError("fogsim.learn needs PyTorch: pip install 'fogsim[learn]' "
                                    "(or pip install torch)") from None
    return torch


def _beta_bounds() -> tuple[float, float]:
    from fogsim.physics.visibility import mor_to_extinction

    return float(mor_to_extinction(MOR_RANGE_M[1])), float(mor_to_extinction(MOR_RANGE_M[0]))


def beta_feature(beta_per_m):
    r"""Normalised log-extinction, the network's density input.

    .. math:: z = \frac{2 \ln \beta - \ln\beta_{lo} - \ln\beta_{hi}}{\ln\beta_{hi} - \ln\beta_{lo}}

    with :math:`\beta_{lo}, \beta_{hi}` the extinctions of :data:`MOR_RANGE_M` (so :math:`z`
    runs from -1 to 1 over the training range). :math:`\beta` is floored at
    :math:`10^{-3}\beta_{lo}` (zero density is finite here; its output is :math:`I = R` whatever
    :math:`z`).

    Parameters
    ----------
    beta_per_m : Tensor (B,)
        Extinction (1/m), >= 0.

    Returns
    -------
    Tensor (B,), the dtype of ``beta_per_m``
    """
    torch = _torch()
    lo, hi = math.log(_beta_bounds()[0]), math.log(_beta_bounds()[1])
    b = torch.clamp(beta_per_m, min=1e-3 * math.exp(lo))
    return (2.0 * torch.log(b) - lo - hi) / (hi - lo)


def distance_from_raw(raw):
    r"""Ray distance (m) of the distance head's raw output ``raw`` (B, 1, H, W):
    :math:`d = \exp(\ln d_{lo} + (\ln d_{hi} - \ln d_{lo})\,\sigma(\mathrm{raw}))`,
    :data:`DISTANCE_BOUNDS_M`."""
    torch = _torch()
    lo, hi = (math.log(v) for v in DISTANCE_BOUNDS_M)
    return torch.exp(lo + (hi - lo) * torch.sigmoid(raw))


@dataclass(frozen=True)
class TranslationOutputs:
    """What the structured translator predicts for a batch, all in linear light (torch tensors).

    Attributes
    ----------
    clear_linear : Tensor (B, 3, H, W)
        The clear image :math:`R`, sRGB-decoded.
    distance_m : Tensor (B, 1, H, W)
        Predicted ray distance :math:`d` (m).
    beta_per_m : Tensor (B,)
        Requested extinction (1/m).
    transmittance : Tensor (B, 1, H, W)
        :math:`t = e^{-\\beta d}`.
    airlight_linear : Tensor (B, 3)
        Airlight :math:`L`, linear RGB in [0, 1].
    residual : Tensor (B, 3, H, W)
        :math:`r`, :math:`|r| \\le` :data:`RESIDUAL_MAX` :math:`(1 - t)`.
    foggy_linear : Tensor (B, 3, H, W)
        :math:`I = tR + (1-t)L + r` (not clipped).
    """

    clear_linear: Any
    distance_m: Any
    beta_per_m: Any
    transmittance: Any
    airlight_linear: Any
    residual: Any
    foggy_linear: Any

    @property
    def foggy_srgb(self):
        """The foggy image sRGB-encoded, clipped to [0, 1] (B, 3, H, W)."""
        from fogsim.torch.functional import linear_to_srgb

        return linear_to_srgb(self.foggy_linear)


def compose_translation(clear_linear, distance_m, airlight_linear, residual_raw,
                        beta_per_m) -> TranslationOutputs:
    r"""The structured output: :math:`I = tR + (1-t)L + r` in linear light.

    .. math:: t = e^{-\beta d}, \qquad r = r_{max} \tanh(h) (1 - t)

    (Beer-Lambert and the single-scattering airlight of homogeneous fog,
    ``docs/physics.md#atmospheric-scattering-model-koschmieder``; :math:`r_{max}` =
    :data:`RESIDUAL_MAX`). The residual vanishes with the fog: zero density gives
    :math:`I = R` exactly.

    Parameters
    ----------
    clear_linear : Tensor (B, 3, H, W)
        :math:`R`, linear light.
    distance_m : Tensor (B, 1, H, W)
        :math:`d` (m), >= 0 (``inf``: the sky); NaN or a negative distance is refused.
    airlight_linear : Tensor (B, 3)
        :math:`L`, linear light.
    residual_raw : Tensor (B, 3, H, W)
        :math:`h`, unbounded.
    beta_per_m : Tensor (B,)
        :math:`\beta` (1/m), finite and >= 0; a negative, NaN or infinite value is refused
        (:class:`~fogsim.errors.FogsimInputError`).

    Returns
    -------
    TranslationOutputs
    """
    torch = _torch()
    from fogsim.torch.functional import transmittance

    for name, v in (("distance_m", distance_m), ("beta_per_m", beta_per_m)):
        if not torch.is_tensor(v) or not (v.is_floating_point() or v.dtype in (torch.int32, torch.int64)):
            raise FogsimInputError(f"{name}: expected a real tensor, got "
                                   f"{v.dtype if torch.is_tensor(v) else type(v).__name__}")
    # one device sync for both checks (t > 1 from a negative beta or distance is no fog)
    bad_b = ~torch.isfinite(beta_per_m) | (beta_per_m < 0)
    bad_d = torch.isnan(distance_m) | (distance_m < 0)
    if bool(bad_b.any() | bad_d.any()):
        if bool(bad_b.any()):
            raise FogsimInputError(f"beta_per_m: {int(bad_b.sum())} negative, NaN or infinite "
                                   "values; expected finite extinctions >= 0 (1/m)")
        raise FogsimInputError(f"distance_m: {int(bad_d.sum())} negative or NaN values; expected "
                               "distances >= 0 m (inf for the sky)")
    t = transmittance(distance_m, beta_per_m)
    L = airlight_linear[..., None, None]
    r = RESIDUAL_MAX * torch.tanh(residual_raw) * (1.0 - t)
    foggy = t * clear_linear + (1.0 - t) * L + r
    return TranslationOutputs(clear_linear, distance_m, beta_per_m, t, airlight_linear, r, foggy)


def defog_with(outputs: TranslationOutputs, foggy_linear=None, *, min_transmittance: float = 1e-6):
    r"""The analytic inverse of :func:`compose_translation`: :math:`R = (I - (1-t)L - r)/t`.

    Parameters
    ----------
    outputs : TranslationOutputs
        The translation (its transmittance, airlight and residual).
    foggy_linear : Tensor (B, 3, H, W), optional
        The foggy image to invert, linear light (default ``outputs.foggy_linear``: gives back
        ``outputs.clear_linear`` to rounding); e.g. the 8-bit output decoded again.
    min_transmittance : float
        :math:`t` is floored here in the division (pixels at :math:`t \approx 0`, the sky in dense
        fog, keep nothing of :math:`R`): a finite number in (0, 1].

    Returns
    -------
    Tensor (B, 3, H, W)
        The clear image in linear light.
    """
    torch = _torch()
    min_transmittance = real_scalar(min_transmittance, "min_transmittance", lo=0.0, hi=1.0,
                                    lo_open=True, expected="a floor of t in (0, 1], e.g. 1e-6")
    if not isinstance(outputs, TranslationOutputs):
        raise FogsimInputError(f"outputs: expected TranslationOutputs (compose_translation, "
                               f"run_structured), got {type(outputs).__name__}")
    I = outputs.foggy_linear if foggy_linear is None else foggy_linear
    t = outputs.transmittance
    L = outputs.airlight_linear[..., None, None]
    return (I - (1.0 - t) * L - outputs.residual) / torch.clamp(t, min=min_transmittance)


# -- networks ---------------------------------------------------------------------------------

def build_translator(kind: str = "structured", widths: tuple[int, ...] = WIDTHS,
                     cond_dim: int = COND_DIM):
    """A fresh (randomly initialised, from torch's global generator) translator module.

    ``kind="structured"``: ``forward(clear_srgb, z)`` returns the raw log-distance, the airlight
    and the raw residual (use :func:`run_structured` for :class:`TranslationOutputs`);
    ``kind="baseline"``: the foggy sRGB image. ``z`` is :func:`beta_feature`.
    """
    _torch()
    from fogsim.learn import _nets

    if kind not in KINDS:
        raise FogsimInputError(f"kind={kind!r}: expected one of {', '.join(KINDS)}")
    widths = tuple(int(w) for w in widths)
    if len(widths) < 2 or any(w < 1 for w in widths):
        raise FogsimInputError(f"widths={widths!r}: expected >= 2 positive channel counts")
    if kind == "baseline":
        return _nets.BaselineTranslator(widths, int(cond_dim))
    return _nets.StructuredTranslator(widths, int(cond_dim),
                                      tuple(math.log(v) for v in DISTANCE_BOUNDS_M),
                                      math.log(DISTANCE_INIT_M))


def size_multiple(model) -> int:
    """Image sides the model needs to be a multiple of (2 ** number of max-pools)."""
    return 2 ** (len(model.backbone.widths) - 1)


def run_structured(model, clear_srgb, beta_per_m) -> TranslationOutputs:
    """Run the structured translator on a batch: sRGB (B, 3, H, W) in [0, 1], extinction (B,)
    (1/m); H, W multiples of :func:`size_multiple`."""
    from fogsim.torch.functional import srgb_to_linear

    raw_d, airlight, raw_r = model(clear_srgb, beta_feature(beta_per_m))
    return compose_translation(srgb_to_linear(clear_srgb), distance_from_raw(raw_d), airlight,
                               raw_r, beta_per_m)


def run_model(model, clear_srgb, beta_per_m):
    """The foggy sRGB batch (B, 3, H, W) of either kind of translator."""
    if model.kind == "structured":
        return run_structured(model, clear_srgb, beta_per_m).foggy_srgb
    return model(clear_srgb, beta_feature(beta_per_m))


def parameter_count(model) -> int:
    return int(sum(p.numel() for p in model.parameters()))


def save_translator(model, path: str | Path, metadata: dict | None = None,
                    dtype: str = "float16") -> Path:
    """Write ``model``'s weights to a compressed ``.npz`` (atomically): the ``state_dict`` in
    ``dtype`` (float16 keeps the shipped files small) and a ``__meta__`` JSON record of the
    architecture (kind, widths, cond_dim) plus ``metadata``."""
    from fogsim.io.atomic import atomic_path

    arrays = {k: v.detach().cpu().numpy().astype(dtype) for k, v in model.state_dict().items()}
    meta = {"kind": model.kind, "widths": list(model.backbone.widths),
            "cond_dim": int(model.cond.net[0].out_features), **(metadata or {})}
    arrays["__meta__"] = np.array(json.dumps(meta))
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return path


_WEIGHTS_EXPECTED = ("expected a fogsim translator weights .npz (scripts/train_fog_translator.py, "
                     "save_translator) with a __meta__ JSON record (kind, widths, cond_dim) and "
                     "the network's arrays")
#: What reading a damaged archive (or one of its members) raises: a truncated or overwritten
#: zip, a bad CRC or deflate stream, a member that is no .npy, an object array (pickles refused).
_ARCHIVE_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)


def weights_metadata(path: str | Path | None = None) -> dict:
    """The ``__meta__`` record of a weights file (default the shipped structured weights).

    Parameters
    ----------
    path : path, optional
        A ``.npz`` of :func:`save_translator` (default :data:`DEFAULT_WEIGHTS`).

    Returns
    -------
    dict
        The record as stored (:func:`load_translator` checks its architecture keys).

    Raises
    ------
    FogsimInputError
        One line naming the file: missing, not (or a damaged) ``.npz``, no readable record.
    """
    p = Path(path) if path is not None else DEFAULT_WEIGHTS
    expected = _WEIGHTS_EXPECTED
    try:
        z = np.load(p, allow_pickle=False)
    except FileNotFoundError:
        raise FogsimInputError(f"{p}: weights file not found") from None
    except zipfile.BadZipFile:
        raise FogsimInputError(f"{p}: not a readable .npz archive (truncated or damaged zip); "
                               f"{expected}") from None
    except _ARCHIVE_ERRORS:
        raise FogsimInputError(f"{p}: not a .npz archive; {expected}") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise FogsimInputError(f"{p}: a single .npy array, not a .npz archive; {expected}")
    with z:
        files = list(z.files)
        meta = None
        if "__meta__" in files:
            try:
                meta = json.loads(str(z["__meta__"]))
            except _ARCHIVE_ERRORS:
                raise FogsimInputError(f"{p}: unreadable __meta__ record; {expected}") from None
    if "__meta__" not in files:
        names = ", ".join(files[:5]) + (", ..." if len(files) > 5 else "")
        raise FogsimInputError(f"{p}: no __meta__ record (arrays: {names or 'none'}); {expected}")
    if not isinstance(meta, dict):
        raise FogsimInputError(f"{p}: __meta__ is not a JSON object; {expected}")
    return meta


def _meta_int(meta: dict, key: str, path: Any, lo: int, hi: int, what: str) -> int:
    """``meta[key]`` as an int in ``[lo, hi]`` (a JSON integer, or a float without a fraction),
    else a one-line :class:`FogsimInputError` naming the file."""
    v = meta[key]
    if isinstance(v, float) and math.isfinite(v) and v == int(v):
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise FogsimInputError(f"{path}: __meta__ {key}={v!r}: expected {what}, an integer "
                               f"from {lo} to {hi}")
    return v


def architecture(meta: dict, path: Any = "weights") -> tuple[str, tuple[int, ...], int]:
    """``(kind, widths, cond_dim)`` of a weights record, checked.

    Parameters
    ----------
    meta : dict
        A ``__meta__`` record (:func:`weights_metadata`).
    path : path or str
        The file the record came from (named in the errors).

    Returns
    -------
    tuple
        ``kind`` (one of :data:`KINDS`), ``widths`` (2 to :data:`MAX_LEVELS` channel counts, each
        1 to :data:`MAX_CHANNELS`), ``cond_dim`` (1 to :data:`MAX_CHANNELS`).

    Raises
    ------
    FogsimInputError
        A key missing or a value of the wrong type or range, naming the file.
    """
    missing = [k for k in ("kind", "widths", "cond_dim") if k not in meta]
    if missing:
        raise FogsimInputError(f"{path}: weights file without its architecture record (__meta__ "
                               f"lacks {', '.join(missing)}; expected __meta__ keys kind, widths, "
                               "cond_dim)")
    kind = meta["kind"]
    if kind not in KINDS:
        raise FogsimInputError(f"{path}: __meta__ kind={kind!r}: expected one of "
                               f"{', '.join(KINDS)}")
    raw = meta["widths"]
    if not isinstance(raw, list) or not 2 <= len(raw) <= MAX_LEVELS:
        raise FogsimInputError(f"{path}: __meta__ widths={raw!r}: expected a list of 2 to "
                               f"{MAX_LEVELS} channel counts, e.g. {list(WIDTHS)}")
    if not all(isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= MAX_CHANNELS
               for w in raw):
        raise FogsimInputError(f"{path}: __meta__ widths={raw!r}: expected channel counts, "
                               f"integers from 1 to {MAX_CHANNELS}, e.g. {list(WIDTHS)}")
    widths = tuple(raw)
    cond_dim = _meta_int(meta, "cond_dim", path, 1, MAX_CHANNELS, "the density-embedding width")
    return kind, widths, cond_dim


def trained_work_width(meta: dict, path: Any = "weights") -> int:
    """The working width a weights record asks for (``work_width``, default :data:`WORK_WIDTH`),
    checked: an integer from 2 to :data:`MAX_WORK_SIDE` px, else a one-line
    :class:`FogsimInputError` naming ``path``."""
    if "work_width" not in meta:
        return WORK_WIDTH
    return _meta_int(meta, "work_width", path, 2, MAX_WORK_SIDE, "the training width in px")


def _state_arrays(path: str, kind: str, expected: dict) -> dict:
    """The network's arrays of a weights file as float32 tensors, checked against the
    ``expected`` shapes ``{name: shape}``: none missing or extra, numbers only, finite."""
    torch = _torch()
    arch = f"the {kind} translator of its __meta__ record"
    try:
        z = np.load(path, allow_pickle=False)
    except _ARCHIVE_ERRORS:
        raise FogsimInputError(f"{path}: not a readable .npz archive; "
                               f"{_WEIGHTS_EXPECTED}") from None
    state = {}
    with z:
        names = [k for k in z.files if k != "__meta__"]
        lost = [k for k in expected if k not in names]
        extra = [k for k in names if k not in expected]
        if lost or extra:
            what = "; ".join(part for part in (
                lost and f"{len(lost)} array(s) missing ({', '.join(lost[:3])}"
                         f"{', ...' if len(lost) > 3 else ''})",
                extra and f"{len(extra)} unknown array(s) ({', '.join(extra[:3])}"
                          f"{', ...' if len(extra) > 3 else ''})") if part)
            raise FogsimInputError(f"{path}: {what}; expected the {len(expected)} arrays of {arch}")
        for k in names:
            try:
                a = z[k]
            except _ARCHIVE_ERRORS:
                raise FogsimInputError(f"{path}: array {k!r} is unreadable (damaged archive or a "
                                       f"pickled object); {_WEIGHTS_EXPECTED}") from None
            if a.dtype.kind not in "fiu":
                raise FogsimInputError(f"{path}: array {k!r} holds {a.dtype} values; expected "
                                       "floating-point weights")
            if tuple(a.shape) != tuple(expected[k]):
                raise FogsimInputError(f"{path}: array {k!r} has shape {tuple(a.shape)}; expected "
                                       f"{tuple(expected[k])} for {arch}")
            with np.errstate(over="ignore", invalid="ignore"):
                a32 = a.astype(np.float32)
            if not np.isfinite(a32).all():
                raise FogsimInputError(f"{path}: array {k!r} holds NaN or infinite values (or "
                                       "beyond float32's range); expected finite weights")
            state[k] = torch.from_numpy(a32)
    return state


@functools.lru_cache(maxsize=4)
def _load_cached(path: str, mtime_ns: int):
    torch = _torch()
    meta = weights_metadata(path)
    kind, widths, cond_dim = architecture(meta, path)
    trained_work_width(meta, path)
    with torch.device("meta"):  # the expected shapes, without allocating a network yet
        shapes = {k: tuple(v.shape) for k, v in build_translator(kind, widths, cond_dim)
                  .state_dict().items()}
    state = _state_arrays(path, kind, shapes)  # the file's arrays bound the network's size
    model = build_translator(kind, widths, cond_dim)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise FogsimInputError(f"{path}: weights do not fit the {kind} translator "
                               f"({' '.join(str(exc).split())[:160]})") from None
    model.eval()
    return model


def load_translator(weights: str | Path | None = None):
    """The translator of a weights file (default :data:`DEFAULT_WEIGHTS`), in eval mode; cached
    per file and modification time."""
    _torch()
    p = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if not p.is_file():
        raise FogsimInputError(f"{p}: weights file not found"
                               + (" (rebuild: see docs/learned_fog.md)" if weights is None else ""))
    return _load_cached(str(p.resolve()), p.stat().st_mtime_ns)


# -- images -------------------------------------------------------------------------------------

def working_size(height: int, width: int, work_width: int = WORK_WIDTH,
                 multiple: int = SIZE_MULTIPLE) -> tuple[int, int]:
    """(h, w) the network runs at: width ``work_width`` (rounded to ``multiple``), the height
    keeping the aspect ratio, rounded to ``multiple`` (at least ``multiple``)."""
    w = max(multiple, int(round(work_width / multiple)) * multiple)
    h = max(multiple, int(round(height * w / width / multiple)) * multiple)
    return h, w


def check_working_size(height: int, width: int, work_width: int = WORK_WIDTH,
                       multiple: int = SIZE_MULTIPLE) -> tuple[int, int]:
    """:func:`working_size`, refused (one-line :class:`FogsimInputError` naming ``image``, its
    size and the bound) where a side exceeds :data:`MAX_WORK_SIDE`: an image far taller than
    wide would otherwise run the network at a height of millions of pixels."""
    h, w = working_size(height, width, work_width, multiple)
    if h > MAX_WORK_SIDE or w > MAX_WORK_SIDE:
        ratio = MAX_WORK_SIDE / max(w, 1)
        raise FogsimInputError(
            f"image: {width}x{height} px would run the network at {w}x{h} px (working width "
            f"{w} px, the height following the aspect ratio); expected a working size of at most "
            f"{MAX_WORK_SIDE} px a side, i.e. an image at most {ratio:.4g} times as tall as wide "
            "at this working width: crop or split it")
    return h, w


def check_mor(mor_m: Any, name: str = "mor_m") -> float:
    """``mor_m`` as a float: finite and at least :data:`MIN_MOR_M`.

    Parameters
    ----------
    mor_m : float
        Requested meteorological optical range (m).
    name : str
        How the errors name the parameter.

    Returns
    -------
    float

    Raises
    ------
    FogsimInputError
        Not a finite number, or below :data:`MIN_MOR_M` (one line).
    """
    ok = (isinstance(mor_m, (int, float, np.floating, np.integer))
          and not isinstance(mor_m, (bool, np.bool_)))
    trained = f"trained on {MOR_RANGE_M[0]:g}-{MOR_RANGE_M[1]:g} m"
    if not ok or not math.isfinite(mor_m) or not mor_m > 0:
        raise FogsimInputError(f"{name}={mor_m!r}: expected a finite visibility >= "
                               f"{MIN_MOR_M:g} m ({trained})")
    if mor_m < MIN_MOR_M:
        raise FogsimInputError(f"{name}={float(mor_m):g}: expected a visibility >= {MIN_MOR_M:g} m "
                               f"(no fog is that dense; {trained})")
    return float(mor_m)


@dataclass(frozen=True)
class Translation:
    """A translated image (numpy, the input's resolution).

    Attributes
    ----------
    foggy : ndarray (H, W, 3) uint8
        The foggy image, sRGB.
    distance_m, transmittance : ndarray (H, W) float32 or None
        Predicted ray distance (m) and :math:`t = e^{-\\beta d}` (None for the baseline).
    airlight_linear : ndarray (3,) or None
        Predicted airlight, linear RGB.
    mor_m, beta_per_m : float
    kind : str
        ``"structured"`` or ``"baseline"``.
    working_size : tuple of int
        (h, w) the network ran at.
    """

    foggy: np.ndarray
    distance_m: np.ndarray | None
    transmittance: np.ndarray | None
    airlight_linear: np.ndarray | None
    mor_m: float
    beta_per_m: float
    kind: str
    working_size: tuple[int, int]


def _check_image(image: Any) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise FogsimInputError(f"image: expected an (H, W, 3) uint8 sRGB image, got "
                               f"{img.dtype} {img.shape}")
    if img.shape[0] < 2 or img.shape[1] < 2:
        raise FogsimInputError(f"image: {img.shape[1]}x{img.shape[0]} px is too small (>= 2x2)")
    return img


def _check_finite(source: str, mor_m: float, *tensors) -> None:
    """Refuse a network output with NaN or infinite values (one line naming the weights):
    never encode them into an image."""
    torch = _torch()
    if not all(bool(torch.isfinite(t).all()) for t in tensors):
        raise FogsimInputError(f"{source}: the translator produced NaN or infinite values for "
                               f"mor_m={mor_m:g}; expected finite weights of a trained network")


def translate(image: Any, mor_m: float, *, weights: str | Path | None = None, model: Any = None,
              work_width: int | None = None) -> Translation:
    r"""Fog a clear image without depth with a learned translator.

    The image is resized (area) to the working size (:func:`working_size`, width
    :data:`WORK_WIDTH` unless the weights record another), the network predicts the fog
    parameters there; for the structured translator the log-distance and the raw residual are
    upsampled bilinearly to the input's resolution and composed there with the original pixels
    (:func:`compose_translation`, 8-bit output: the nearest sRGB code of the linear value), so
    the output keeps the input's detail. The baseline's foggy image is upsampled as it is.

    Parameters
    ----------
    image : ndarray (H, W, 3) uint8
        Clear image, sRGB.
    mor_m : float
        Requested meteorological optical range (m), :math:`\beta = -\ln 0.05 / V`: finite and
        at least :data:`MIN_MOR_M` (1 m), with an :class:`ExtrapolationWarning` outside the
        training range :data:`MOR_RANGE_M`.
    weights : path, optional
        A ``.npz`` of ``scripts/train_fog_translator.py`` (default :data:`DEFAULT_WEIGHTS`).
    model : torch.nn.Module, optional
        A translator instead of ``weights`` (e.g. :func:`build_translator`).
    work_width : int, optional
        Override the working width (px), 2 to :data:`MAX_WORK_SIDE`.

    Returns
    -------
    Translation

    Raises
    ------
    FogsimInputError
        A bad image, density or working width; a working size above :data:`MAX_WORK_SIDE` a
        side (:func:`check_working_size`); a missing or damaged weights file; a network that
        produces NaN or infinite values (all one line).
    """
    torch = _torch()
    import cv2

    from fogsim.physics.visibility import mor_to_extinction
    from fogsim.torch.functional import decode_srgb_u8, linear_to_srgb_u8

    img = _check_image(image)
    mor_m = check_mor(mor_m)
    if not MOR_RANGE_M[0] <= mor_m <= MOR_RANGE_M[1]:
        warnings.warn(f"mor_m={mor_m:g} lies outside the training range "
                      f"{MOR_RANGE_M[0]:g}-{MOR_RANGE_M[1]:g} m (extrapolation)",
                      ExtrapolationWarning, stacklevel=2)
    beta = float(mor_to_extinction(mor_m))
    source = "model"
    ww = WORK_WIDTH
    if model is None:
        model = load_translator(weights)
        source = str(Path(weights) if weights is not None else DEFAULT_WEIGHTS)
        ww = trained_work_width(weights_metadata(weights), source)
    elif not (isinstance(model, torch.nn.Module) and getattr(model, "kind", None) in KINDS):
        raise FogsimInputError(f"model={type(model).__name__}: expected a translator (a "
                               "torch.nn.Module from build_translator or load_translator) or None")
    if work_width is not None:
        ok = isinstance(work_width, (int, np.integer)) and not isinstance(work_width, bool)
        if not ok or not 2 <= work_width <= MAX_WORK_SIDE:
            raise FogsimInputError(f"work_width={work_width!r}: expected an integer from 2 to "
                                   f"{MAX_WORK_SIDE} px")
        ww = int(work_width)
    H, W = img.shape[:2]
    h, w = check_working_size(H, W, ww, size_multiple(model))
    small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    x = torch.from_numpy(np.ascontiguousarray(small.transpose(2, 0, 1))[None]).float() / 255.0
    b = torch.tensor([beta], dtype=torch.float32)
    with torch.no_grad():
        if model.kind == "baseline":
            out = model(x, beta_feature(b))
            _check_finite(source, mor_m, out)
            out = out[0].numpy().transpose(1, 2, 0)
            up = cv2.resize(out.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
            foggy = np.clip(np.floor(up * 255.0 + 0.5), 0, 255).astype(np.uint8)
            return Translation(foggy, None, None, None, float(mor_m), beta, "baseline", (h, w))
        raw_d, airlight, raw_r = model(x, beta_feature(b))
        _check_finite(source, mor_m, raw_d, airlight, raw_r)
        lo, hi = (math.log(v) for v in DISTANCE_BOUNDS_M)
        log_d = (lo + (hi - lo) * torch.sigmoid(raw_d))[0, 0].numpy()
        log_d_up = cv2.resize(log_d.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
        r_up = cv2.resize(raw_r[0].numpy().transpose(1, 2, 0).astype(np.float32), (W, H),
                          interpolation=cv2.INTER_LINEAR)
        clear_lin = decode_srgb_u8(torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)))[None],
                                   torch.float32)
        d = torch.from_numpy(np.exp(log_d_up))[None, None]
        res = compose_translation(clear_lin, d, airlight,
                                  torch.from_numpy(np.ascontiguousarray(r_up.transpose(2, 0, 1)))[None], b)
        foggy = linear_to_srgb_u8(res.foggy_linear)[0].numpy().transpose(1, 2, 0)
    return Translation(np.ascontiguousarray(foggy), d[0, 0].numpy().astype(np.float32),
                       res.transmittance[0, 0].numpy().astype(np.float32),
                       airlight[0].numpy().astype(np.float64), float(mor_m), beta, "structured", (h, w))
