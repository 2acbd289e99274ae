r"""Batched PyTorch fog transform: :class:`FogParameterSampler` and the :class:`PhysicalFog` module.

Kornia-style split: parameters are *sampled* by :meth:`FogParameterSampler.generate_parameters`
(a dict of tensors, seeded by a ``torch.Generator``) and *applied* by :meth:`PhysicalFog.apply`
(deterministic, differentiable in ``beta_per_m`` and ``airlight``). :meth:`PhysicalFog.forward`
does both and returns the foggy batch together with the parameters that were applied, ready to
be logged.

Model (``docs/physics.md#atmospheric-scattering-model-koschmieder``, ``#reference-distance-convention``,
``#beer-lambert-transmittance``; ``docs/reference_algorithms.md#atmospheric-light``, ``#composition-and-8-bit-output``):

.. math:: I = t\,R + (1 - t)\,L, \qquad t = e^{-\beta D}, \qquad \mathrm{MOR} = \ln 20/\beta

with the clear batch :math:`R`, ray distance :math:`D` (from z-depth and intrinsics, or given),
and the airlight :math:`L` given or estimated per image with the Foggy Cityscapes estimator.
``mode="reference"`` composes on sRGB values with the reference distance convention (1-based grid,
fx for both axes), as Foggy Synscapes does (no transmittance refinement); ``mode="physical"``
composes in linear light with the physical distance convention, like ``fogsim.image.fog_image``
in its default mode.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from fogsim.augment._checks import (
    check_dark_channel_window,
    check_depth_stats,
    check_float_image_stats,
    check_probability,
)
from fogsim.augment.samplers import FogDensitySampler, density_sampler
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar
from fogsim.physics.fog import ANGSTROM_EXPONENT_RANGE
from fogsim.physics.checks import int_scalar
from fogsim.physics.fog import REFERENCE_WAVELENGTH_NM, RGB_WAVELENGTHS_NM
from fogsim.physics.visibility import CONTRAST_MOR
from fogsim.torch import functional as F

__all__ = ["FogParameterSampler", "PhysicalFog", "params_to_records"]

#: Policies for unknown depth pixels, as :class:`fogsim.image.FogConfig` ``invalid``.
INVALID_POLICIES = ("nearest", "error")

#: Half-precision image dtypes: computed in float32, cast back on output.
HALF_DTYPES = (torch.float16, torch.bfloat16)


def _check_beta_stats(n_nonfinite: int, bmin: float) -> None:
    """Refuse NaN / inf or negative extinction coefficients (t > 1 would amplify the image)."""
    if n_nonfinite:
        raise FogsimInputError(f"params['beta_per_m']: {int(n_nonfinite)} NaN or inf values; "
                               "expected finite extinction coefficients >= 0 (1/m)")
    if bmin < 0:
        raise FogsimInputError(f"params['beta_per_m']: negative values (min {bmin:g}); expected "
                               "extinction coefficients >= 0 (1/m)")


def _check_airlight_stats(lo: float, hi: float, name: str) -> None:
    if not (lo >= 0 and hi <= 1):  # NaN fails both
        raise FogsimInputError(f"{name}: expected values in [0, 1], got min {lo:g}, max {hi:g} "
                               "(sRGB-encoded; scale 8-bit values by 1/255)")


def _check_given_airlight(airlight: Any, name: str = "airlight") -> Any:
    """A given airlight's values (sRGB-encoded, in [0, 1]), read on the host: plain values on
    every call, a tensor once, at construction (per call a tensor is part of the value scan)."""
    if isinstance(airlight, torch.Tensor):
        vals = airlight.detach().to("cpu", torch.float64).numpy()
    else:
        try:
            vals = np.asarray(airlight, dtype=np.float64)
        except (TypeError, ValueError):
            raise FogsimInputError(f"{name}={airlight!r}: expected 'reference' or R,G,B in [0, 1]") from None
    if vals.size == 0:
        raise FogsimInputError(f"{name}={airlight!r}: expected 'reference' or R,G,B in [0, 1]")
    _check_airlight_stats(float(vals.min()), float(vals.max()), name)  # NaN: min is NaN
    return airlight if isinstance(airlight, torch.Tensor) else vals


def check_depth_dtype(dtype: torch.dtype) -> None:
    """Refuse an integer (or bool) depth: raw sensor units are not metres; and a complex one."""
    if dtype.is_complex:
        raise FogsimInputError(f"depth: dtype {dtype}; expected float metres")
    if not dtype.is_floating_point:
        raise FogsimInputError(f"depth: integer dtype {dtype}; expected float metres "
                               "(convert raw sensor units first, e.g. KITTI uint16 / 256)")


def _batch_size(batch_shape: Any) -> int:
    """B of ``batch_shape``: an int, or a shape ``(B, ...)`` (``images.shape``)."""
    first = batch_shape
    if isinstance(batch_shape, (tuple, list, torch.Size)):
        if len(batch_shape) == 0:
            raise FogsimInputError(f"batch_shape={batch_shape!r}: expected an int B >= 1 or a "
                                   "shape (B, ...)")
        first = batch_shape[0]
    return int_scalar(first, "batch_shape", lo=1,
                      expected="an int B >= 1 or a shape (B, ...) (a batch of >= 1)")


def _check_generator(generator: Any) -> torch.Generator | None:
    if generator is None or isinstance(generator, torch.Generator):
        return generator
    raise FogsimInputError(f"generator={generator!r}: expected a torch.Generator or None")


class FogParameterSampler:
    """Draws per-sample fog parameters from a fog-density distribution.

    Parameters
    ----------
    beta : sampler spec
        A :mod:`fogsim.augment` sampler or curriculum (``UniformMOR``, ``LogUniformBeta``,
        ``DiscreteBeta``, ``FixedBeta``, ``Curriculum``...), a plain dict such as ``{"type":
        "UniformMOR", "low_m": 150, "high_m": 600}``, a fixed beta in 1/m, or
        ``"foggy_cityscapes"`` (beta in {0.005, 0.01, 0.02} 1/m, equally likely; the default).
    p : float
        Probability that a sample gets fog; the others get beta = 0 (the identity).
    mor_range, beta_range : (low, high), optional
        Instead of ``beta``: MOR uniform in metres, or beta uniform in 1/m.
    """

    def __init__(self, beta: Any = None, p: float = 1.0, *, mor_range: Any = None,
                 beta_range: Any = None) -> None:
        self.beta: FogDensitySampler = density_sampler(beta, mor_range=mor_range, beta_range=beta_range)
        self.p = check_probability(p)

    def generate_parameters(self, batch_shape: torch.Size | tuple[int, ...] | int,
                            generator: torch.Generator | None = None,
                            device: torch.device | str | None = None) -> dict[str, torch.Tensor]:
        """Per-sample parameters for a batch.

        ``u ~ U[0, 1)`` is drawn with ``generator`` on the generator's device (the default
        generator on ``device`` when None) and mapped through the sampler's quantile function;
        the result is moved to ``device``. One uniform per sample for beta, then, when p < 1,
        one for the apply decision.

        Returns
        -------
        dict with ``beta_per_m`` (B,) float64 (0 where not applied), ``mor_m`` (B,) float64
        (the MOR, ln 20 / beta, whatever contrast the sampler states its densities at; inf where
        not applied), ``visibility_m`` (B,) (-ln(contrast) / beta) only for a sampler stated at
        another contrast than 0.05, and ``applied`` (B,) bool: drawn for fog (probability
        ``p``) *and* beta > 0, so a beta = 0 draw (a clear curriculum stage) is logged as not
        applied, as the kornia and LiDAR augmentors log it.
        """
        g = _check_generator(generator)
        bsz = _batch_size(batch_shape)
        dev = torch.device(device) if device is not None else torch.device("cpu")
        gdev = g.device if g is not None else dev
        u = torch.rand(bsz, generator=g, dtype=torch.float64, device=gdev)
        beta = torch.as_tensor(self.beta.quantile_beta(u), dtype=torch.float64)
        if self.p < 1.0:
            applied = torch.rand(bsz, generator=g, dtype=torch.float64, device=gdev) < self.p
        else:
            applied = torch.ones(bsz, dtype=torch.bool, device=gdev)
        beta = torch.where(applied, beta, torch.zeros_like(beta)).to(dev)
        applied = applied.to(dev) & (beta > 0)  # a beta = 0 draw (a clear stage) is no fog
        return {"beta_per_m": beta, **_visibility_params(beta, self.beta.contrast), "applied": applied}

    def config(self) -> dict:
        return {"beta": self.beta.config(), "p": self.p}


def _visibility_params(beta: torch.Tensor, contrast: float) -> dict[str, torch.Tensor]:
    """``mor_m`` (ln 20 / beta: the MOR, as :attr:`fogsim.physics.Fog.mor_m`) and, for densities
    stated at another contrast, ``visibility_m`` at it (as ``Fog.stated()`` records them): a
    sampler at 2 % contrast logged its 2 % visual range as ``mor_m`` (30 % above the MOR)."""
    out = {"mor_m": -math.log(CONTRAST_MOR) / beta}
    if contrast != CONTRAST_MOR:
        out["visibility_m"] = -math.log(contrast) / beta
    return out


class PhysicalFog(nn.Module):
    r"""Physically based fog on a batch, on any torch device (a torchvision-v2/kornia-style module).

    Parameters
    ----------
    beta : sampler spec
        Fog-density distribution (see :class:`FogParameterSampler`); MOR = ln 20 / beta.
    mode : {"physical", "reference"}
        Linear-light composition with the physical distance (default), or the reference:
        sRGB composition with the Foggy Cityscapes distance formula.
    airlight : "reference" | float | sequence of 3 | Tensor (3,) or (B, 3)
        Estimate per image with the Foggy Cityscapes estimator (batched, on device), or given
        (sRGB-encoded, [0, 1]).
    depth_type : {"z", "distance"}
        ``z``: planar z-depth in metres, turned into ray distance with ``intrinsics``;
        ``distance``: camera-to-point distance in metres.
    intrinsics : Intrinsics | list | Tensor, optional
        Default camera (``fogsim.camera.Intrinsics``, a list of B, or ``(B, 4)``/``(4,)``
        ``[fx, fy, cx, cy]`` with ``pixel_origin``); ``forward`` may override it.
    p : float
        Probability of fog per sample.
    angstrom_exponent : float
        q of beta(lambda) ~ lambda^-q per channel (0: grey fog, as in the numpy ``Fog``).
    output : {"auto", "uint8", "float"}
        ``auto``: uint8 in -> uint8 out (round half away), float in -> float out.
    compute_dtype : torch.dtype, optional
        float32 by default (float64 for float64 images).
    check_values : bool
        Scan the depth for unknown pixels (handled by ``invalid``), negative and normalised
        (non-metric, max <= 1) values, float images for [0, 1] and a given airlight for [0, 1]:
        one device synchronisation per call in all. False: metadata checks only, fully
        asynchronous (unknown pixels are then filled only where ``valid_mask`` marks them, on
        every path; a NaN depth left unmarked gives NaN in float output and an undefined uint8
        code, and a 0 is 0 m).
    invalid : {"nearest", "error"}
        Unknown depth pixels (NaN, ``valid_mask`` False, and 0 when ``zero_is_invalid``), as in
        :func:`fogsim.image.fog_image`: filled from the nearest valid pixel of the same image
        (SciPy's exact Euclidean transform on CPU; a jump-flood fill on other devices, no host
        round-trip), or refused.
    zero_is_invalid : bool
        Depth 0 marks "no measurement" (KITTI, LiDAR-projected sparse depth), not 0 m (default).
    depth_source : callable | DepthSource | local checkpoint directory, optional
        Estimates metric z-depth ``(B, 1, H, W)`` from the batch when ``forward`` gets no depth
        (:mod:`fogsim.integrations.depth_source`; never downloads).
    airlight_backend : {"auto", "torch", "numpy"}
        Estimator implementation: batched torch ops on the device, or numpy per image for CPU
        tensors (``auto``: numpy on CPU, where it is faster; the same pixel either way).
    return_params : bool
        ``forward`` returns ``(foggy, params)`` (default) or only ``foggy``; the parameters are
        also kept in :attr:`last_params`.

    Examples
    --------
    >>> import torch
    >>> from fogsim.augment import UniformMOR
    >>> fog = PhysicalFog(UniformMOR(150.0, 600.0), depth_type="distance", airlight=1.0)
    >>> img = torch.full((2, 3, 4, 5), 100, dtype=torch.uint8)
    >>> out, params = fog(img, torch.full((2, 1, 4, 5), 50.0), generator=torch.Generator().manual_seed(0))
    >>> out.dtype, tuple(params["beta_per_m"].shape)
    (torch.uint8, (2,))
    """

    def __init__(self, beta: Any = None, *, mor_range: Any = None, beta_range: Any = None,
                 mode: str = "physical",
                 airlight: Any = "reference", depth_type: str = "z", intrinsics: Any = None,
                 pixel_origin: int = 0, p: float = 1.0, angstrom_exponent: float = 0.0,
                 output: str = "auto", compute_dtype: torch.dtype | None = None,
                 check_values: bool = True, return_params: bool = True, window: int = 15,
                 airlight_backend: str = "auto", invalid: str = "nearest",
                 zero_is_invalid: bool = True, depth_source: Any = None) -> None:
        super().__init__()
        from fogsim.image.compose import normalize_mode

        mode = normalize_mode(mode)
        if depth_type not in ("z", "distance"):
            raise FogsimInputError(f"depth_type={depth_type!r}: expected 'z' or 'distance'")
        if output not in ("auto", "uint8", "float"):
            raise FogsimInputError(f"output={output!r}: expected 'auto', 'uint8' or 'float'")
        q_lo, q_hi = ANGSTROM_EXPONENT_RANGE
        angstrom_exponent = real_scalar(angstrom_exponent, "angstrom_exponent", lo=q_lo, hi=q_hi,
                                        expected=f"an Angstrom exponent in [{q_lo:g}, {q_hi:g}] "
                                                 "(the range of Fog.angstrom_exponent)")
        if isinstance(airlight, str) and airlight not in ("reference", "auto"):
            raise FogsimInputError(f"airlight={airlight!r}: expected 'reference' or R,G,B in [0, 1]")
        if airlight is not None and not isinstance(airlight, str):
            _check_given_airlight(airlight)
        if isinstance(intrinsics, torch.Tensor):
            F.check_intrinsics_tensor(intrinsics)
        window = check_dark_channel_window(window)
        if compute_dtype is not None and compute_dtype not in (torch.float32, torch.float64):
            raise FogsimInputError(f"compute_dtype={compute_dtype!r}: expected torch.float32 or float64")
        if invalid not in INVALID_POLICIES:
            raise FogsimInputError(f"invalid={invalid!r}: expected 'nearest' or 'error'")
        self.sampler = FogParameterSampler(beta, p, mor_range=mor_range, beta_range=beta_range)
        self.invalid = invalid
        self.zero_is_invalid = bool(zero_is_invalid)
        from fogsim.integrations.depth_source import as_depth_source

        self.depth_source = as_depth_source(depth_source, depth_type)
        self.mode = mode
        self.airlight = airlight
        self.depth_type = depth_type
        self.intrinsics = intrinsics
        self.pixel_origin = pixel_origin
        self.angstrom_exponent = float(angstrom_exponent)
        self.output = output
        self.compute_dtype = compute_dtype
        self.check_values = bool(check_values)
        self.return_params = bool(return_params)
        self.window = window
        if airlight_backend not in ("auto", "torch", "numpy"):
            raise FogsimInputError(f"airlight_backend={airlight_backend!r}: expected 'auto', "
                                   "'torch' or 'numpy'")
        self.airlight_backend = airlight_backend
        self.last_params: dict[str, torch.Tensor] | None = None
        self._factor_cache: tuple[Any, torch.Tensor] | None = None

    # -- sampling -------------------------------------------------------------------------------
    def generate_parameters(self, batch_shape: Any, generator: torch.Generator | None = None,
                            device: torch.device | str | None = None) -> dict[str, torch.Tensor]:
        """Sample per-sample parameters (see :meth:`FogParameterSampler.generate_parameters`)."""
        return self.sampler.generate_parameters(batch_shape, generator, device)

    # -- validation -----------------------------------------------------------------------------
    def _check(self, images: Any, depth: Any, values: bool = False) -> torch.Tensor:
        if not isinstance(images, torch.Tensor):
            raise FogsimInputError(f"images: expected a torch.Tensor (B, 3, H, W), got {type(images).__name__}")
        if images.ndim != 4 or images.shape[1] != 3:
            raise FogsimInputError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
        if images.dtype != torch.uint8 and not images.is_floating_point():
            raise FogsimInputError(f"images: expected uint8 or float in [0, 1], got {images.dtype}")
        if images.shape[0] == 0:
            raise FogsimInputError(f"images: empty batch {tuple(images.shape)}; expected a batch of >= 1")
        if images.shape[2] == 0 or images.shape[3] == 0:
            raise FogsimInputError(f"images: shape {tuple(images.shape)} has no pixels; expected "
                                   "H >= 1 and W >= 1")
        if depth is None:
            raise FogsimInputError("depth: missing; fog needs metric depth or distance in metres, "
                                   "shape (B, 1, H, W)")
        if not isinstance(depth, torch.Tensor):
            raise FogsimInputError(f"depth: expected a torch.Tensor (B, 1, H, W), got {type(depth).__name__}")
        if depth.device != images.device:
            raise FogsimInputError(f"depth: on {depth.device}, but the images are on {images.device}; "
                                   "move it with .to(images.device)")
        b, _, h, w = images.shape
        if depth.ndim == 3:
            depth = depth.unsqueeze(1)
        if tuple(depth.shape) != (b, 1, h, w):
            raise FogsimInputError(f"depth: shape {tuple(depth.shape)} does not match the images "
                                   f"{tuple(images.shape)}; expected ({b}, 1, {h}, {w})")
        check_depth_dtype(depth.dtype)
        return depth.float() if depth.dtype in HALF_DTYPES else depth

    def _window(self, images: torch.Tensor) -> int:
        """The dark-channel window for these images: a window of 2 max(H, W) - 1 already covers the
        whole image from every pixel (the minimum counts in-image pixels only), so a larger one
        gives the same dark channel and is clamped to it (no work for pixels that are not there)."""
        h, w = images.shape[-2:]
        return min(self.window, 2 * max(h, w, 1) - 1)

    def _airlight_name(self, params: dict) -> str:
        return "params['airlight']" if params.get("airlight", None) is not None else "airlight"

    # -- value scan (one synchronisation) ---------------------------------------------------------
    def _invalid_map(self, depth: torch.Tensor) -> torch.Tensor:
        """Unknown pixels of a (B, 1, H, W) depth: NaN, and 0 when ``zero_is_invalid``."""
        d = depth.detach()
        inv = torch.isnan(d)
        return inv | (d == 0) if self.zero_is_invalid else inv

    def _scan(self, images: torch.Tensor, depth: torch.Tensor, airlight: torch.Tensor | None,
              beta: torch.Tensor | None = None, k: torch.Tensor | None = None,
              airlight_name: str = "airlight") -> tuple[int, int]:
        """Every value check of a call from one host read (``tolist`` of one stacked tensor):
        the unknown-pixel count, images with no valid pixel, depth min / largest finite value,
        float image range, the extinction coefficients, tensor intrinsics ``k`` and a given
        airlight's range. Raises on bad values; returns
        (unknown pixels, images without a valid pixel)."""
        d = depth.detach()
        nan = torch.isnan(d)
        inv = nan | (d == 0) if self.zero_is_invalid else nan
        inf = torch.full((), math.inf, dtype=d.dtype, device=d.device)
        ext = [inv.sum(), inv.flatten(1).all(1).sum(), torch.where(nan, inf, d).amin(),
               torch.where(inv | torch.isinf(d), -inf, d).amax()]
        if images.is_floating_point():
            x = images.detach()
            ext += [(~torch.isfinite(x)).sum(), *torch.aminmax(x)]
        if beta is not None:
            bd = beta.detach()
            ext += [(~torch.isfinite(bd)).sum(), bd.amin()]
        if k is not None:
            ext += list(F.intrinsics_stats(k))
        if airlight is not None:
            ext += [*torch.aminmax(airlight.detach())]
        vals = torch.stack([e.to(torch.float64) for e in ext]).tolist()  # the one sync
        n_inv, n_empty, dmin, dmax = int(vals[0]), int(vals[1]), vals[2], vals[3]
        check_depth_stats(0, 0.0 if dmin == math.inf else dmin, dmax)
        rest = vals[4:]
        if images.is_floating_point():
            check_float_image_stats(int(rest[0]), images.numel(), rest[1], rest[2])
            rest = rest[3:]
        if beta is not None:
            _check_beta_stats(int(rest[0]), rest[1])
            rest = rest[2:]
        if k is not None:
            F.check_intrinsics_stats(*rest[:2])
            rest = rest[2:]
        if airlight is not None:
            _check_airlight_stats(rest[0], rest[1], airlight_name)
        self._check_invalid_count(n_inv, n_empty)
        return n_inv, n_empty

    def _check_invalid_count(self, n_inv: int, n_empty: int) -> None:
        if n_inv and self.invalid == "error":
            what = "NaN or 0" if self.zero_is_invalid else "NaN"
            raise FogsimInputError(f"depth: contains {n_inv} unknown pixels ({what}, or outside "
                                   "valid_mask) (invalid='error'); mark sky as inf, or use "
                                   "invalid='nearest'")
        if n_empty:
            raise FogsimInputError(f"depth: {n_empty} image(s) with no valid depth pixel to fill from")

    def _fill(self, depth: torch.Tensor, invalid: torch.Tensor) -> torch.Tensor:
        """Unknown pixels take the depth of the nearest valid pixel of their image."""
        if depth.device.type == "cpu":
            from fogsim.image.depth_fill import fill_invalid_nearest

            d = depth.detach().to(torch.float64).numpy()[:, 0]
            m = invalid.numpy()[:, 0]
            out = [torch.from_numpy(fill_invalid_nearest(d[i], m[i])) if m[i].any()
                   else torch.from_numpy(d[i]) for i in range(d.shape[0])]
            filled = torch.stack(out)[:, None].to(depth.dtype)
            # the known pixels keep their autograd history (the host fill detaches)
            return torch.where(invalid, filled, depth) if depth.requires_grad else filled
        return F.fill_nearest(depth, invalid)

    def _airlight(self, images: torch.Tensor, params: dict) -> tuple[torch.Tensor, torch.Tensor]:
        L = self._given_airlight(images, params)
        if L is None:
            return F.estimate_airlight_reference(images, self._window(images),
                                                 backend=self.airlight_backend)
        rc = torch.full((images.shape[0], 2), -1, dtype=torch.int64, device=images.device)
        return L, rc

    def _given_airlight(self, images: torch.Tensor, params: dict) -> torch.Tensor | None:
        """The given airlight as a (B, 3) tensor (no host read), or None to estimate it."""
        b = images.shape[0]
        given = params.get("airlight", None)
        if given is None and not (isinstance(self.airlight, str)):
            given = self.airlight
        if given is None:
            return None
        if isinstance(given, torch.Tensor):
            if given.device != images.device:
                raise FogsimInputError(f"airlight: on {given.device}, but the images are on "
                                       f"{images.device}")
            L = given if given.is_floating_point() else given.to(torch.float64)
        else:
            name = self._airlight_name(params)
            try:
                L = torch.as_tensor(_check_given_airlight(given, name), dtype=torch.float64,
                                    device=images.device)
            except (TypeError, ValueError):
                raise FogsimInputError(f"{name}={given!r}: expected 'reference' or R,G,B in [0, 1]") from None
        if L.ndim == 0 or L.numel() == 1:
            L = L.reshape(1).expand(3)
        if L.shape == (3,):
            L = L.expand(b, 3)
        if L.shape != (b, 3):
            raise FogsimInputError(f"airlight: shape {tuple(L.shape)}; expected (3,) or ({b}, 3)")
        return L

    def _distance_factor(self, depth: torch.Tensor, intrinsics: Any, cdt: torch.dtype,
                         check: bool = True) -> torch.Tensor | None:
        """Per-pixel D / z, (B, 1, H, W) (None for ``depth_type="distance"``). An ``Intrinsics``
        that states its image size must match the depth's (H, W), as in ``fog_image``: a crop or
        resize before the fog changes the rays (a cached factor's key holds the size and camera
        it was checked for)."""
        if self.depth_type == "distance":
            return None
        cam = intrinsics if intrinsics is not None else self.intrinsics
        if cam is None:
            raise FogsimInputError("depth: z-depth needs camera intrinsics to become ray distance; "
                                   "pass intrinsics=, or depth_type='distance' if the values are "
                                   "camera-to-point distances")
        b, _, h, w = depth.shape
        conv = "reference" if self.mode == "reference" else "physical"
        key = None
        if not isinstance(cam, torch.Tensor):
            try:
                key = (h, w, b, conv, cdt, str(depth.device), hash(cam if not isinstance(cam, list)
                                                                    else tuple(cam)))
            except TypeError:
                key = None
        if key is not None and self._factor_cache is not None and self._factor_cache[0] == key:
            return self._factor_cache[1]
        k, origin = F.intrinsics_tensor(cam, b, depth.device, self.pixel_origin,
                                        check=check and self.check_values, image_hw=(h, w))
        factor = F.distance_factor(h, w, k, origin, conv).to(cdt)
        if key is not None:
            self._factor_cache = (key, factor)
        return factor

    def _distance(self, depth: torch.Tensor, intrinsics: Any, cdt: torch.dtype,
                  check: bool = True) -> torch.Tensor:
        factor = self._distance_factor(depth, intrinsics, cdt, check)
        return depth.to(cdt) if factor is None else depth.to(cdt) * factor

    def _beta(self, params: dict, images: torch.Tensor) -> torch.Tensor:
        if not isinstance(params, Mapping):
            raise FogsimInputError(f"params: expected a dict with 'beta_per_m' (from "
                                   f"generate_parameters()), got {type(params).__name__}")
        if "beta_per_m" not in params:
            raise FogsimInputError("params: missing 'beta_per_m' (use generate_parameters())")
        beta = params["beta_per_m"]
        if beta is None:
            raise FogsimInputError("params['beta_per_m']: None; expected a (B,) tensor of "
                                   "extinction coefficients (1/m) (use generate_parameters())")
        if isinstance(beta, torch.Tensor) and (beta.dtype == torch.bool or beta.is_complex()):
            raise FogsimInputError(f"params['beta_per_m']: {beta.dtype} tensor; expected a (B,) "
                                   "real tensor of extinction coefficients (1/m)")
        if not isinstance(beta, torch.Tensor):
            try:
                host = np.asarray(beta, dtype=np.float64)
            except (TypeError, ValueError):
                raise FogsimInputError(f"params['beta_per_m']={beta!r}: expected a (B,) tensor of "
                                       "extinction coefficients (1/m)") from None
            if host.size:  # values from the host: checked here, at no device cost
                _check_beta_stats(int((~np.isfinite(host)).sum()),
                                  float(np.nanmin(host)) if np.isfinite(host).any() else 0.0)
            beta = torch.as_tensor(host, dtype=torch.float64, device=images.device)
        if beta.device != images.device:
            raise FogsimInputError(f"params['beta_per_m']: on {beta.device}, but the images are on "
                                   f"{images.device}")
        b = images.shape[0]
        if beta.shape not in ((b,), (b, 3)):
            raise FogsimInputError(f"params['beta_per_m']: shape {tuple(beta.shape)}; expected "
                                   f"({b},) or ({b}, 3)")
        if beta.ndim == 1 and self.angstrom_exponent != 0.0:
            scale = torch.tensor([(lam / REFERENCE_WAVELENGTH_NM) ** (-self.angstrom_exponent)
                                  for lam in RGB_WAVELENGTHS_NM], dtype=beta.dtype, device=beta.device)
            beta = beta[:, None] * scale
        return beta

    def _check_mask(self, valid_mask: Any, depth: torch.Tensor) -> torch.Tensor | None:
        if valid_mask is None:
            return None
        if not isinstance(valid_mask, torch.Tensor):
            raise FogsimInputError(f"valid_mask: expected a bool torch.Tensor (B, 1, H, W), got "
                                   f"{type(valid_mask).__name__}")
        if valid_mask.device != depth.device:
            raise FogsimInputError(f"valid_mask: on {valid_mask.device}, but the depth is on {depth.device}")
        m = valid_mask.unsqueeze(1) if valid_mask.ndim == 3 else valid_mask
        if tuple(m.shape) != tuple(depth.shape):
            raise FogsimInputError(f"valid_mask: shape {tuple(valid_mask.shape)} does not match the "
                                   f"depth {tuple(depth.shape)}")
        return m if m.dtype == torch.bool else m != 0

    # -- applying -------------------------------------------------------------------------------
    def apply(self, images: torch.Tensor, depth: torch.Tensor, params: dict[str, Any],
              intrinsics: Any = None, valid_mask: torch.Tensor | None = None
              ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Fog ``images`` with given parameters (deterministic; differentiable in beta, airlight).

        Parameters
        ----------
        images : Tensor (B, 3, H, W), uint8 or float in [0, 1] (sRGB-encoded)
        depth : Tensor (B, 1, H, W) or (B, H, W), float metres (z-depth or distance, see
            ``depth_type``); ``inf`` = sky; NaN (and 0 with ``zero_is_invalid``) = unknown
        params : dict
            ``beta_per_m`` (B,) or (B, 3) in 1/m; optional ``airlight`` (B, 3) or (3,).
        intrinsics : optional
            Overrides the module's camera.
        valid_mask : Tensor (B, 1, H, W) or (B, H, W) bool, optional
            False where the depth is unknown (handled by ``invalid``).

        Returns
        -------
        foggy : Tensor (B, 3, H, W)
        params : dict of tensors actually applied: ``beta_per_m``, ``mor_m``, ``airlight``
            (B, 3), ``airlight_rc`` (B, 2; -1 when given), ``applied`` (B,)
        """
        if isinstance(images, torch.Tensor) and images.dtype in HALF_DTYPES:
            # float16 / bfloat16: computed in float32 (the kernels and numpy have no bfloat16),
            # cast back; differentiable through the casts
            foggy, used = self.apply(images.float(), depth, params, intrinsics, valid_mask)
            return (foggy.to(images.dtype) if foggy.is_floating_point() else foggy), used
        depth = self._check(images, depth, values=False)
        mask = self._check_mask(valid_mask, depth)
        if mask is not None:
            depth = depth.masked_fill(~mask, math.nan)  # unknown = NaN from here on
        cdt = self.compute_dtype or (torch.float64 if images.dtype == torch.float64 else torch.float32)
        beta = self._beta(params, images)
        given = self._given_airlight(images, params)
        if self._cpu_fast_path(images, depth, beta, given):
            # the value checks run inside the fused per-image kernels (one pass over the distance)
            foggy, L, rc = self._apply_cpu(images, depth, beta, given, intrinsics, cdt,
                                           self._airlight_name(params),
                                           fill_unknown=self.check_values or mask is not None)
        else:
            if self.check_values:
                n_inv, _ = self._scan(images, depth, given, beta, self._tensor_intrinsics(depth, intrinsics),
                                      self._airlight_name(params))
                fill = n_inv > 0 and self.invalid == "nearest"
            else:
                fill = mask is not None
            if fill:
                depth = self._fill(depth, self._invalid_map(depth))
            dist = self._distance(depth, intrinsics, cdt, check=False)  # checked in the scan
            t = F.transmittance(dist, beta)
            if given is None:
                L, rc = F.estimate_airlight_reference(images, self._window(images),
                                                      backend=self.airlight_backend)
            else:
                L, rc = given, torch.full((images.shape[0], 2), -1, dtype=torch.int64,
                                          device=images.device)
            foggy = F.compose(images, t, L, mode=self.mode, output=self.output, compute_dtype=cdt)
        b0 = params["beta_per_m"] if isinstance(params["beta_per_m"], torch.Tensor) else beta
        used = {"beta_per_m": b0, **_visibility_params(b0, self.sampler.beta.contrast),
                "airlight": L, "airlight_rc": rc,
                "applied": params.get("applied", (b0 > 0) if b0.ndim == 1 else (b0 > 0).any(1))}
        if beta.ndim == 2 and b0.ndim == 1:
            used["beta_rgb_per_m"] = beta
        return foggy, used

    def _tensor_intrinsics(self, depth: torch.Tensor, intrinsics: Any) -> torch.Tensor | None:
        """The (B, 4) intrinsics tensor of a z-depth call given as a tensor (its values are then
        part of the value scan), else None (``Intrinsics`` objects check themselves)."""
        cam = intrinsics if intrinsics is not None else self.intrinsics
        if self.depth_type != "z" or not isinstance(cam, torch.Tensor):
            return None
        return F.intrinsics_tensor(cam, depth.shape[0], depth.device, self.pixel_origin, check=False)[0]

    def _cpu_fast_path(self, images: torch.Tensor, depth: torch.Tensor, beta: torch.Tensor,
                       given: torch.Tensor | None) -> bool:
        """CPU tensors: fogsim's fused numba kernels (transmittance and composition in one pass,
        zero-copy on the tensors' buffers), one image per thread; uint8 in and out, or
        float32/float64 in and out, differentiable in beta, a given airlight and float images
        through a fused backward kernel."""
        if images.device.type != "cpu":
            return False
        if images.dtype == torch.uint8:
            if self.output == "float":
                return False
        elif images.dtype in (torch.float32, torch.float64):
            if self.output == "uint8":
                return False
        else:
            return False
        # differentiable in beta, a given airlight and float images (a fused backward kernel);
        # a depth that requires grad takes the tensor-op path
        return not (torch.is_grad_enabled() and depth.requires_grad)

    def _apply_cpu(self, images: torch.Tensor, depth: torch.Tensor, beta: torch.Tensor,
                   given: torch.Tensor | None, intrinsics: Any, cdt: torch.dtype,
                   air_name: str = "airlight", fill_unknown: bool = True):
        from concurrent.futures import ThreadPoolExecutor

        from fogsim.image.airlight import estimate_airlight_reference_chw
        from fogsim.image.depth_fill import fill_invalid_nearest
        from fogsim.torch._cpu_kernels import (
            advise_huge_pages,
            estimate_airlight_reference_float_chw,
            fog_chw_float_from_distance,
            fog_chw_u8_from_distance,
            scan_depth,
        )

        b = images.shape[0]
        u8 = images.dtype == torch.uint8
        factor = self._distance_factor(depth, intrinsics, cdt)
        dist = depth.to(cdt) if factor is None else depth.to(cdt) * factor
        if given is None:
            L = torch.empty((b, 3), dtype=torch.float64)
            rc = torch.empty((b, 2), dtype=torch.int64)
        else:
            L = given.detach().to(torch.float64).contiguous()
            rc = torch.full((b, 2), -1, dtype=torch.int64)
        img_np = images.detach().contiguous().numpy()
        d_np = dist.detach().contiguous().numpy()[:, 0]
        raw_np = depth.detach().contiguous().numpy()[:, 0]
        f_np = None if factor is None else factor.detach().contiguous().numpy()[:, 0]
        b_np = beta.detach().to(torch.float64).contiguous().numpy()
        L_np = L.numpy()
        if self.check_values:
            fin = np.isfinite(b_np)
            _check_beta_stats(int((~fin).sum()), float(b_np[fin].min()) if fin.any() else 0.0)
            if given is not None:
                _check_airlight_stats(float(L_np.min()), float(L_np.max()), air_name)
        window = self._window(images)
        out = torch.empty_like(images)
        out_np = out.numpy()
        advise_huge_pages(out_np)  # before the threads first write it
        stats: list = [None] * b
        used_d: list = [None] * b
        z_type = self.depth_type == "z"

        def kernel(i: int, d: Any):  # writes straight into the batch's output buffer
            if u8:
                return fog_chw_u8_from_distance(img_np[i], d, b_np[i], L_np[i], self.mode,
                                                return_stats=True, out=out_np[i])
            return fog_chw_float_from_distance(img_np[i], d, b_np[i], L_np[i], self.mode,
                                               out=out_np[i])

        def one(i: int) -> None:
            if given is None:
                est = (estimate_airlight_reference_chw(img_np[i], window) if u8 else
                       estimate_airlight_reference_float_chw(img_np[i], window))
                L_np[i] = est.value
                rc[i, 0], rc[i, 1] = est.row, est.col
            used_d[i] = d_np[i]
            _, st = kernel(i, d_np[i])
            nan, zeros = int(st[0]), int(st[3])
            lo, hi = st[1], st[2]
            if z_type and self.check_values:
                _, lo, hi, _ = scan_depth(raw_np[i])  # z-depth checked as given
            n_inv = nan + (zeros if self.zero_is_invalid else 0)
            stats[i] = (n_inv, lo, hi, st[4:] if not u8 else ())
            # as the tensor path: with check_values=False only a valid_mask's pixels are filled
            if fill_unknown and n_inv and self.invalid == "nearest" and n_inv < raw_np[i].size and \
                    bool(np.any(b_np[i] > 0)):
                zero = (raw_np[i] == 0) if self.zero_is_invalid else None
                filled = fill_invalid_nearest(raw_np[i], zero)
                d = (filled if f_np is None else filled * f_np[i]).astype(d_np.dtype, copy=False)
                used_d[i] = d
                kernel(i, d)

        n = max(1, min(b, torch.get_num_threads()))
        if n == 1:
            for i in range(b):
                one(i)
        else:
            with ThreadPoolExecutor(max_workers=n) as pool:
                list(pool.map(one, range(b)))
        if self.check_values:
            n_inv = sum(st[0] for st in stats)
            n_empty = sum(1 for i, st in enumerate(stats) if st[0] and st[0] == raw_np[i].size)
            lo = min(st[1] for st in stats)
            check_depth_stats(0, 0.0 if lo == math.inf else lo, max(st[2] for st in stats))
            if not u8:
                check_float_image_stats(int(sum(st[3][2] for st in stats)), images.numel(),
                                        min(st[3][0] for st in stats), max(st[3][1] for st in stats))
            self._check_invalid_count(n_inv, n_empty)
        if not u8 and torch.is_grad_enabled() and any(
                x is not None and x.requires_grad for x in (images, beta, given)):
            beta3 = beta if beta.ndim == 2 else beta[:, None].expand(b, 3)
            out = _CPUFloatFog.apply(images, beta3, given if given is not None else L, out,
                                     used_d, self.mode, n)
            if given is not None:
                L = given
        return out, L, rc

    def forward(self, images: torch.Tensor, depth: torch.Tensor | None = None, *,
                intrinsics: Any = None, params: dict[str, Any] | None = None,
                generator: torch.Generator | None = None,
                valid_mask: torch.Tensor | None = None) -> Any:
        """Sample parameters (unless ``params`` is given) and apply them.

        ``valid_mask`` (B, 1, H, W) bool marks the known depth pixels (see ``invalid``).
        Returns ``(foggy, params)`` (or ``foggy`` when ``return_params=False``).
        """
        if depth is None and self.depth_source is not None and isinstance(images, torch.Tensor):
            depth = self.depth_source(images)
        if params is None:
            self._check(images, depth)  # shapes first: images.shape is the batch shape
            params = self.generate_parameters(images.shape, generator, images.device)
        foggy, used = self.apply(images, depth, params, intrinsics, valid_mask)  # type: ignore[arg-type]
        self.last_params = used
        return (foggy, used) if self.return_params else foggy

    def extra_repr(self) -> str:
        return (f"beta={self.sampler.beta!r}, mode={self.mode!r}, airlight={self.airlight!r}, "
                f"depth_type={self.depth_type!r}, p={self.sampler.p}, invalid={self.invalid!r}")


class _CPUFloatFog(torch.autograd.Function):
    """Autograd of the CPU float kernels: the forward was computed by them (passed in as
    ``out``); the backward is one fused pass per image (threads), exact transfer functions."""

    @staticmethod
    def forward(ctx, images, beta3, L, out, dists, mode, nthreads):  # type: ignore[override]
        ctx.save_for_backward(images, beta3, L)
        ctx.dists, ctx.mode, ctx.nthreads = dists, mode, nthreads
        ctx.mark_non_differentiable()
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gout):  # type: ignore[override]
        from concurrent.futures import ThreadPoolExecutor

        from fogsim.torch._cpu_kernels import fog_chw_float_backward

        images, beta3, L = ctx.saved_tensors
        need_img = bool(ctx.needs_input_grad[0])
        img = images.detach().contiguous().numpy()
        b3 = beta3.detach().to(torch.float64).contiguous().numpy()
        Ln = L.detach().to(torch.float64).contiguous().numpy()
        g = gout.detach().to(images.dtype).contiguous().numpy()
        bsz = img.shape[0]
        gb, gL = np.zeros((bsz, 3)), np.zeros((bsz, 3))
        gi = np.zeros_like(img) if need_img else None

        def one(i: int) -> None:
            gb[i], gL[i], gim = fog_chw_float_backward(img[i], ctx.dists[i], b3[i], Ln[i], ctx.mode,
                                                       g[i], need_img)
            if need_img:
                gi[i] = gim

        if ctx.nthreads > 1:
            with ThreadPoolExecutor(max_workers=ctx.nthreads) as pool:
                list(pool.map(one, range(bsz)))
        else:
            for i in range(bsz):
                one(i)
        return (torch.from_numpy(gi) if need_img else None,
                torch.from_numpy(gb).to(beta3.dtype), torch.from_numpy(gL).to(L.dtype),
                None, None, None, None)


def params_to_records(params: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
    """Per-sample plain-Python dicts of a parameter dict (one host copy), for experiment logs."""
    host = {k: v.detach().cpu().tolist() for k, v in params.items() if isinstance(v, torch.Tensor)}
    n = len(next(iter(host.values()))) if host else 0
    return [{k: v[i] for k, v in host.items()} for i in range(n)]
