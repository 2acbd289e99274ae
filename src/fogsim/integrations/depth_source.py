r"""Depth for images without metric depth: a callable, or a *local* metric monocular depth model.

Fog needs the metric distance of every pixel (:math:`t = e^{-\beta D}`); most augmentation data
sets have none. :class:`DepthSource` turns an image into metric z-depth in metres, from

* a callable ``depth_fn(image) -> (H, W) depth in metres`` (your own model, a cache lookup...);
* a local checkpoint directory of a metric monocular depth model loaded with ``transformers``
  (e.g. Depth Anything V2 *metric*: ``AutoModelForDepthEstimation``), with
  ``local_files_only=True``: it never downloads at run time, and refuses hub ids and URLs.
  Fetch the weights once beforehand (``huggingface-cli download <id> --local-dir DIR``) and pass
  ``DIR``. Relative (disparity) models are refused: their output is not metres.

The fog transforms take it as ``depth_source=`` and use it when a sample brings no depth::

    from fogsim.integrations.depth_source import DepthSource
    src = DepthSource.from_pretrained("/models/depth-anything-v2-metric-outdoor-small")
    aug = A.Compose([PhysicalFog(mor_range=(150, 600), intrinsics=K, depth_source=src)])
    out = aug(image=rgb)            # no depth= needed

The estimate is a model's guess: fog from it is plausible, not the fog of the true scene.
Needs the optional extra ``depth`` (``pip install 'fogsim[depth]'``: transformers) for
checkpoints; a callable needs nothing.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.errors import FogsimDependencyError, FogsimInputError

__all__ = ["DepthSource", "as_depth_source"]

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def _local_dir(path: Any) -> Path:
    s = os.fspath(path)
    if "://" in s:
        raise FogsimInputError(f"depth model {s!r}: a URL; fogsim never downloads at run time: "
                               "download the checkpoint once and pass its local directory")
    p = Path(s).expanduser()
    if not p.is_dir():
        raise FogsimInputError(f"depth model {s!r}: not a local directory (hub ids are not "
                               "fetched at run time: download it once, e.g. huggingface-cli "
                               "download <id> --local-dir DIR, and pass DIR)")
    if not (p / "config.json").is_file():
        raise FogsimInputError(f"depth model {s!r}: no config.json; expected a transformers "
                               "checkpoint directory (save_pretrained output)")
    return p


class DepthSource:
    """Image -> metric z-depth in metres.

    Call it on one image ``(H, W, 3)`` (uint8, or float sRGB in [0, 1]) to get ``(H, W)``
    float32 metres, or on a torch batch ``(B, 3, H, W)`` to get ``(B, 1, H, W)`` on the batch's
    device.

    Parameters
    ----------
    fn : callable
        ``fn(image) -> depth``: ``image`` is one ``(H, W, 3)`` numpy array in the image's own
        dtype (uint8 0-255, or float sRGB in [0, 1]), whether the source is called on one image
        or on a torch batch (then once per image); its output is checked: finite or ``inf``,
        >= 0, the image's size.
    name : str
        Shown in errors and records.
    batched : bool
        ``fn`` takes a torch batch instead: ``(B, 3, H, W)`` float sRGB in [0, 1] on the
        images' device -> ``(B, 1, H, W)`` metres (a monocular depth network), checked as
        above (on a torch batch, plain or batched, with one host read); one image is then
        handed over as a batch of one. The kornia transform takes a plain callable this
        way (its documented contract).
    """

    def __init__(self, fn: Callable[[Any], Any], *, name: str = "callable",
                 checkpoint: str | None = None, batched: bool = False) -> None:
        if not callable(fn):
            raise FogsimInputError(f"depth_source={fn!r}: expected a callable image -> depth in metres")
        if not isinstance(batched, (bool, np.bool_)):
            raise FogsimInputError(f"batched={batched!r}: expected True or False")
        self.fn = fn
        self.name = name
        #: the local checkpoint directory, when loaded with :meth:`from_pretrained`
        self.checkpoint = checkpoint
        self._batched = bool(batched)

    # -- loading --------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(cls, local_dir: str | os.PathLike, *, device: str = "cpu",
                        input_size: int | None = None, dtype: Any = None) -> DepthSource:
        """A metric depth model from a local ``transformers`` checkpoint directory.

        Loaded with ``AutoModelForDepthEstimation.from_pretrained(local_dir,
        local_files_only=True)`` (no network). ``input_size``: the shorter side the image is
        resized to, a multiple of the model's patch size (default: the checkpoint's
        ``preprocessor_config.json`` size, else 518).
        """
        p = _local_dir(local_dir)
        cfg = json.loads((p / "config.json").read_text())
        kind = cfg.get("depth_estimation_type")
        if kind is not None and kind != "metric":
            raise FogsimInputError(f"depth model {os.fspath(local_dir)!r}: depth_estimation_type="
                                   f"{kind!r} predicts relative depth, not metres; use a metric "
                                   "checkpoint (e.g. Depth Anything V2 metric indoor/outdoor)")
        try:
            import torch
            from transformers import AutoModelForDepthEstimation
        except ImportError as exc:
            raise FogsimDependencyError("a depth model checkpoint needs transformers and torch: "
                                        "pip install 'fogsim[depth]'") from exc
        model = AutoModelForDepthEstimation.from_pretrained(str(p), local_files_only=True)
        model = model.to(device=device, dtype=dtype or torch.float32).eval()
        patch = int(cfg.get("patch_size") or cfg.get("backbone_config", {}).get("patch_size") or 14)
        if input_size is None:
            input_size = 518
            pre = p / "preprocessor_config.json"
            if pre.is_file():
                size = json.loads(pre.read_text()).get("size", {})
                if isinstance(size, dict):
                    input_size = int(size.get("height") or size.get("shortest_edge") or input_size)
                elif isinstance(size, int):
                    input_size = size
        side = max(patch, round(input_size / patch) * patch)

        def run(batch: Any) -> Any:  # (B, 3, H, W) float in [0, 1] on the model's device
            import torch.nn.functional as tnf

            h, w = batch.shape[2:]
            scale = side / min(h, w)
            hh = max(patch, round(h * scale / patch) * patch)
            ww = max(patch, round(w * scale / patch) * patch)
            x = tnf.interpolate(batch, size=(hh, ww), mode="bicubic", align_corners=False)
            mean = torch.tensor(_IMAGENET_MEAN, device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
            std = torch.tensor(_IMAGENET_STD, device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
            with torch.no_grad():
                pred = model(pixel_values=((x - mean) / std).to(next(model.parameters()).dtype))
            d = pred.predicted_depth
            d = d.unsqueeze(1) if d.ndim == 3 else d
            return tnf.interpolate(d.float(), size=(h, w), mode="bilinear", align_corners=False)

        src = cls(run, name=f"checkpoint {p}", checkpoint=str(p), batched=True)
        src.model = model
        # what a pickled copy (a DataLoader worker) loads again: the same model, size and dtype
        src._load = {"device": str(device), "input_size": int(side), "dtype": dtype}
        return src

    # -- calling --------------------------------------------------------------------------------
    def __call__(self, image: Any) -> Any:
        try:
            import torch
        except ImportError:  # pragma: no cover - depends on the environment
            torch = None
        if torch is not None and isinstance(image, torch.Tensor):
            return self._call_batch(image)
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3:
            raise FogsimInputError(f"image: expected (H, W, 3) RGB, got shape {img.shape}")
        if self._batched:
            import torch

            x = torch.from_numpy(_unit(img)).permute(2, 0, 1)[None]
            model = getattr(self, "model", None)
            dev = next(model.parameters()).device if model is not None else "cpu"
            out = self.fn(x.to(dev))
            if not isinstance(out, torch.Tensor) or out.ndim != 4 or out.shape[:2] != (1, 1):
                raise FogsimInputError(f"{self.name}: a batched depth source returned "
                                       f"{_described(out)} for a batch (1, 3, H, W); expected "
                                       "(1, 1, H, W) metres")
            d = out[0, 0].detach().cpu().numpy()
        else:
            d = np.asarray(self.fn(image))
        return self._checked(np.asarray(d, dtype=np.float32).squeeze(), img.shape[:2])

    def _call_batch(self, images: Any) -> Any:
        import torch

        if images.ndim != 4 or images.shape[1] != 3:
            raise FogsimInputError(f"images: expected (B, 3, H, W), got {tuple(images.shape)}")
        x = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
        if self._batched:
            model = getattr(self, "model", None)
            dev = next(model.parameters()).device if model is not None else images.device
            d = self.fn(x.to(dev))
            if not isinstance(d, torch.Tensor):
                raise FogsimInputError(f"{self.name}: a batched depth source returned "
                                       f"{_described(d)}; expected a tensor (B, 1, H, W) of metres "
                                       "(a callable on one (H, W, 3) image: DepthSource(fn))")
            d = d.to(images.device)
        else:
            # the callable sees each image as the numpy path hands it over: (H, W, 3) in the
            # image's own dtype (uint8 0-255, or float sRGB in [0, 1])
            own = images.float() if images.dtype == torch.bfloat16 else images  # numpy has none
            outs = [np.asarray(self.fn(own[i].permute(1, 2, 0).detach().cpu().numpy()),
                               dtype=np.float32) for i in range(images.shape[0])]
            hw = tuple(images.shape[2:])
            for o in outs:
                if o.shape not in (hw, (*hw, 1), (1, *hw)):
                    raise FogsimInputError(
                        f"{self.name}: returned depth of shape {o.shape} for one image "
                        f"{(*hw, 3)}; a plain callable takes one (H, W, 3) image and returns "
                        "(H, W) metres (for a callable on torch batches use "
                        "DepthSource(fn, batched=True))")
            d = torch.stack([torch.from_numpy(o.reshape(hw)) for o in outs])[:, None].to(images.device)
        if tuple(d.shape) != (images.shape[0], 1, *images.shape[2:]):
            raise FogsimInputError(f"{self.name}: depth of shape {tuple(d.shape)} for images "
                                   f"{tuple(images.shape)}")
        # the check of _checked on the whole batch, one host read: a model's NaN must not be
        # filled from its neighbours as if it were a sensor hole (a non-float dtype is refused
        # by the fog's own dtype check)
        dd = d.detach()
        if dd.is_floating_point() and bool((torch.isnan(dd) | (dd < 0)).any()):
            raise FogsimInputError(f"{self.name}: depth with NaN or negative values")
        return d

    def _checked(self, d: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        if d.shape != tuple(shape):
            raise FogsimInputError(f"{self.name}: depth of shape {d.shape} for an image {tuple(shape)}")
        if np.isnan(d).any() or (d < 0).any():
            raise FogsimInputError(f"{self.name}: depth with NaN or negative values")
        return d

    def __repr__(self) -> str:
        return f"DepthSource({self.name})"

    def __reduce__(self):  # a checkpoint source pickles as its directory and load settings
        if self.checkpoint is not None:
            load = getattr(self, "_load", {})
            return (_load_checkpoint, (self.checkpoint, load.get("device", "cpu"),
                                       load.get("input_size"), load.get("dtype")))
        return (DepthSource, (self.fn,), {"name": self.name, "_batched": self._batched})


def _load_checkpoint(checkpoint: str, device: str, input_size: int | None, dtype: Any) -> DepthSource:
    """:meth:`DepthSource.from_pretrained` with keyword settings (what unpickling calls): a
    worker's copy estimates the same depth as the original."""
    return DepthSource.from_pretrained(checkpoint, device=device, input_size=input_size, dtype=dtype)


def _described(x: Any) -> str:
    shape = getattr(x, "shape", None)
    return f"{type(x).__name__} of shape {tuple(shape)}" if shape is not None else type(x).__name__


def _unit(img: np.ndarray) -> np.ndarray:
    if img.dtype == np.uint8:
        return img.astype(np.float32) / 255.0
    return np.clip(img.astype(np.float32), 0.0, 1.0)


def as_depth_source(spec: Any, depth_type: str = "z", *, batched: bool = False) -> DepthSource | None:
    """None, a :class:`DepthSource`, a callable (one image -> depth; ``batched=True``: a torch
    batch -> depth, :class:`DepthSource`'s ``batched``), or a local checkpoint directory; a
    transform's ``depth_type`` must be ``"z"`` when it has one (monocular depth is planar
    z-depth)."""
    if spec is not None and depth_type != "z":
        raise FogsimInputError("depth_source: monocular depth is planar z-depth; use "
                               "depth_type='z' with the camera's intrinsics")
    if spec is None or isinstance(spec, DepthSource):
        return spec
    if isinstance(spec, (str, os.PathLike)):
        return DepthSource.from_pretrained(spec)
    if callable(spec):
        return DepthSource(spec, batched=batched)
    raise FogsimInputError(f"depth_source={spec!r}: expected a callable image -> metres or a local "
                           "checkpoint directory")
