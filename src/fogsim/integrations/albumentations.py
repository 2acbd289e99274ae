r"""albumentations transform with metric depth as an additional target (optional extra).

:class:`PhysicalFog` is an ``albumentations.ImageOnlyTransform`` that reads the depth map of the
same sample from the data dict (key ``depth`` by default) and applies
:func:`fogsim.image.fog_image`: :math:`I = tR + (1-t)L`, :math:`t = e^{-\beta D}`, with beta drawn
per call from a :mod:`fogsim.augment` distribution using the transform's own
``numpy.random.Generator`` (so ``A.Compose(..., seed=...)`` makes it reproducible). Register the
depth as a mask target so that spatial transforms before it move the depth with the image::

    import albumentations as A
    from fogsim.augment import UniformMOR
    from fogsim.integrations.albumentations import PhysicalFog

    aug = A.Compose([A.HorizontalFlip(p=0.5),
                     PhysicalFog(UniformMOR(150, 600), depth_type="distance")],
                    additional_targets={"depth": "mask"}, seed=0)
    out = aug(image=rgb_uint8, depth=depth_m)

The parameters applied are in ``transform.params`` / ``get_applied_params()`` and, with
``A.Compose(save_applied_params=True)``, in ``out["applied_transforms"]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

try:
    import albumentations as A
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise FogsimDependencyError("fogsim.integrations.albumentations needs albumentations: "
                                "pip install albumentations (or pip install 'fogsim[albumentations]')"
                                ) from exc

from fogsim.augment.samplers import as_density_sampler
from fogsim.camera.intrinsics import Intrinsics
from fogsim.image.pipeline import fog_image
from fogsim.physics.fog import Fog
from fogsim.physics.medium import medium_from_dict

__all__ = ["PhysicalFog"]


class PhysicalFog(A.ImageOnlyTransform):
    """Depth-aware physical fog for albumentations pipelines.

    Parameters
    ----------
    beta : sampler spec
        Fog-density distribution (:mod:`fogsim.augment`: ``UniformMOR``, ``LogUniformBeta``,
        ``DiscreteBeta``, a ``Curriculum``, a fixed beta in 1/m, or ``"foggy_cityscapes"``).
    depth_key : str
        Key of the depth map (H, W) in metres in the data dict.
    depth_type : {"z", "distance"}
        Planar z-depth (needs ``intrinsics``) or camera-to-point distance.
    intrinsics : Intrinsics, optional
        Camera intrinsics for ``depth_type="z"``.
    mode : {"physical", "reference"}
        As :func:`fogsim.image.fog_image`.
    refine : {"none", "guided"}, optional
        Transmittance refinement (default as :func:`fog_image`: guided in reference mode).
    airlight : "reference" | "dcp" | (3,) values
        Airlight estimator or value (sRGB-encoded [0, 1]).
    angstrom_exponent : float
        Per-channel extinction exponent (0: grey fog).
    p : float
        Probability of applying the transform.
    """

    def __init__(self, beta: Any = "foggy_cityscapes", depth_key: str = "depth",
                 depth_type: str = "z", intrinsics: Intrinsics | None = None,
                 mode: str = "physical", refine: str | None = None, airlight: Any = "reference",
                 angstrom_exponent: float = 0.0, p: float = 1.0) -> None:
        super().__init__(p=p)
        if depth_type not in ("z", "distance"):
            raise FogsimInputError(f"depth_type={depth_type!r}: expected 'z' or 'distance'")
        from fogsim.image.compose import normalize_mode

        mode = normalize_mode(mode)
        if depth_type == "z" and intrinsics is None:
            raise FogsimInputError("intrinsics: depth_type='z' needs camera intrinsics; pass "
                                   "intrinsics= or depth_type='distance'")
        self.beta = as_density_sampler(beta)
        self.depth_key = depth_key
        self.depth_type = depth_type
        self.intrinsics = intrinsics
        self.mode = mode
        self.refine = refine
        self.airlight = airlight
        self.angstrom_exponent = float(angstrom_exponent)

    def get_params(self) -> dict[str, Any]:
        # a medium, stated as the distribution states densities (a plain dict: logged, replayed)
        fog = self.beta.sample_fog(self.random_generator, angstrom_exponent=self.angstrom_exponent)
        return {"fog": fog.stated(), "beta_per_m": fog.sigma_t_per_m, "mor_m": fog.mor_m}

    def get_params_dependent_on_data(self, params: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
        if self.depth_key not in data or data[self.depth_key] is None:
            raise FogsimInputError(f"{self.depth_key}: missing; call the pipeline with "
                                   f"{self.depth_key}=<(H, W) depth in metres> and register it with "
                                   f"additional_targets={{'{self.depth_key}': 'mask'}}")
        depth = np.asarray(data[self.depth_key])
        if depth.ndim == 3 and depth.shape[2] == 1:
            depth = depth[..., 0]
        image = data.get("image")
        if image is not None and depth.shape != np.asarray(image).shape[:2]:
            raise FogsimInputError(f"{self.depth_key}: shape {depth.shape} does not match the image "
                                   f"{np.asarray(image).shape[:2]}")
        if not np.issubdtype(depth.dtype, np.floating):
            raise FogsimInputError(f"{self.depth_key}: dtype {depth.dtype}; expected float metres "
                                   "(convert raw sensor units first)")
        self._depth_m = depth  # kept off the params so that logged parameters stay small
        return {}

    def apply(self, img: np.ndarray, beta_per_m: float = 0.0, fog: dict | None = None,
              **params: Any) -> np.ndarray:
        depth_m = getattr(self, "_depth_m", None)
        if depth_m is None:
            raise FogsimInputError(f"{self.depth_key}: missing")
        if beta_per_m <= 0:
            return img
        fog = medium_from_dict(fog) if fog is not None else \
            Fog.from_beta(beta_per_m, angstrom_exponent=self.angstrom_exponent)
        kw = {"depth_m": depth_m} if self.depth_type == "z" else {"distance_m": depth_m}
        res = fog_image(img, fog=fog, intrinsics=self.intrinsics, mode=self.mode,
                        refine=self.refine, airlight=self.airlight, **kw)
        self.params["airlight"] = [float(v) for v in res.airlight.value]
        self._depth_m = None
        return res.foggy

    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return ("depth_key", "depth_type", "mode", "refine", "airlight", "angstrom_exponent")
