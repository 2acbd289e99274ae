r"""albumentations transform with metric depth as an additional target (optional extra).

:class:`PhysicalFog` is an ``albumentations.ImageOnlyTransform``: it reads the depth map of the
same sample from the data (key ``depth`` by default) *when it is applied*, and fogs the image with
:func:`fogsim.image.fog_image`: :math:`I = tR + (1-t)L`, :math:`t = e^{-\beta D}`, with beta drawn
per call from a :mod:`fogsim.augment` distribution using the transform's own
``numpy.random.Generator`` (so ``A.Compose(..., seed=...)`` makes it reproducible). Register the
depth as a mask target so that spatial transforms before it move the depth with the image::

    import albumentations as A
    from fogsim.integrations.albumentations import PhysicalFog

    aug = A.Compose([A.HorizontalFlip(p=0.5),
                     PhysicalFog(mor_range=(150, 600), depth_type="distance", p=0.5)],
                    additional_targets={"depth": "mask"}, seed=0)
    out = aug(image=rgb_uint8, depth=depth_m)

Only the drawn fog (a small dict) is in the parameters; the depth travels with the data, so
``A.ReplayCompose.replay(out["replay"], image=..., depth=...)`` applies the same fog to another
sample with *its* depth, and ``images=`` batches take one depth per image (``(N, H, W)``,
registered as ``"masks"``: albumentations checks a ``"mask"`` as one ``(H, W)`` map) or one shared
map (``(H, W)`` as a ``"mask"``, ``(1, H, W)`` as ``"masks"``). ``A.to_dict`` / ``A.from_dict`` / ``A.save`` / ``A.load`` keep every
setting (the sampler as its plain dict, the intrinsics, ``depth_type``, ...).

Images: uint8 sRGB, or float32/float64 in [0, 1] **sRGB-encoded** (albumentations' float
convention, the uint8 codes / 255; not linear light); float in gives float out of the same dtype.
The parameters applied are in ``transform.params`` / ``get_applied_params()`` and, with
``A.Compose(save_applied_params=True)``, in ``out["applied_transforms"]``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

try:
    import albumentations as A
    from albumentations.core.transforms_interface import BaseTransformInitSchema
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise FogsimDependencyError("fogsim.integrations.albumentations needs albumentations: "
                                "pip install albumentations (or pip install 'fogsim[albumentations]')"
                                ) from exc

from fogsim.augment._checks import (
    check_depth_stats,
    check_float_image_stats,
    check_probability,
)
from fogsim.augment.samplers import density_sampler
from fogsim.camera.intrinsics import Intrinsics
from fogsim.image.airlight import estimate_airlight
from fogsim.image.pipeline import FogConfig, fog_image
from fogsim.physics.fog import Fog
from fogsim.physics.medium import medium_from_dict

__all__ = ["PhysicalFog", "intrinsics_from_spec"]

#: A 1x1 image on which the airlight spec is tried at construction.
_AIRLIGHT_PROBE = np.zeros((1, 1, 3), np.uint8)


def intrinsics_from_spec(spec: Any) -> Intrinsics | None:
    """An :class:`Intrinsics` from itself, a plain dict of its fields (JSON / YAML) or
    ``[fx, fy, cx, cy]``; None stays None."""
    if spec is None or isinstance(spec, Intrinsics):
        return spec
    if isinstance(spec, dict):
        try:
            return Intrinsics(**spec)
        except TypeError as exc:
            raise FogsimInputError(f"intrinsics={spec!r}: {exc}") from None
    if isinstance(spec, Sequence) and not isinstance(spec, str) and len(spec) == 4:
        return Intrinsics(*(float(v) for v in spec))
    raise FogsimInputError(f"intrinsics={spec!r}: expected fogsim.camera.Intrinsics, a dict of its "
                           "fields or [fx, fy, cx, cy]")


def _plain(v: Any) -> Any:
    """JSON/YAML-friendly copy (tuples and arrays as lists)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, np.generic):
        return v.item()
    return v


class PhysicalFog(A.ImageOnlyTransform):
    """Depth-aware physical fog for albumentations pipelines.

    Parameters
    ----------
    beta : sampler spec, optional
        Fog-density distribution (:mod:`fogsim.augment`: ``UniformMOR``, ``LogUniformBeta``,
        ``DiscreteBeta``, a ``Curriculum``, a plain dict such as ``{"type": "UniformMOR",
        "low_m": 150, "high_m": 600}``, a fixed beta in 1/m, or ``"foggy_cityscapes"``).
    mor_range : (low_m, high_m), optional
        Instead of ``beta``: MOR uniform in metres (``UniformMOR``).
    beta_range : (low, high), optional
        Instead of ``beta``: beta uniform in 1/m (``UniformBeta``). With none of the three: the
        Foggy Cityscapes densities beta in {0.005, 0.01, 0.02} 1/m.
    depth_key : str
        Key of the depth map in metres in the data: (H, W) / (H, W, 1), or (N, H, W) with
        ``images=``. ``inf`` = sky; NaN (and every pixel where ``zero_is_invalid`` and the depth is
        0) is unknown and handled by ``invalid``.
    depth_type : {"z", "distance"}
        Planar z-depth (needs ``intrinsics``) or camera-to-point distance.
    intrinsics : Intrinsics | dict | [fx, fy, cx, cy], optional
        Camera intrinsics for ``depth_type="z"``.
    mode : {"physical", "reference"}
        As :func:`fogsim.image.fog_image`.
    refine : {"none", "guided"}, optional
        Transmittance refinement (default as :func:`fog_image`: guided in reference mode).
    airlight : "reference" | "dcp" | (3,) values
        Airlight estimator or value (sRGB-encoded [0, 1]).
    angstrom_exponent : float
        Per-channel extinction exponent (0: grey fog).
    invalid : {"nearest", "error"}
        Unknown depth pixels: filled from the nearest valid pixel (``fog_image``'s default), or
        refused.
    zero_is_invalid : bool
        Depth 0 marks "no measurement" (KITTI / LiDAR-projected depth), not 0 m (default True).
    depth_source : callable | DepthSource | local checkpoint directory, optional
        Estimates metric z-depth from the image when a sample brings no depth
        (:mod:`fogsim.integrations.depth_source`; never downloads).
    p : float
        Probability of applying the transform (0.5, as albumentations' own transforms).
    """

    class InitSchema(BaseTransformInitSchema):
        # every field is passed through as given: __init__ validates fogsim's parameters itself
        # (one-line FogsimInputError naming the parameter, not a multi-line pydantic report)
        p: Any = 0.5
        beta: Any = None
        mor_range: Any = None
        beta_range: Any = None
        depth_key: Any = "depth"
        depth_type: Any = "z"
        intrinsics: Any = None
        mode: Any = "physical"
        refine: Any = None
        airlight: Any = "reference"
        angstrom_exponent: Any = 0.0
        invalid: Any = "nearest"
        zero_is_invalid: Any = True
        depth_source: Any = None

    def __init__(self, beta: Any = None, mor_range: tuple[float, float] | None = None,
                 beta_range: tuple[float, float] | None = None, depth_key: str = "depth",
                 depth_type: str = "z", intrinsics: Any = None, mode: str = "physical",
                 refine: str | None = None, airlight: Any = "reference",
                 angstrom_exponent: float = 0.0, invalid: str = "nearest",
                 zero_is_invalid: bool = True, depth_source: Any = None, p: float = 0.5) -> None:
        super().__init__(p=check_probability(p))
        self._in_compose = False  # the base class seeds the instance too: only a Compose after it
        self.sampler = density_sampler(beta, mor_range=mor_range, beta_range=beta_range)
        if not isinstance(depth_key, str) or not depth_key:
            raise FogsimInputError(f"depth_key={depth_key!r}: expected the data key (a str) of the depth")
        if not isinstance(zero_is_invalid, (bool, np.bool_)):
            raise FogsimInputError(f"zero_is_invalid={zero_is_invalid!r}: expected True or False")
        # the checks fog_image and Fog apply at the first fogged sample, run here, at
        # construction (not first inside a DataLoader worker): the exponent's range of
        # Fog.angstrom_exponent, FogConfig's refinements, the airlight's methods or values
        angstrom_exponent = Fog(0.0, angstrom_exponent=angstrom_exponent).angstrom_exponent
        if refine is not None:
            FogConfig(refine=refine)
            if refine == "dbf":
                raise FogsimInputError("refine='dbf': needs DBF labels, which the albumentations "
                                       "transform does not pass; expected 'none' or 'guided'")
        if airlight is not None:  # (None: fog_image's default estimator)
            # estimate_airlight's own dispatch (a method name, or one or three values in
            # [0, 1]) on a 1x1 probe: refused here as the first sample would refuse it
            estimate_airlight(_AIRLIGHT_PROBE, airlight)
        if depth_type not in ("z", "distance"):
            raise FogsimInputError(f"depth_type={depth_type!r}: expected 'z' or 'distance'")
        if invalid not in ("nearest", "error"):
            raise FogsimInputError(f"invalid={invalid!r}: expected 'nearest' or 'error'")
        from fogsim.image.compose import normalize_mode

        mode = normalize_mode(mode)
        intrinsics = intrinsics_from_spec(intrinsics)
        if depth_type == "z" and intrinsics is None:
            raise FogsimInputError("intrinsics: depth_type='z' needs camera intrinsics; pass "
                                   "intrinsics= or depth_type='distance'")
        self.beta = beta
        self.mor_range = None if mor_range is None else tuple(float(v) for v in mor_range)
        self.beta_range = None if beta_range is None else tuple(float(v) for v in beta_range)
        self.depth_key = depth_key
        self.depth_type = depth_type
        self.intrinsics = intrinsics
        self.mode = mode
        self.refine = refine
        self.airlight = airlight
        self.angstrom_exponent = angstrom_exponent
        self.invalid = invalid
        self.zero_is_invalid = bool(zero_is_invalid)
        from fogsim.integrations.depth_source import as_depth_source

        self.depth_source = as_depth_source(depth_source, depth_type)

    # -- serialization (A.to_dict / A.from_dict / A.save / A.load) -----------------------------
    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return ("beta", "mor_range", "beta_range", "depth_key", "depth_type", "intrinsics", "mode",
                "refine", "airlight", "angstrom_exponent", "invalid", "zero_is_invalid",
                "depth_source")

    def get_transform_init_args(self) -> dict[str, Any]:
        """Every setting as plain data: the sampler as its dict (``sampler_from_dict`` reads it),
        the intrinsics as a dict of their fields."""
        args: dict[str, Any] = {
            "beta": None, "mor_range": _plain(self.mor_range), "beta_range": _plain(self.beta_range),
            "depth_key": self.depth_key, "depth_type": self.depth_type,
            "intrinsics": None if self.intrinsics is None else dataclasses.asdict(self.intrinsics),
            "mode": self.mode, "refine": self.refine, "airlight": _plain(self.airlight),
            "angstrom_exponent": self.angstrom_exponent, "invalid": self.invalid,
            "zero_is_invalid": self.zero_is_invalid,
            # a checkpoint directory round-trips; a callable cannot be written to JSON / YAML
            "depth_source": None if self.depth_source is None else self.depth_source.checkpoint,
        }
        if self.mor_range is None and self.beta_range is None:
            args["beta"] = _plain(self.sampler.config())
        return args

    # -- parameters -----------------------------------------------------------------------------
    def get_params(self) -> dict[str, Any]:
        # a medium, stated as the distribution states densities (a plain dict: logged, replayed)
        fog = self.sampler.sample_fog(self.random_generator, angstrom_exponent=self.angstrom_exponent)
        return {"fog": fog.stated(), "beta_per_m": fog.sigma_t_per_m, "mor_m": fog.mor_m}

    def set_random_seed(self, seed: int | None) -> None:
        # A.Compose seeds each of its transforms when it is built (also with seed=None): the
        # one sign that this instance runs inside a pipeline, where an unregistered depth
        # would not follow the pipeline's flips and crops
        self._in_compose = True
        super().set_random_seed(seed)

    def add_targets(self, additional_targets: dict[str, str]) -> None:
        # A.Compose hands every transform its additional targets: remember how the depth is
        # registered ("mask" for one image, "masks" for an images= batch), to refuse a batch of
        # depth maps registered as one mask (spatial transforms would move it along the wrong axes)
        self._depth_target = dict(additional_targets or {}).get(self.depth_key, getattr(
            self, "_depth_target", None))
        self._in_compose = True
        super().add_targets(additional_targets)

    def apply_with_params(self, params: dict[str, Any], *args: Any, **kwargs: Any) -> dict[str, Any]:
        # the depth comes with the data of this call (also in ReplayCompose.replay), never from
        # the instance; it is handed to apply() without entering the saved parameters
        depth = kwargs.get(self.depth_key)
        if depth is None and self.depth_source is not None and params:
            if kwargs.get("image") is not None:
                depth = self.depth_source(kwargs["image"])
            elif kwargs.get("images") is not None:
                depth = np.stack([self.depth_source(im) for im in kwargs["images"]])
        elif depth is not None and getattr(self, "_in_compose", False) and \
                getattr(self, "_depth_target", None) is None and \
                self.depth_key not in ("mask", "masks") and not getattr(self, "_warned", False):
            # ("mask" / "masks": albumentations' own targets, moved by its spatial transforms)
            # albumentations passes an unregistered key through untouched: a flip or crop before
            # the fog moves the image but not its depth, and the fog follows the wrong depth
            import warnings

            self._warned = True
            warnings.warn(f"{self.depth_key}: not a registered target of the A.Compose, so "
                          "spatial transforms do not move it with the image; register it with "
                          f"additional_targets={{'{self.depth_key}': 'mask'}} ('masks' for an "
                          "images= batch)", UserWarning, stacklevel=3)
        if depth is None:
            raise FogsimInputError(f"{self.depth_key}: missing; call the pipeline with "
                                   f"{self.depth_key}=<(H, W) depth in metres> and register it with "
                                   f"additional_targets={{'{self.depth_key}': 'mask'}}")
        if kwargs.get("images") is not None and getattr(self, "_depth_target", None) == "mask" and \
                np.ndim(depth) == 3 and np.shape(depth)[2] != 1:
            raise FogsimInputError(f"{self.depth_key}: {np.shape(depth)} depth maps for an images= "
                                   f"batch are registered as one 'mask'; register them with "
                                   f"additional_targets={{'{self.depth_key}': 'masks'}} so that "
                                   "spatial transforms move each with its image")
        return super().apply_with_params({**params, "_depth": depth}, *args, **kwargs)

    def _depth_of(self, depth: Any, shape: tuple[int, ...], index: int | None = None,
                  count: int | None = None) -> np.ndarray:
        d = np.asarray(depth)
        hw = tuple(shape[:2])
        if d.ndim == 3 and d.shape[:2] == hw and d.shape[2] == 1:
            d = d[..., 0]  # (H, W, 1)
        elif d.ndim in (3, 4) and d.shape[1:3] == hw and (d.ndim == 3 or d.shape[3] == 1):
            # (N, H, W[, 1]): a stack of depth maps ("masks"), one per image or one (1, H, W)
            n = d.shape[0]
            if n == 1:
                d = d[0]
            elif index is None:
                raise FogsimInputError(f"{self.depth_key}: {n} depth maps {d.shape} for one image; "
                                       f"expected (H, W) or (1, H, W)")
            elif count is not None and n != count:
                raise FogsimInputError(f"{self.depth_key}: {n} depth maps {d.shape} for {count} "
                                       "images; expected one per image or one shared map")
            else:
                d = d[index]
            d = d[..., 0] if d.ndim == 3 else d
        if d.shape != tuple(shape[:2]):
            raise FogsimInputError(f"{self.depth_key}: shape {d.shape} does not match the image "
                                   f"{tuple(shape[:2])}")
        if not np.issubdtype(d.dtype, np.floating):
            raise FogsimInputError(f"{self.depth_key}: dtype {d.dtype}; expected float metres "
                                   "(convert raw sensor units first)")
        if self.zero_is_invalid and (d == 0).any():
            d = np.where(d == 0, np.nan, d)
        finite = d[np.isfinite(d)]
        if finite.size:  # as every other path: normalised depth would give almost no fog
            check_depth_stats(0, float(finite.min()), float(finite.max()), self.depth_key,
                              "give the depth in metres")
        return d

    def apply(self, img: np.ndarray, beta_per_m: float = 0.0, fog: dict | None = None,
              _depth: Any = None, _index: int | None = None, _count: int | None = None,
              **params: Any) -> np.ndarray:
        if _depth is None:
            raise FogsimInputError(f"{self.depth_key}: missing")
        depth_m = self._depth_of(_depth, img.shape, _index, _count)
        if beta_per_m <= 0:
            return img
        fog = medium_from_dict(fog) if fog is not None else \
            Fog.from_beta(beta_per_m, angstrom_exponent=self.angstrom_exponent)
        if img.dtype == np.uint8:
            kw = {"depth_m": depth_m} if self.depth_type == "z" else {"distance_m": depth_m}
            res = fog_image(img, fog=fog, intrinsics=self.intrinsics, mode=self.mode,
                            refine=self.refine, airlight=self.airlight, invalid=self.invalid, **kw)
            foggy, airlight = res.foggy, res.airlight.value
        elif np.issubdtype(img.dtype, np.floating):
            foggy, airlight = self._apply_float(img, depth_m, fog)
        else:
            raise FogsimInputError(f"image: dtype {img.dtype}; expected uint8 or float in [0, 1]")
        a = [float(v) for v in airlight]
        if _index is None:
            self.params["airlight"] = a
        else:
            self.params.setdefault("airlight", []).append(a)
        return foggy

    def apply_to_images(self, images: np.ndarray, *args: Any, **params: Any) -> np.ndarray:
        self.params.pop("airlight", None)
        out = np.stack([self.apply(im, *args, _index=i, _count=len(images), **params)
                        for i, im in enumerate(images)])
        return np.require(out, requirements=["C_CONTIGUOUS"])

    def _apply_float(self, img: np.ndarray, depth_m: np.ndarray, fog: Fog) -> tuple[np.ndarray, Any]:
        """float sRGB-encoded [0, 1] in, float out: the steps of fog_image on float values."""
        from fogsim.camera.geometry import z_depth_to_distance
        from fogsim.image.compose import compose_fog
        from fogsim.image.depth_fill import fill_invalid_nearest
        from fogsim.image.pipeline import refine_transmittance

        if img.ndim != 3 or img.shape[2] != 3:
            raise FogsimInputError(f"image: expected (H, W, 3) RGB, got shape {img.shape}")
        x = np.asarray(img)
        fin = np.isfinite(x)
        n_bad = int(x.size - np.count_nonzero(fin))
        check_float_image_stats(n_bad, x.size, float(x[fin].min()) if n_bad < x.size else 0.0,
                                float(x[fin].max()) if n_bad < x.size else 0.0, name="image")
        d = np.asarray(depth_m, dtype=np.float64)
        if (d < 0).any():
            raise FogsimInputError(f"{self.depth_key}: contains negative values; expected metres >= 0")
        if np.isnan(d).any():
            if self.invalid == "error":
                raise FogsimInputError(f"{self.depth_key}: contains {int(np.isnan(d).sum())} NaN "
                                       "pixels (invalid='error')")
            d = fill_invalid_nearest(d)
        ref = self.mode == "reference"
        dist = z_depth_to_distance(d, self.intrinsics, "reference" if ref else "physical") \
            if self.depth_type == "z" else d
        beta = fog.sigma_t_per_m if fog.is_grey else np.asarray(fog.sigma_t_rgb())
        with np.errstate(invalid="ignore"):
            t0 = np.exp(-(dist[..., None] * beta if np.ndim(beta) else dist * beta))
        t0 = np.nan_to_num(t0, nan=0.0)
        refine = self.refine if self.refine is not None else ("guided" if ref else "none")
        t = refine_transmittance(t0, x, refine)
        L = estimate_airlight(x, self.airlight)
        out = compose_fog(x, np.clip(t, 0.0, 1.0), L.value, mode=self.mode, output="float")
        return out.astype(img.dtype, copy=False), L.value
