r"""torchvision transforms v2: physical fog with metric depth (optional extra ``torchvision``).

:class:`PhysicalFog` is a ``torchvision.transforms.v2.Transform``: it works inside ``v2.Compose``
(and ``v2.RandomApply``, ``v2.RandomChoice``) and on every sample structure v2 takes -- a single
image, ``(image, target)`` tuples, dicts, nested containers of tv_tensors. The image
(``tv_tensors.Image``, a plain tensor image or a PIL image; ``(3, H, W)`` or a batch
``(B, 3, H, W)``; uint8 or float in [0, 1]) is fogged with :class:`fogsim.torch.PhysicalFog`
(:math:`I = tR + (1-t)L`, :math:`t = e^{-\beta D}`, MOR = ln 20 / beta); everything else passes
through unchanged.

The depth (metres, z-depth or ray distance, see ``depth_type``) is part of the sample:

* a :class:`Depth` tv_tensor anywhere in it (a ``tv_tensors.Mask`` subclass, so v2's geometric
  transforms -- flips, crops, resizes, affine -- move it with the image using nearest
  interpolation, and colour transforms, ``ToDtype`` and ``Normalize`` leave it alone);
* or a dict entry under ``depth_key`` (``"depth"``): a ``Depth``, a ``tv_tensors.Mask`` (moved
  with the image as above) or a plain tensor (v2 passes plain tensors through, so it is not
  moved: only for pipelines without geometric transforms before the fog);
* or the second of two positional inputs: ``fog(image, depth)``.

Its shape is ``(H, W)``, ``(1, H, W)`` or, for a batch, ``(B, 1, H, W)``. Fog density per image
from a :mod:`fogsim.augment` distribution, drawn with torch's global generator like v2's own
random transforms (``torch.manual_seed`` makes it reproducible; seed DataLoader workers as
usual). ``p`` (default 0.5, as v2's ``Random*`` transforms) is the probability of fog per image.
The parameters of the last call are in :attr:`PhysicalFog.last_params`.

A crop or resize before the fog changes the camera intrinsics that turn z-depth into ray
distance: put the fog first, or give ray distances (``depth_type="distance"``). An
``Intrinsics`` that states its image size (``width=``, ``height=``) is checked against the image
the fog gets, as in :func:`fogsim.image.fog_image`: a crop before a z-depth fog is then refused
instead of fogged with the full frame's rays.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

try:
    import PIL.Image
    import torch
    from torchvision import tv_tensors
    from torchvision.transforms import v2
    from torchvision.transforms.v2 import functional as TF
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise FogsimDependencyError("fogsim.integrations.torchvision needs torchvision (transforms v2, "
                                ">= 0.16): pip install torchvision (or pip install "
                                "'fogsim[torchvision]')") from exc

from fogsim.augment._checks import check_probability
from fogsim.augment.samplers import density_sampler
from fogsim.integrations._call_state import call_state, current
from fogsim.torch.transforms import PhysicalFog as _TorchFog

__all__ = ["Depth", "PhysicalFog"]


class Depth(tv_tensors.Mask):
    """A depth map in metres as a tv_tensor: moved like a mask (nearest) by v2's geometric
    transforms, left alone by colour and dtype transforms, found by :class:`PhysicalFog`."""


def _find_depth(obj: Any, key: str) -> Any:
    if isinstance(obj, Depth):
        return obj
    if isinstance(obj, dict):
        if key in obj:
            return obj[key]
        items = obj.values()
    elif isinstance(obj, (list, tuple)):
        items = obj
    else:
        return None
    for it in items:
        found = _find_depth(it, key)
        if found is not None:
            return found
    return None


def _is_image(x: Any) -> bool:
    return isinstance(x, (tv_tensors.Image, PIL.Image.Image)) or (
        isinstance(x, torch.Tensor) and not isinstance(x, tv_tensors.TVTensor))


class PhysicalFog(v2.Transform):
    r"""Physical fog as a torchvision v2 transform; the depth travels in the sample.

    Parameters
    ----------
    beta : sampler spec, optional
        Fog-density distribution (a :mod:`fogsim.augment` sampler, a plain dict
        ``{"type": "UniformMOR", "low_m": 150, "high_m": 600}``, a fixed beta in 1/m,
        ``"foggy_cityscapes"``), or ``mor_range=(lo_m, hi_m)`` / ``beta_range=(lo, hi)``.
    depth_key : str
        Dict key of the depth map in the sample.
    p : float
        Probability of fog per image.
    mode, airlight, depth_type, intrinsics, angstrom_exponent, check_values, **fog_kwargs
        As :class:`fogsim.torch.PhysicalFog` (``depth_source=`` too: it estimates the depth of
        a sample that brings none).

    Examples
    --------
    >>> from torchvision.transforms import v2                                # doctest: +SKIP
    >>> tf = v2.Compose([v2.RandomHorizontalFlip(), PhysicalFog(mor_range=(150, 600),
    ...                  depth_type="distance", p=1.0), v2.ToDtype(torch.float32, scale=True)])  # doctest: +SKIP
    >>> out = tf({"image": tv_tensors.Image(img), "depth": Depth(depth_m)})  # doctest: +SKIP
    """

    def __init__(self, beta: Any = None, *, mor_range: Any = None, beta_range: Any = None,
                 depth_key: str = "depth", p: float = 0.5, mode: str = "physical",
                 airlight: Any = "reference", depth_type: str = "z", intrinsics: Any = None,
                 angstrom_exponent: float = 0.0, check_values: bool = True, **fog_kwargs: Any) -> None:
        super().__init__()
        p = check_probability(p)
        for bad in ("return_params",):
            if bad in fog_kwargs:
                raise FogsimInputError(f"{bad}: not an option of the torchvision PhysicalFog")
        if isinstance(intrinsics, dict):
            from fogsim.camera.intrinsics import Intrinsics

            intrinsics = Intrinsics(**intrinsics)
        self.beta = density_sampler(beta, mor_range=mor_range, beta_range=beta_range)
        self.p = float(p)
        self.depth_key = depth_key
        self._fog = _TorchFog(self.beta, mode=mode, airlight=airlight, depth_type=depth_type,
                              intrinsics=intrinsics, angstrom_exponent=angstrom_exponent,
                              check_values=check_values, **fog_kwargs)
        self.last_params: dict[str, torch.Tensor] | None = None

    def forward(self, *inputs: Any) -> Any:
        # v2 flattens the sample and loses its keys: find the depth first, then run v2's own
        # forward (make_params, then transform per leaf)
        sample = inputs if len(inputs) > 1 else inputs[0]
        depth = _find_depth(sample, self.depth_key)
        if depth is None and len(inputs) == 2 and isinstance(inputs[1], torch.Tensor):
            depth = inputs[1]
        if depth is None and len(inputs) == 2 and isinstance(inputs[1], np.ndarray):
            raise FogsimInputError(f"depth: a numpy array {inputs[1].shape}; expected a torch "
                                   "tensor or a fogsim Depth tv_tensor (torch.from_numpy(depth))")
        with call_state(self, depth):  # per thread: a shared instance is safe
            return super().forward(*inputs)

    def _needs_transform_list(self, flat_inputs: list[Any]) -> list[bool]:
        # v2 takes the first plain tensor of a sample without a tv_tensors.Image as the image
        # and passes the others through: a plain-tensor depth placed before the image
        # ({"depth": d, "image": img}) was taken as the image and the sample came back unfogged.
        # The depth is not a candidate: v2's rule is applied to the other leaves.
        depth = current(self)
        if depth is None:
            return super()._needs_transform_list(flat_inputs)
        rest = iter(super()._needs_transform_list([x for x in flat_inputs if x is not depth]))
        return [False if x is depth else next(rest) for x in flat_inputs]

    def make_params(self, flat_inputs: list[Any]) -> dict[str, Any]:
        depth = current(self)
        images = [x for x in flat_inputs if x is not depth and _is_image(x)]
        if any(isinstance(x, tv_tensors.Video) for x in flat_inputs):
            raise FogsimInputError("images: tv_tensors.Video is not supported; fog the frames as a "
                                   "batch (B, 3, H, W) image")
        if not images:
            return {"depth": depth, "beta_per_m": None}
        if len(images) > 1:
            raise FogsimInputError(f"images: {len(images)} images in one sample but one depth map; "
                                   "fog each image with its own depth")
        img = images[0]
        bsz = img.shape[0] if isinstance(img, torch.Tensor) and img.ndim == 4 else 1
        u = torch.rand(bsz, dtype=torch.float64)
        beta = torch.as_tensor(self.beta.quantile_beta(u), dtype=torch.float64).reshape(bsz)
        applied = (torch.rand(bsz) < self.p) if self.p < 1.0 else torch.ones(bsz, dtype=torch.bool)
        beta = torch.where(applied, beta, torch.zeros_like(beta))
        # a beta = 0 draw (a clear curriculum stage) is no fog: logged as not applied (as the
        # kornia and LiDAR augmentors), and the image comes back exactly as it was
        return {"depth": depth, "beta_per_m": beta, "applied": applied & (beta > 0)}

    def transform(self, inpt: Any, params: dict[str, Any]) -> Any:
        depth = params["depth"]
        if inpt is depth or not _is_image(inpt) or params["beta_per_m"] is None:
            return inpt
        source = self._fog.depth_source
        if depth is None and source is not None:  # estimated from the image (fogsim.torch's)
            pil_in = isinstance(inpt, PIL.Image.Image)
            x0 = TF.pil_to_tensor(inpt) if pil_in else inpt.as_subclass(torch.Tensor)
            with torch.no_grad():
                depth = source(x0 if x0.ndim == 4 else x0[None])
            if x0.ndim == 3:
                depth = depth[0]
        if depth is None:
            raise FogsimInputError(
                f"depth: missing; put the metric depth in the sample: a fogsim Depth tv_tensor, a "
                f"dict entry {self.depth_key!r} (tv_tensors.Mask or tensor), or call "
                "fog(image, depth)")
        pil = isinstance(inpt, PIL.Image.Image)
        img = TF.pil_to_tensor(inpt) if pil else inpt.as_subclass(torch.Tensor)
        if img.ndim not in (3, 4) or img.shape[-3] != 3:
            raise FogsimInputError(f"images: expected (3, H, W) or (B, 3, H, W), got {tuple(img.shape)}")
        batched = img.ndim == 4
        x = img if batched else img[None]
        b, _, h, w = x.shape
        d = torch.as_tensor(depth).as_subclass(torch.Tensor)
        if d.ndim == 2:
            d = d[None, None]
        elif d.ndim == 3:
            d = d[:, None] if batched and d.shape[0] == b and b != 1 else d[None]
        if d.ndim != 4 or d.shape[1] != 1 or tuple(d.shape[2:]) != (h, w) or d.shape[0] not in (1, b):
            raise FogsimInputError(f"depth: shape {tuple(torch.as_tensor(depth).shape)} does not "
                                   f"match the image {tuple(img.shape)}")
        d = d.expand(b, 1, h, w).to(x.device)  # dtypes and values: checked by the torch fog
        beta = params["beta_per_m"].to(x.device)
        applied = params["applied"].to(x.device)
        out, used = self._fog.apply(x, d, {"beta_per_m": beta, "applied": applied})
        if not bool(applied.all()):  # images without fog come back exactly as they were
            out = torch.where(applied[:, None, None, None], out, x)
        used["mor_m"] = torch.where(beta > 0, used["mor_m"], torch.full_like(beta, math.inf))
        self.last_params = used
        out = out if batched else out[0]
        if pil:
            return TF.to_pil_image(out)
        return tv_tensors.wrap(out, like=inpt) if isinstance(inpt, tv_tensors.TVTensor) else out

    def extra_repr(self) -> str:
        return (f"beta={self.beta!r}, p={self.p}, mode={self._fog.mode!r}, "
                f"depth_type={self._fog.depth_type!r}, depth_key={self.depth_key!r}")
