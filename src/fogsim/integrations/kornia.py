r"""kornia augmentation: physical fog with metric depth (optional extra ``kornia``).

:class:`PhysicalFog` is a real ``kornia.augmentation.IntensityAugmentationBase2D`` (an
``AugmentationBase2D``): it composes with ``kornia.augmentation.AugmentationSequential``,
``ImageSequential`` and ``torch.nn.Sequential``, and takes kornia's ``p``, ``p_batch``,
``same_on_batch`` and ``keepdim``. The fog is the batched :class:`fogsim.torch.PhysicalFog`
(:math:`I = tR + (1-t)L`, :math:`t = e^{-\beta D}`, MOR = ln 20 / beta) on float images in
[0, 1] (kornia's convention; sRGB-encoded values).

Where the depth comes from (metres, z-depth or ray distance, see ``depth_type``):

* **AugmentationSequential** -- kornia has no custom data keys, so pass the depth as a ``mask``
  (``data_keys=["input", "mask"]``): geometric augmentations before the fog move it with the image
  (masks are resampled with nearest interpolation), the fog reads it when it is applied and leaves
  it unchanged. With several masks, ``depth_mask_index`` says which one is the depth (default:
  the first). The fog must be a direct child of the ``AugmentationSequential`` (a nested
  ``ImageSequential`` runs all its children on the image before any mask).
* **a direct call** -- ``fog(images, depth=depth)``.
* **ImageSequential / nn.Sequential** (image-only containers) -- an RGB-D input ``(B, 4, H, W)``
  whose last channel is the depth (the output keeps the depth channel unchanged), or
  ``depth_source=`` a callable ``images -> depth (B, 1, H, W)`` (e.g. a metric monocular depth
  model).

Parameters are sampled apart from applying them: :class:`FogParameterGenerator` (a kornia
``RandomGeneratorBase``) draws ``beta_per_m`` from a :mod:`fogsim.augment` distribution with
torch's global generator (kornia's seeding convention: ``torch.manual_seed``), one value per
sample or one per batch with ``same_on_batch=True``. ``fog(x, depth=d, params=fog._params)`` and
``aug(x, d, params=aug._params)`` replay a draw; ``fog.last_params`` holds what was applied
(``beta_per_m``, ``mor_m``, ``airlight``, ``applied``) for logging.

Geometry: z-depth is turned into ray distance with the camera ``intrinsics`` of the image as the
fog sees it. A crop or resize before the fog changes the intrinsics: put the fog first, or give
ray distances (``depth_type="distance"``), which nearest-neighbour warps keep valid. An
``Intrinsics`` that states its image size (``width=``, ``height=``) is checked against the batch
(as :func:`fogsim.image.fog_image`): a crop before a z-depth fog is then refused.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Callable

from fogsim.errors import FogsimDependencyError, FogsimInputError

try:
    import torch
    from kornia.augmentation import IntensityAugmentationBase2D
    from kornia.augmentation.random_generator import RandomGeneratorBase
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise FogsimDependencyError("fogsim.integrations.kornia needs kornia and PyTorch: pip install "
                                "kornia (or pip install 'fogsim[kornia]')") from exc

from fogsim.augment.samplers import density_sampler
from fogsim.integrations._call_state import call_state, current
from fogsim.torch.transforms import PhysicalFog as _TorchFog
from fogsim.torch.transforms import check_depth_dtype

__all__ = ["FogParameterGenerator", "PhysicalFog"]


class FogParameterGenerator(RandomGeneratorBase):
    """kornia parameter generator: ``beta_per_m`` (B,) float64 from a fog-density sampler.

    One ``u ~ U[0, 1)`` per sample (one for the batch with ``same_on_batch``) from torch's global
    generator, mapped through the sampler's quantile function.
    """

    def __init__(self, sampler: Any) -> None:
        super().__init__()
        self.sampler = sampler

    def make_samplers(self, device: torch.device, dtype: torch.dtype) -> None:
        # nothing to build: the quantile function maps uniforms; kornia calls this on .to()
        self._rng_device = torch.device(device) if device is not None else torch.device("cpu")

    def forward(self, batch_shape: Any, same_on_batch: bool = False) -> dict[str, torch.Tensor]:
        bsz = int(batch_shape[0])
        dev = getattr(self, "_rng_device", torch.device("cpu"))
        u = torch.rand(1 if same_on_batch else bsz, dtype=torch.float64, device=dev)
        if same_on_batch:
            u = u.expand(bsz)
        beta = torch.as_tensor(self.sampler.quantile_beta(u), dtype=torch.float64)
        return {"beta_per_m": beta.reshape(bsz)}

    def __repr__(self) -> str:
        return f"beta={self.sampler!r}"


def _container_depth(index: int) -> tuple[Any, str | None]:
    """The depth mask of the kornia ``AugmentationSequential`` step that is calling the fog.

    kornia applies each child to every data key, the image first; the container's dispatcher
    (``AugmentationSequentialOps.transform``, kornia 0.7 to 0.9) holds this step's inputs, the
    masks already moved by the children before. Returns (depth or None, why not)."""
    ops_mod = sys.modules.get("kornia.augmentation.container.ops")
    if ops_mod is None:
        return None, None
    seq_ops = getattr(ops_mod, "AugmentationSequentialOps", None)
    from kornia.augmentation.container.image import ImageSequential

    frame = sys._getframe(2)
    nested = False
    for _ in range(32):
        if frame is None:
            break
        slf = frame.f_locals.get("self")
        name = frame.f_code.co_name
        if seq_ops is not None and isinstance(slf, seq_ops) and name == "transform":
            if nested:
                return None, ("PhysicalFog is inside a nested ImageSequential, which runs all its "
                              "children on the image before any mask; make it a direct child of "
                              "the AugmentationSequential")
            args, keys = frame.f_locals.get("arg"), frame.f_locals.get("_data_keys")
            if args is None or keys is None:
                return None, "kornia's AugmentationSequential changed its dispatcher"
            masks = [a for a, k in zip(args, keys) if getattr(k, "name", str(k)).upper() == "MASK"]
            if len(masks) <= index:
                return None, (f"the AugmentationSequential call has {len(masks)} mask(s); the depth "
                              f"is mask {index} (depth_mask_index)")
            depth = masks[index]
            if isinstance(depth, (list, tuple)):
                return None, "the depth mask is a list of masks; pass one (B, 1, H, W) tensor"
            _check_caller_mask_dtype(frame, index)
            return depth, None
        if isinstance(slf, ImageSequential) and name == "transform_inputs":
            nested = True
        frame = frame.f_back
    if nested:
        return None, "ImageSequential hands the fog the image only"
    return None, None


def _check_caller_mask_dtype(frame: Any, index: int) -> None:
    """kornia casts integer masks to the image's float dtype before any child sees them, so a
    raw integer depth (KITTI uint16 = metres * 256) would pass as metres: find the mask as the
    caller gave it (``AugmentationSequential.forward``) and refuse an integer dtype the way the
    torch fog does."""
    from kornia.augmentation.container.augment import AugmentationSequential

    for _ in range(16):
        frame = frame.f_back
        if frame is None:
            return
        if isinstance(frame.f_locals.get("self"), AugmentationSequential) and \
                frame.f_code.co_name == "forward":
            args, keys = frame.f_locals.get("args"), frame.f_locals.get("original_data_keys")
            if args is None or keys is None:
                return
            masks = [a for a, k in zip(args, keys) if getattr(k, "name", str(k)).upper() == "MASK"]
            if len(masks) > index and isinstance(masks[index], torch.Tensor):
                check_depth_dtype(masks[index].dtype)
            return


class PhysicalFog(IntensityAugmentationBase2D):
    r"""Physical fog as a kornia augmentation (depth as a mask data key, an RGB-D channel, a
    ``depth=`` argument or a ``depth_source``).

    Parameters
    ----------
    beta : sampler spec, optional
        Fog-density distribution (:mod:`fogsim.augment`: a sampler, a plain dict
        ``{"type": "UniformMOR", "low_m": 150, "high_m": 600}``, a fixed beta in 1/m,
        ``"foggy_cityscapes"``); or give ``mor_range=(lo_m, hi_m)`` / ``beta_range=(lo, hi)``.
        None of them: the Foggy Cityscapes densities.
    mode, airlight, depth_type, intrinsics, angstrom_exponent, check_values
        As :class:`fogsim.torch.PhysicalFog`.
    depth_mask_index : int
        Which mask of an ``AugmentationSequential`` call is the depth (0: the first).
    depth_source : callable | DepthSource | local checkpoint directory, optional
        Used when no depth is given: a plain callable ``images (B, 3, H, W) float in [0, 1] ->
        depth (B, 1, H, W)`` metres (``DepthSource(fn, batched=True)``), or any
        :class:`fogsim.integrations.depth_source.DepthSource` (a per-image one too).
    p, p_batch, same_on_batch, keepdim
        kornia's: probability per sample (default 0.5, as kornia's own augmentations), per batch,
        one draw for the whole batch, and keep the input rank ((3, H, W) in, (3, H, W) out).
    **fog_kwargs
        Further :class:`fogsim.torch.PhysicalFog` options (``pixel_origin``, ``window``, ...).

    Examples
    --------
    >>> import torch, kornia.augmentation as K                        # doctest: +SKIP
    >>> aug = K.AugmentationSequential(K.RandomHorizontalFlip(),
    ...                                PhysicalFog(mor_range=(150, 600), depth_type="distance", p=1.0),
    ...                                data_keys=["input", "mask"])  # doctest: +SKIP
    >>> foggy, depth = aug(images, depth)                             # doctest: +SKIP
    """

    def __init__(self, beta: Any = None, *, mor_range: Any = None, beta_range: Any = None,
                 mode: str = "physical", airlight: Any = "reference", depth_type: str = "z",
                 intrinsics: Any = None, angstrom_exponent: float = 0.0, check_values: bool = True,
                 depth_mask_index: int = 0, depth_source: Callable[[torch.Tensor], torch.Tensor] | None = None,
                 p: float = 0.5, p_batch: float = 1.0, same_on_batch: bool = False,
                 keepdim: bool = False, **fog_kwargs: Any) -> None:
        super().__init__(p=p, p_batch=p_batch, same_on_batch=same_on_batch, keepdim=keepdim)
        sampler = density_sampler(beta, mor_range=mor_range, beta_range=beta_range)
        for bad in ("p", "return_params", "output"):
            if bad in fog_kwargs:
                raise FogsimInputError(f"{bad}: not an option of the kornia PhysicalFog")
        if isinstance(intrinsics, dict):
            from fogsim.camera.intrinsics import Intrinsics

            intrinsics = Intrinsics(**intrinsics)
        self._fog = _TorchFog(sampler, mode=mode, airlight=airlight, depth_type=depth_type,
                              intrinsics=intrinsics, angstrom_exponent=angstrom_exponent,
                              check_values=check_values, output="float", **fog_kwargs)
        if not isinstance(depth_mask_index, int) or depth_mask_index < 0:
            raise FogsimInputError(f"depth_mask_index={depth_mask_index!r}: expected an int >= 0")
        from fogsim.integrations.depth_source import DepthSource, as_depth_source

        if isinstance(depth_source, (str, os.PathLike)):  # a checkpoint: monocular z-depth
            depth_source = as_depth_source(depth_source, depth_type)
        elif depth_source is not None and not isinstance(depth_source, DepthSource):
            if not callable(depth_source):
                raise FogsimInputError(f"depth_source={depth_source!r}: expected a callable images "
                                       "-> depth, a DepthSource or a local checkpoint directory")
            # kornia's contract: a callable on the batch (the same DepthSource as everywhere,
            # batched), its output checked there
            depth_source = DepthSource(depth_source, batched=True)
        self.depth_mask_index = depth_mask_index
        self.depth_source = depth_source
        self._param_generator = FogParameterGenerator(sampler)
        self.flags = {"mode": mode, "depth_type": depth_type}
        self.last_params: dict[str, torch.Tensor] | None = None

    @property
    def sampler(self) -> Any:
        """The fog-density distribution."""
        return self._fog.sampler.beta

    def forward(self, input: torch.Tensor, params: dict[str, torch.Tensor] | None = None,
                depth: torch.Tensor | None = None, **kwargs: Any) -> torch.Tensor:
        why = None
        if depth is None:
            depth, why = _container_depth(self.depth_mask_index)
        with call_state(self, (depth, why)):  # per thread: a shared instance is safe
            return super().forward(input, params=params, **kwargs)

    # -- applying -------------------------------------------------------------------------------
    def _depth_for(self, images: torch.Tensor, rows: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(rgb (B, 3, H, W), depth (B, 1, H, W)) for a batch as kornia hands it over; ``rows``:
        the samples of the call's batch that ``images`` holds (kornia < 0.9 applies the transform
        to the gated subset only), None: all."""
        b, c, h, w = images.shape
        if c == 4:
            return images[:, :3], images[:, 3:]
        if c != 3:
            raise FogsimInputError(f"images: expected 3 channels (RGB) or 4 (RGB-D), got {c}")
        depth, why = current(self, (None, None))
        if depth is not None and rows is not None:
            if depth.ndim == 4 and depth.shape[0] == rows.shape[0]:
                depth = depth[rows.to(depth.device)]
            elif depth.ndim == 3 and depth.shape[0] == rows.shape[0] != 1:
                depth = depth[rows.to(depth.device)][:, None]
        if depth is None and self.depth_source is not None:
            with torch.no_grad():
                depth = self.depth_source(images)
        if depth is None:
            raise FogsimInputError(
                "depth: missing" + (f" ({why})" if why else "") + "; the fog "
                "needs metric depth: in kornia.augmentation.AugmentationSequential pass it as a mask "
                "(data_keys=['input', 'mask']), call fog(images, depth=depth), give an RGB-D input "
                "(B, 4, H, W) or depth_source=")
        if not isinstance(depth, torch.Tensor):
            raise FogsimInputError(f"depth: expected a torch.Tensor, got {type(depth).__name__}")
        if depth.ndim == 2:
            depth = depth[None, None]
        elif depth.ndim == 3:
            depth = depth[:, None] if depth.shape[0] == b and b != 1 else depth[None]
        if depth.ndim != 4 or depth.shape[1] != 1 or depth.shape[2:] != (h, w) or depth.shape[0] not in (1, b):
            raise FogsimInputError(f"depth: shape {tuple(depth.shape)} does not match the images "
                                   f"{tuple(images.shape)}; expected ({b}, 1, {h}, {w})")
        if depth.shape[0] != b:
            depth = depth.expand(b, 1, h, w)
        return images, depth.to(images.device)

    def apply_transform(self, input: torch.Tensor, params: dict[str, torch.Tensor],
                        flags: dict[str, Any], transform: torch.Tensor | None = None) -> torch.Tensor:
        if "beta_per_m" not in params:
            raise FogsimInputError("params: missing 'beta_per_m' (use generate_parameters())")
        beta = torch.as_tensor(params["beta_per_m"]).to(device=input.device)
        gate = params.get("batch_prob")
        rows = None
        full = torch.atleast_1d(gate).shape[0] if gate is not None else input.shape[0]
        if input.shape[0] != full:
            # kornia < 0.9 applies the transform to the gated subset of the batch only (and 0.7
            # draws the parameters for that subset only)
            rows = torch.atleast_1d(gate > 0.5).cpu()
            if beta.shape[0] == full:
                beta = beta[rows.to(beta.device)]
            gate = None
        if beta.shape != (input.shape[0],):
            raise FogsimInputError(f"params['beta_per_m']: shape {tuple(beta.shape)} for a batch "
                                   f"of {input.shape[0]}")
        rgb, depth = self._depth_for(input, rows)
        applied = (torch.ones(rgb.shape[0], dtype=torch.bool, device=rgb.device) if gate is None
                   or (self.p == 1.0 and self.p_batch == 1.0)
                   else torch.atleast_1d(gate > 0.5).to(rgb.device).expand(rgb.shape[0]))
        beta = torch.where(applied, beta, torch.zeros_like(beta))
        fog_params: dict[str, Any] = {"beta_per_m": beta, "applied": applied & (beta > 0)}
        if "airlight" in params:
            air = torch.as_tensor(params["airlight"]).to(rgb.device)
            fog_params["airlight"] = air[rows.to(rgb.device)] if rows is not None and air.ndim == 2 else air
        # the torch fog checks the batch (empty, dtypes: integer depth is raw sensor units, not
        # metres) and computes half-precision images in float32
        foggy, used = self._fog.apply(rgb, depth, fog_params)
        self.last_params = used
        if input.shape[1] == 4:
            foggy = torch.cat([foggy, input[:, 3:]], 1)
        return foggy

    def __repr__(self) -> str:
        return (f"PhysicalFog(beta={self.sampler!r}, mode={self._fog.mode!r}, "
                f"depth_type={self._fog.depth_type!r}, p={self.p}, p_batch={self.p_batch}, "
                f"same_on_batch={self.same_on_batch})")
