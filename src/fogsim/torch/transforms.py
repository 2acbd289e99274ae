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
from typing import Any

import torch
from torch import nn

from fogsim.augment.samplers import FogDensitySampler, as_density_sampler
from fogsim.errors import FogsimInputError
from fogsim.physics.fog import REFERENCE_WAVELENGTH_NM, RGB_WAVELENGTHS_NM
from fogsim.torch import functional as F

__all__ = ["FogParameterSampler", "PhysicalFog", "params_to_records"]


def _check_depth_stats(nan: int, dmin: float, dmax: float) -> None:
    """Refuse NaN, negative or non-metric depth from its (NaN count, min, largest finite) stats."""
    if nan:
        raise FogsimInputError("depth: contains NaN; fill invalid pixels first "
                               "(e.g. fogsim.image.fill_invalid_nearest) or mark sky as inf")
    if dmin < 0:
        raise FogsimInputError(f"depth: contains negative values (min {dmin:g}); expected metres >= 0")
    if 0 < dmax <= 1.0:
        raise FogsimInputError(f"depth: every finite value is <= 1 (max {dmax:g}); this looks "
                               "like normalised or inverse depth, expected metres "
                               "(check_values=False to allow)")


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
        ``DiscreteBeta``, ``FixedBeta``, ``Curriculum``...), a fixed beta in 1/m, or
        ``"foggy_cityscapes"`` (beta in {0.005, 0.01, 0.02} 1/m, equally likely).
    p : float
        Probability that a sample gets fog; the others get beta = 0 (the identity).
    """

    def __init__(self, beta: Any = "foggy_cityscapes", p: float = 1.0) -> None:
        self.beta: FogDensitySampler = as_density_sampler(beta)
        if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
            raise FogsimInputError(f"p={p!r}: expected a probability in [0, 1]")
        self.p = float(p)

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
        (inf where not applied) and ``applied`` (B,) bool.
        """
        g = _check_generator(generator)
        bsz = int(batch_shape if isinstance(batch_shape, int) else batch_shape[0])
        if bsz < 1:
            raise FogsimInputError(f"batch_shape={batch_shape!r}: expected a batch of >= 1")
        dev = torch.device(device) if device is not None else torch.device("cpu")
        gdev = g.device if g is not None else dev
        u = torch.rand(bsz, generator=g, dtype=torch.float64, device=gdev)
        beta = torch.as_tensor(self.beta.quantile_beta(u), dtype=torch.float64)
        if self.p < 1.0:
            applied = torch.rand(bsz, generator=g, dtype=torch.float64, device=gdev) < self.p
        else:
            applied = torch.ones(bsz, dtype=torch.bool, device=gdev)
        beta = torch.where(applied, beta, torch.zeros_like(beta)).to(dev)
        applied = applied.to(dev)
        return {"beta_per_m": beta, "mor_m": -math.log(self.beta.contrast) / beta,
                "applied": applied}

    def config(self) -> dict:
        return {"beta": self.beta.config(), "p": self.p}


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
        Check depth for NaN, negative and normalised (non-metric, max <= 1) values and float
        images for [0, 1] (one device synchronisation per call). False: metadata checks only,
        fully asynchronous.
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

    def __init__(self, beta: Any = "foggy_cityscapes", *, mode: str = "physical",
                 airlight: Any = "reference", depth_type: str = "z", intrinsics: Any = None,
                 pixel_origin: int = 0, p: float = 1.0, angstrom_exponent: float = 0.0,
                 output: str = "auto", compute_dtype: torch.dtype | None = None,
                 check_values: bool = True, return_params: bool = True, window: int = 15,
                 airlight_backend: str = "auto") -> None:
        super().__init__()
        from fogsim.image.compose import normalize_mode

        mode = normalize_mode(mode)
        if depth_type not in ("z", "distance"):
            raise FogsimInputError(f"depth_type={depth_type!r}: expected 'z' or 'distance'")
        if output not in ("auto", "uint8", "float"):
            raise FogsimInputError(f"output={output!r}: expected 'auto', 'uint8' or 'float'")
        if not math.isfinite(angstrom_exponent):
            raise FogsimInputError(f"angstrom_exponent={angstrom_exponent!r}: expected finite")
        if isinstance(airlight, str) and airlight not in ("reference", "auto"):
            raise FogsimInputError(f"airlight={airlight!r}: expected 'reference' or R,G,B in [0, 1]")
        if compute_dtype is not None and compute_dtype not in (torch.float32, torch.float64):
            raise FogsimInputError(f"compute_dtype={compute_dtype!r}: expected torch.float32 or float64")
        self.sampler = FogParameterSampler(beta, p)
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
        self.window = int(window)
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
    def _check(self, images: Any, depth: Any, values: bool = True) -> torch.Tensor:
        if not isinstance(images, torch.Tensor):
            raise FogsimInputError(f"images: expected a torch.Tensor (B, 3, H, W), got {type(images).__name__}")
        if images.ndim != 4 or images.shape[1] != 3:
            raise FogsimInputError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
        if images.dtype != torch.uint8 and not images.is_floating_point():
            raise FogsimInputError(f"images: expected uint8 or float in [0, 1], got {images.dtype}")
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
        if not depth.is_floating_point():
            raise FogsimInputError(f"depth: integer dtype {depth.dtype}; expected float metres "
                                   "(convert raw sensor units first, e.g. KITTI uint16 / 256)")
        if self.check_values and values:
            self._check_values(images, depth)
        return depth

    @staticmethod
    def _check_values(images: torch.Tensor, depth: torch.Tensor) -> None:
        if depth.device.type == "cpu" and not images.is_floating_point():
            from fogsim.torch._cpu_kernels import scan_depth

            nan, dmin, dmax, _ = scan_depth(depth.detach().contiguous().numpy())
            _check_depth_stats(nan, dmin, dmax)
            return
        # NaN propagates through amin/amax: one pass, one synchronisation (two with sky present)
        ext = [*torch.aminmax(depth.detach())]
        if images.is_floating_point():
            ext += [*torch.aminmax(images.detach())]
        vals = torch.stack([e.to(torch.float64) for e in ext]).tolist()
        dmin, dmax = vals[0], vals[1]
        nan = int(math.isnan(dmin) or math.isnan(dmax))
        if not nan and dmin >= 0 and math.isinf(dmax):
            d = depth.detach()
            dmax = float(torch.where(torch.isinf(d), torch.zeros_like(d), d).amax())
        _check_depth_stats(nan, dmin, dmax)
        if len(vals) == 4:
            imin, imax = vals[2], vals[3]
            if not (math.isfinite(imin) and math.isfinite(imax)) or imin < 0 or imax > 1:
                raise FogsimInputError(f"images: float values must be finite and in [0, 1] "
                                       f"(min {imin:g}, max {imax:g})")

    def _airlight(self, images: torch.Tensor, params: dict) -> tuple[torch.Tensor, torch.Tensor]:
        b = images.shape[0]
        given = params.get("airlight", None)
        if given is None and not (isinstance(self.airlight, str)):
            given = self.airlight
        if given is None:
            return F.estimate_airlight_reference(images, self.window, backend=self.airlight_backend)
        if isinstance(given, torch.Tensor):
            if given.device != images.device:
                raise FogsimInputError(f"airlight: on {given.device}, but the images are on "
                                       f"{images.device}")
            L = given if given.is_floating_point() else given.to(torch.float64)
        else:
            try:
                L = torch.as_tensor(given, dtype=torch.float64, device=images.device)
            except (TypeError, ValueError):
                raise FogsimInputError(f"airlight={given!r}: expected 'reference' or R,G,B in [0, 1]") from None
        if L.ndim == 0 or L.numel() == 1:
            L = L.reshape(1).expand(3)
        if L.shape == (3,):
            L = L.expand(b, 3)
        if L.shape != (b, 3):
            raise FogsimInputError(f"airlight: shape {tuple(L.shape)}; expected (3,) or ({b}, 3)")
        if self.check_values:
            if not bool(((L >= 0) & (L <= 1)).all()):
                raise FogsimInputError("airlight: expected values in [0, 1] (sRGB-encoded; scale "
                                       "8-bit values by 1/255)")
        rc = torch.full((b, 2), -1, dtype=torch.int64, device=images.device)
        return L, rc

    def _distance(self, depth: torch.Tensor, intrinsics: Any, cdt: torch.dtype) -> torch.Tensor:
        if self.depth_type == "distance":
            return depth.to(cdt)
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
            factor = self._factor_cache[1]
        else:
            k, origin = F.intrinsics_tensor(cam, b, depth.device, self.pixel_origin)
            factor = F.distance_factor(h, w, k, origin, conv).to(cdt)
            if key is not None:
                self._factor_cache = (key, factor)
        return depth.to(cdt) * factor

    def _beta(self, params: dict, images: torch.Tensor) -> torch.Tensor:
        if "beta_per_m" not in params:
            raise FogsimInputError("params: missing 'beta_per_m' (use generate_parameters())")
        beta = params["beta_per_m"]
        if not isinstance(beta, torch.Tensor):
            beta = torch.as_tensor(beta, dtype=torch.float64, device=images.device)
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

    # -- applying -------------------------------------------------------------------------------
    def apply(self, images: torch.Tensor, depth: torch.Tensor, params: dict[str, Any],
              intrinsics: Any = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Fog ``images`` with given parameters (deterministic; differentiable in beta, airlight).

        Parameters
        ----------
        images : Tensor (B, 3, H, W), uint8 or float in [0, 1] (sRGB-encoded)
        depth : Tensor (B, 1, H, W) or (B, H, W), float metres (z-depth or distance, see
            ``depth_type``); ``inf`` = sky
        params : dict
            ``beta_per_m`` (B,) or (B, 3) in 1/m; optional ``airlight`` (B, 3) or (3,).
        intrinsics : optional
            Overrides the module's camera.

        Returns
        -------
        foggy : Tensor (B, 3, H, W)
        params : dict of tensors actually applied: ``beta_per_m``, ``mor_m``, ``airlight``
            (B, 3), ``airlight_rc`` (B, 2; -1 when given), ``applied`` (B,)
        """
        depth = self._check(images, depth, values=False)
        cdt = self.compute_dtype or (torch.float64 if images.dtype == torch.float64 else torch.float32)
        beta = self._beta(params, images)
        dist = self._distance(depth, intrinsics, cdt)
        if self._cpu_fast_path(images, dist, beta, params):
            # the value checks run inside the fused per-image kernels (one pass over the distance)
            foggy, L, rc = self._apply_cpu_u8(images, dist, beta, params, depth)
        else:
            if self.check_values:
                self._check_values(images, depth)
            t = F.transmittance(dist, beta)
            L, rc = self._airlight(images, params)
            foggy = F.compose(images, t, L, mode=self.mode, output=self.output, compute_dtype=cdt)
        b0 = params["beta_per_m"] if isinstance(params["beta_per_m"], torch.Tensor) else beta
        used = {"beta_per_m": b0, "mor_m": -math.log(self.sampler.beta.contrast) / b0,
                "airlight": L, "airlight_rc": rc,
                "applied": params.get("applied", (b0 > 0) if b0.ndim == 1 else (b0 > 0).any(1))}
        if beta.ndim == 2 and b0.ndim == 1:
            used["beta_rgb_per_m"] = beta
        return foggy, used

    def _cpu_fast_path(self, images: torch.Tensor, dist: torch.Tensor, beta: torch.Tensor,
                       params: dict) -> bool:
        """uint8 in and out on the CPU, nothing to differentiate: use fogsim's fused numba kernels
        (transmittance and composition in one pass, zero-copy on the tensors' buffers), one image
        per thread."""
        if images.device.type != "cpu" or images.dtype != torch.uint8 or self.output == "float":
            return False
        if torch.is_grad_enabled() and (dist.requires_grad or beta.requires_grad):
            return False
        given = params.get("airlight", None)
        if isinstance(given, torch.Tensor) and given.requires_grad and torch.is_grad_enabled():
            return False
        return True

    def _apply_cpu_u8(self, images: torch.Tensor, dist: torch.Tensor, beta: torch.Tensor,
                      params: dict, depth: torch.Tensor | None = None):
        from concurrent.futures import ThreadPoolExecutor

        from fogsim.image.airlight import estimate_airlight_reference_chw
        from fogsim.torch._cpu_kernels import fog_chw_u8_from_distance, scan_depth

        b = images.shape[0]
        estimate = params.get("airlight", None) is None and isinstance(self.airlight, str)
        if estimate:
            L = torch.empty((b, 3), dtype=torch.float64)
            rc = torch.empty((b, 2), dtype=torch.int64)
        else:
            L, rc = self._airlight(images, params)
            L = L.detach().to(torch.float64)
        img_np = images.detach().contiguous().numpy()
        d_np = dist.detach().contiguous().numpy()[:, 0]
        b_np = beta.detach().to(torch.float64).contiguous().numpy()
        L_np = L.numpy()
        out = torch.empty_like(images)
        out_np = out.numpy()

        stats = [None] * b
        # z-depth is checked as given (the distance is larger); a distance map inside the kernel
        z_np = (depth.detach().contiguous().numpy()[:, 0]
                if self.check_values and depth is not None and self.depth_type == "z" else None)

        def one(i: int) -> None:
            if estimate:
                est = estimate_airlight_reference_chw(img_np[i], self.window)
                L_np[i] = est.value
                rc[i, 0], rc[i, 1] = est.row, est.col
            out_np[i], stats[i] = fog_chw_u8_from_distance(img_np[i], d_np[i], b_np[i], L_np[i],
                                                           self.mode, return_stats=True)
            if z_np is not None:
                stats[i] = scan_depth(z_np[i])[:3]

        n = max(1, min(b, torch.get_num_threads()))
        if n == 1:
            for i in range(b):
                one(i)
        else:
            with ThreadPoolExecutor(max_workers=n) as pool:
                list(pool.map(one, range(b)))
        if self.check_values:
            _check_depth_stats(sum(st[0] for st in stats), min(st[1] for st in stats),
                               max(st[2] for st in stats))
        return out, L, rc

    def forward(self, images: torch.Tensor, depth: torch.Tensor | None = None, *,
                intrinsics: Any = None, params: dict[str, Any] | None = None,
                generator: torch.Generator | None = None) -> Any:
        """Sample parameters (unless ``params`` is given) and apply them.

        Returns ``(foggy, params)`` (or ``foggy`` when ``return_params=False``).
        """
        if isinstance(images, torch.Tensor) and params is None:
            params = self.generate_parameters(images.shape, generator, images.device)
        elif params is None:
            self._check(images, depth)
        foggy, used = self.apply(images, depth, params, intrinsics)  # type: ignore[arg-type]
        self.last_params = used
        return (foggy, used) if self.return_params else foggy

    def extra_repr(self) -> str:
        return (f"beta={self.sampler.beta!r}, mode={self.mode!r}, airlight={self.airlight!r}, "
                f"depth_type={self.depth_type!r}, p={self.sampler.p}")


def params_to_records(params: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
    """Per-sample plain-Python dicts of a parameter dict (one host copy), for experiment logs."""
    host = {k: v.detach().cpu().tolist() for k, v in params.items() if isinstance(v, torch.Tensor)}
    n = len(next(iter(host.values()))) if host else 0
    return [{k: v[i] for k, v in host.items()} for i in range(n)]
