"""Fog density from one image without depth: a small CNN regressor of log(MOR).

An AlexNet/VGG-style network (a 5x5 stride-2 stem and three 3x3 stages, each convolution with
batch norm, ReLU and a 2x2 max-pool, 16-64 channels, then a 512 -> 128 -> 2 head; 127 k
parameters) looks at the whole image resized to a fixed
:data:`INPUT_SIZE` (128 x 64 px, sRGB values in [0, 1]) and predicts a Gaussian over
:math:`y = \\ln(\\mathrm{MOR} / 1\\,\\mathrm{m})`: its mean :math:`\\mu` and log standard deviation
:math:`s`. It was trained (``scripts/train_fog_regressor.py``, ``docs/estimate_cnn.md``) with the
Gaussian negative log-likelihood

.. math:: \\mathcal{L} = \\tfrac12 e^{-2s} (y - \\mu)^2 + s

(Nix & Weigend 1994) on fogsim-generated foggy street scenes, MOR 20-1000 m, so the estimate is
:math:`\\widehat{\\mathrm{MOR}} = e^{\\mu}` with the interval :math:`e^{\\mu \\pm z\\,e^{s}}`
and :math:`\\beta = -\\ln(0.05) / \\mathrm{MOR}` (Koschmieder, 5 % contrast;
:func:`fogsim.physics.visibility.mor_to_extinction`). The interval is the network's own
(aleatoric) spread; its coverage on held-out path-traced frames is in ``docs/estimate_cnn.md``.

The weights ship with the package (``fogsim/estimate/weights/fog_regressor.npz``, float32 arrays
of the torch ``state_dict``; the recipe, seed, command and held-out metrics in
``fog_regressor.json`` beside them). torch is imported only when the network is needed
(``pip install 'fogsim[torch]'``); without it :class:`~fogsim.errors.FogsimDependencyError`.

>>> import numpy as np
>>> from fogsim.estimate.cnn import estimate_mor_cnn   # doctest: +SKIP
>>> est = estimate_mor_cnn(foggy_uint8)                 # doctest: +SKIP
>>> est.mor_m, est.mor_ci95                             # doctest: +SKIP
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.physics.checks import int_scalar, native, real_scalar

#: Network input (width, height) in pixels: every image is resized to it (``cv2.INTER_AREA``).
INPUT_SIZE = (128, 64)
#: Channels of the stem and the three 3x3 stages, and the width of the hidden layer.
WIDTHS = (16, 32, 64, 64)
HIDDEN = 128
#: Centre of the output: ln(MOR) = LOG_MOR_CENTER + raw output (ln 141 m, the log-midpoint of
#: the 20-1000 m training range).
LOG_MOR_CENTER = 0.5 * (math.log(20.0) + math.log(1000.0))
#: Bounds of the predicted log standard deviation of ln(MOR).
LOG_SIGMA_BOUNDS = (-4.0, 1.5)
#: The shipped weights (package data).
WEIGHTS_DIR = Path(__file__).with_name("weights")
DEFAULT_WEIGHTS = WEIGHTS_DIR / "fog_regressor.npz"
#: Below this standard deviation of the network input's luminance (sRGB [0, 1]; about 1.3 8-bit
#: codes) an image is nearly constant (black, white, a flat grey): it shows no scene whose fading
#: the network could read, and its estimate is flagged ``weak_signal``.
MIN_LUMINANCE_STD = 0.005


def _torch():
    """torch, or a one-line :class:`FogsimDependencyError` saying what to install."""
    try:
        import torch
    except ImportError:
        raise FogsimDependencyError("fogsim.estimate.cnn needs PyTorch: pip install "
                                    "'fogsim[torch]' (or pip install torch)") from None
    return torch


def build_network(widths: tuple[int, ...] = WIDTHS, hidden: int = HIDDEN):
    """The regressor as a fresh (randomly initialised) ``torch.nn.Module``.

    ``forward(x)`` takes (N, 3, 64, 128) float sRGB values in [0, 1] and returns (N, 2):
    the mean of ln(MOR) and the log standard deviation (clamped to :data:`LOG_SIGMA_BOUNDS`).
    """
    torch = _torch()
    nn = torch.nn
    w_in, h_in = INPUT_SIZE
    n_down = len(widths) + 1  # the stem's stride and one pool per stage
    if len(widths) < 1 or w_in % 2 ** n_down or h_in % 2 ** n_down:
        raise FogsimInputError(f"widths={widths!r}: {n_down} halvings do not divide the "
                               f"input {w_in}x{h_in}")

    class FogRegressor(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            # AlexNet-style stem: 5x5 stride 2, then 3x3 stages; every stage ends in a 2x2 max-pool
            layers: list[Any] = [nn.Conv2d(3, widths[0], 5, stride=2, padding=2, bias=False),
                                 nn.BatchNorm2d(widths[0]), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c = widths[0]
            for w in widths[1:]:
                layers += [nn.Conv2d(c, w, 3, padding=1, bias=False), nn.BatchNorm2d(w),
                           nn.ReLU(inplace=True), nn.MaxPool2d(2)]
                c = w
            self.features = nn.Sequential(*layers)
            n_flat = c * (h_in // 2 ** n_down) * (w_in // 2 ** n_down)
            self.head = nn.Sequential(nn.Flatten(), nn.Linear(n_flat, hidden), nn.ReLU(inplace=True),
                                      nn.Linear(hidden, 2))

        def forward(self, x):
            out = self.head(self.features((x - 0.5) * 4.0))
            mu = out[:, 0] + LOG_MOR_CENTER
            log_sigma = out[:, 1].clamp(*LOG_SIGMA_BOUNDS)
            return torch.stack([mu, log_sigma], dim=1)

    return FogRegressor()


def gaussian_nll(pred, y):
    """Mean Gaussian negative log-likelihood of ``y`` (ln MOR) under ``pred`` = (mu, log sigma),
    without the constant: ``0.5 exp(-2 s) (y - mu)^2 + s``."""
    mu, s = pred[:, 0], pred[:, 1]
    return (0.5 * (y - mu) ** 2 * (-2.0 * s).exp() + s).mean()


def preprocess(image_srgb: Any, name: str = "image_srgb") -> np.ndarray:
    """Images -> the network's input: (N, 3, 64, 128) float32 sRGB values in [0, 1].

    Parameters
    ----------
    image_srgb : ndarray (H, W, 3) or (N, H, W, 3)
        sRGB-encoded: uint8, uint16 (value / 65535) or float in [0, 1]; resized to
        :data:`INPUT_SIZE` with ``cv2.INTER_AREA`` (area averaging when shrinking).
    name : str
        The parameter name in error messages.
    """
    import cv2

    a = native(np.asarray(image_srgb))
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[-1] != 3 or a.shape[0] == 0:
        raise FogsimInputError(f"{name}: expected an (H, W, 3) sRGB image or an (N, H, W, 3) "
                               f"batch, got shape {np.asarray(image_srgb).shape}")
    if min(a.shape[1:3]) < 2:
        raise FogsimInputError(f"{name}: {a.shape[2]}x{a.shape[1]} px is too small; expected at "
                               "least 2x2 px (the network resizes to "
                               f"{INPUT_SIZE[0]}x{INPUT_SIZE[1]})")
    if a.dtype == np.uint8:
        f = a.astype(np.float32) / 255.0
    elif a.dtype == np.uint16:
        f = a.astype(np.float32) / 65535.0
    elif np.issubdtype(a.dtype, np.floating):
        f = a.astype(np.float32)
        if not np.isfinite(f).all():
            raise FogsimInputError(f"{name}: NaN or infinite values; expected sRGB values in [0, 1]")
        if f.min() < 0.0 or f.max() > 1.0:
            raise FogsimInputError(f"{name}: float values in [{f.min():.3g}, {f.max():.3g}]; "
                                   "expected sRGB-encoded values in [0, 1] (uint8 as read)")
    else:
        raise FogsimInputError(f"{name}: dtype {a.dtype}; expected uint8, uint16 or float sRGB")
    w, h = INPUT_SIZE
    if f.shape[1:3] != (h, w):
        f = np.stack([cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in f])
    return np.ascontiguousarray(f.transpose(0, 3, 1, 2))


def state_to_arrays(model) -> dict[str, np.ndarray]:
    """The ``state_dict`` as numpy arrays (float32 parameters and statistics, int64 counters)."""
    return {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def weights_metadata(path: str | Path | None = None) -> dict:
    """The JSON record beside a weights file (training command, seed, recipe, metrics), or {}."""
    p = Path(path) if path is not None else DEFAULT_WEIGHTS
    meta = p.with_suffix(".json")
    if not meta.is_file():
        return {}
    try:
        rec = json.loads(meta.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FogsimInputError(f"{meta}: the weights' record is not valid JSON ({exc})") from None
    if not isinstance(rec, dict):
        raise FogsimInputError(f"{meta}: the weights' record must be a JSON object")
    return rec


@functools.lru_cache(maxsize=4)
def _load_cached(path: str, mtime_ns: int):
    torch = _torch()
    meta = weights_metadata(path)
    arch = meta.get("architecture", {})
    widths = tuple(arch.get("widths", WIDTHS))
    hidden = int(arch.get("hidden", HIDDEN))
    if tuple(arch.get("input_size", INPUT_SIZE)) != INPUT_SIZE:
        raise FogsimInputError(f"{path}: trained for input {arch['input_size']}, this fogsim "
                               f"uses {INPUT_SIZE}")
    model = build_network(widths, hidden)
    import zipfile

    want = "the fog regressor's .npz weights (scripts/train_fog_regressor.py)"
    if not zipfile.is_zipfile(path):
        raise FogsimInputError(f"{path}: not a .npz archive; expected {want}")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise FogsimInputError(f"{path}: not a readable .npz archive ({' '.join(str(exc).split())}); "
                               f"expected {want}") from None
    own = model.state_dict()
    if set(arrays) != set(own) or any(arrays[k].shape != tuple(own[k].shape) for k in own):
        raise FogsimInputError(f"{path}: the arrays do not match the network (widths {widths}, "
                               f"hidden {hidden})")
    model.load_state_dict({k: torch.from_numpy(np.array(arrays[k])) for k in own})
    model.eval()
    return model


def load_regressor(weights: str | Path | None = None):
    """The trained network (eval mode), loaded once per file: the shipped weights by default.

    Parameters
    ----------
    weights : path, optional
        A ``.npz`` written by ``scripts/train_fog_regressor.py`` (its architecture is read from
        the ``.json`` beside it, when present).
    """
    p = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if not p.is_file():
        raise FogsimInputError(f"weights={str(p)!r}: file not found (rebuild the shipped weights "
                               "with scripts/train_fog_regressor.py)")
    return _load_cached(str(p.resolve()), p.stat().st_mtime_ns)


@dataclass(frozen=True)
class CnnEstimate:
    """The CNN's fog estimate of one image (floats) or a batch (arrays of shape (N,)).

    Attributes
    ----------
    mor_m : float or ndarray
        Meteorological optical range (m, 5 % contrast): ``exp(mu)``.
    mor_ci95 : (low, high)
        The interval ``exp(mu -+ z sigma)`` at ``level`` (95 % by default).
    beta_per_m : float or ndarray
        Extinction ``-ln(0.05) / mor_m`` (1/m).
    log_mor_sigma : float or ndarray
        The predicted standard deviation of ln(MOR).
    level : float
        Confidence level of the interval.
    method : str
        ``"cnn"``.
    flags : tuple of str (a tuple of such tuples for a batch)
        ``"weak_signal"``: the image is nearly constant (the luminance of the network's input
        varies by less than :data:`MIN_LUMINANCE_STD`: black, white, a flat grey); the network
        still answers, but nothing in the image supports the estimate.
    """

    mor_m: Any
    mor_ci95: tuple[Any, Any]
    beta_per_m: Any
    log_mor_sigma: Any
    level: float = 0.95
    method: str = "cnn"
    flags: tuple = ()

    def to_dict(self) -> dict:
        """JSON-friendly fields (lists for a batch)."""
        batch = bool(np.ndim(self.mor_m))
        conv = (lambda v: np.asarray(v).tolist()) if batch else float
        flags = [list(f) for f in self.flags] if batch else list(self.flags)
        return {"mor_m": conv(self.mor_m), "mor_ci95": [conv(self.mor_ci95[0]), conv(self.mor_ci95[1])],
                "beta_per_m": conv(self.beta_per_m), "log_mor_sigma": conv(self.log_mor_sigma),
                "level": self.level, "method": self.method, "flags": flags}


def input_flags(x: np.ndarray) -> list[tuple[str, ...]]:
    """The warnings of each image of a network input (N, 3, H, W) (:attr:`CnnEstimate.flags`)."""
    y = 0.2126 * x[:, 0] + 0.7152 * x[:, 1] + 0.0722 * x[:, 2]
    spread = y.reshape(len(y), -1).std(axis=1)
    return [("weak_signal",) if float(v) < MIN_LUMINANCE_STD else () for v in spread]


def predict_log_mor(image_srgb: Any, *, weights: str | Path | None = None, model: Any = None,
                    batch_size: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Raw network outputs (mu, sigma) of ln(MOR) for an image or a batch, as (N,) arrays."""
    return _predict(preprocess(image_srgb), weights, model, batch_size)


def _predict(x: np.ndarray, weights: str | Path | None, model: Any,
             batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(mu, sigma) of ln(MOR) of a preprocessed (N, 3, H, W) input."""
    torch = _torch()
    net = model if model is not None else load_regressor(weights)
    batch_size = int_scalar(batch_size, "batch_size", lo=1, expected="an int >= 1")
    outs = []
    with torch.no_grad():
        for i in range(0, len(x), batch_size):
            outs.append(net(torch.from_numpy(x[i:i + batch_size])).numpy().astype(np.float64))
    out = np.concatenate(outs)
    return out[:, 0], np.exp(out[:, 1])


def estimate_mor_cnn(image_srgb: Any, *, weights: str | Path | None = None, level: float = 0.95,
                     batch_size: int = 64) -> CnnEstimate:
    """MOR of fog from one image (or a batch) without depth, by the shipped CNN.

    Parameters
    ----------
    image_srgb : ndarray (H, W, 3) or (N, H, W, 3)
        sRGB-encoded image(s): uint8, uint16 or float in [0, 1]; any size (resized to
        :data:`INPUT_SIZE`; a 2:1 street view like the training data works best).
    weights : path, optional
        Another ``.npz`` from ``scripts/train_fog_regressor.py`` (default: the shipped weights).
    level : float
        Confidence level of the interval, in (0, 1).
    batch_size : int
        Images per forward pass.

    Returns
    -------
    CnnEstimate
        Floats for one image, (N,) arrays for a batch.

    Notes
    -----
    :math:`\\widehat{\\mathrm{MOR}} = e^{\\mu}`, interval :math:`e^{\\mu \\pm z_{(1+level)/2}\\,\\sigma}`
    with the network's Gaussian over :math:`\\ln \\mathrm{MOR}`; :math:`\\beta = -\\ln 0.05 /
    \\mathrm{MOR}` (``docs/physics.md#visibility-mor-and-contrast``). Trained on MOR 20-1000 m: a
    clear image reads as roughly the top of that range, not as infinite visibility. A nearly
    constant image (black, white) is flagged ``weak_signal`` (:attr:`CnnEstimate.flags`).
    """
    from scipy.stats import norm

    from fogsim.physics.visibility import mor_to_extinction

    level = real_scalar(level, "level", lo=0.0, hi=1.0, lo_open=True, hi_open=True,
                        expected="a confidence level in (0, 1)")
    single = np.ndim(image_srgb) == 3
    x = preprocess(image_srgb)
    mu, sigma = _predict(x, weights, None, batch_size)
    flags = input_flags(x)
    z = float(norm.ppf(0.5 + 0.5 * float(level)))
    mor, lo, hi = np.exp(mu), np.exp(mu - z * sigma), np.exp(mu + z * sigma)
    beta = np.asarray(mor_to_extinction(mor), np.float64)
    if single:
        return CnnEstimate(float(mor[0]), (float(lo[0]), float(hi[0])), float(beta.reshape(-1)[0]),
                           float(sigma[0]), float(level), flags=flags[0])
    return CnnEstimate(mor, (lo, hi), beta, sigma, float(level), flags=tuple(flags))
