r"""LiDAR fog augmentor for OpenPCDet / mmdetection3d style data pipelines (numpy only).

:class:`LidarFogAugmentor` is a callable on a sample dict: it reads ``data["points"]`` (an
``(N, F)`` numpy array, or an mmdetection3d ``BasePoints`` object), draws a fog density per call
from a :mod:`fogsim.augment` distribution (MOR = ln 20 / beta), applies
:func:`fogsim.lidar.fog_points` in its physical mode with the configured sensor preset and
intensity convention, and returns the same dict with the fogged points. Per-point labels
(0 unchanged, 1 attenuated, 2 fog return, 3 lost) can be appended as an extra column and/or stored
under ``label_key``; the parameters used are stored under ``params_key`` for logging.

OpenPCDet: call it from a dataset's ``prepare_data`` (or wrap it as a ``DataAugmentor`` entry)
before the point feature encoder; if ``label_column=True`` add the column to
``POINT_FEATURE_ENCODING.src_feature_list``. mmdetection3d: put it in the pipeline after
``LoadPointsFromFile`` (``dict(type=...)`` registration is left to the user: ``TRANSFORMS.register_module()(LidarFogAugmentor)``).

mmdetection3d points: ``attribute_dims`` is respected -- with ``shift_height=True`` the
intensity is the first column after x, y, z that is not an attribute (column 4), and the height
column moves with the z of a fog return; per-point ``pts_semantic_mask`` / ``pts_instance_mask``
(``mask_keys``) are filtered with the points that are dropped.

Sensor frame: the fog is computed from ranges to the sensor, so the points must be in the
sensor's frame or ``sensor_origin_m`` must say where the sensor sits in theirs. KITTI (velodyne)
and nuScenes (``LIDAR_TOP``) clouds are in the sensor frame: leave it None. Waymo (as OpenPCDet
and mmdetection3d store it) and other vehicle-frame data are not: give the lidar's position in
the vehicle frame, e.g. Waymo's TOP lidar ``sensor_origin_m=(1.43, 0.0, 2.184)`` (its extrinsic
translation; ``read_waymo_v2(path, lasers='TOP').sensor_origin_m`` reads the segment's own).
Without it every fog return lands around the vehicle origin.

Seeding, per DataLoader worker by default: the augmentor owns a ``numpy.random.Generator``; in a
``torch.utils.data`` worker it is re-derived from ``(seed, worker id, worker seed)`` at the first
call in that worker, the worker seed being ``torch.utils.data.get_worker_info().seed`` (torch
draws it per epoch from the main process's generator, and a ``worker_init_fn`` does not change
it -- OpenPCDet's, which calls ``torch.manual_seed(666 + worker_id)`` in every epoch and on
every rank, does not make the fog repeat). So workers draw different fog, every epoch of
non-persistent workers draws anew (persistent workers continue their streams), ranks whose main
processes are seeded differently (OpenPCDet: ``666 + rank``) draw different fog, and a run is
reproducible when the main process seeds torch. In the main process ``seed`` is used as given. A
``numpy.random.Generator`` passed as ``seed`` is used everywhere as it is;
``worker_seeding=False`` restores one stream for all.

Every option is checked when the augmentor is built (by the validators ``fog_points`` uses), not
at the first sample inside a worker.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from fogsim.augment._checks import check_probability
from fogsim.augment.samplers import density_sampler
from fogsim.errors import FogsimInputError
from fogsim.lidar.config import get_lidar_config
from fogsim.lidar.intensity import resolve_scale
from fogsim.lidar.sensors import get_sensor
from fogsim.lidar.simulate import LABEL_NAMES, _sensor_to_world, _validate_origin, fog_points
from fogsim.physics.fog import Fog

__all__ = ["LidarFogAugmentor"]


class LidarFogAugmentor:
    """Physical LiDAR fog on a sample dict, the density sampled per call.

    Parameters
    ----------
    beta : sampler spec
        Fog-density distribution (:mod:`fogsim.augment`: ``UniformMOR(50, 600)`` samples MOR
        uniformly, ``LogUniformBeta``, ``DiscreteMOR``, a ``Curriculum``, a fixed beta in 1/m...).
    sensor : str or SensorPreset
        LiDAR preset (``hdl64``, ``hdl32``, ``vlp16``, ``vlp32c``, ``os1-64``, ``os1-128``,
        ``pandar64``).
    intensity_scale : str
        Convention of the intensity column: ``unit`` (KITTI), ``uint8`` (nuScenes, STF),
        ``uint16``, ``waymo_tanh``. Declare it; ``auto`` detects and warns.
    sensor_origin_m : (x, y, z), optional
        The lidar's position in the frame of the points, metres. None (default): the points are
        in the sensor frame (KITTI, nuScenes). Vehicle-frame clouds need it: Waymo's TOP lidar
        sits at about ``(1.43, 0.0, 2.184)`` (see the module docstring). The output stays in the
        input's frame.
    points_key : str
        Key of the point cloud in the dict.
    label_column : bool
        Append the per-point fog label (0..3) as a last column of the points.
    label_key : str or None
        Also store the labels of the output rows under this key (None: do not).
    params_key : str or None
        Store ``{"beta_per_m", "mor_m", "applied", "fog", "sensor", "counts"}`` under this key
        (None: do not); ``counts`` always has the four labels (``unchanged``, ``attenuated``,
        ``fog return``, ``lost``), zeros included. A sample left clear has ``beta_per_m`` 0,
        ``mor_m`` inf (the physical value) and ``fog`` None.
    p : float
        Probability of fog per call (otherwise the points pass unchanged, labels 0).
    seed : int >= 0, numpy.random.Generator or None
        Source of the density draws and of the range noise.
    range_noise : bool
        Pass the generator to :func:`fog_points` for SNR-based range noise (False: none).
    mor_range, beta_range : (low, high), optional
        Instead of ``beta``: MOR ~ U(low, high) metres, or beta ~ U(low, high) 1/m.
    mask_keys : sequence of str
        Per-point arrays filtered with the points (rows of dropped points removed), e.g.
        mmdetection3d's ``pts_semantic_mask`` / ``pts_instance_mask``.
    fog_return_mask_values : dict, optional
        ``{mask_key: value}`` written at the rows that became fog returns (e.g. an ignore index),
        None: fog returns keep the label of the point they replace.
    intensity_column : int, optional
        Column of the intensity (default: 3, or for mmdetection3d points the first column after
        x, y, z that ``attribute_dims`` does not name).
    worker_seeding : bool
        Re-derive the generator per DataLoader worker (see the module docstring).
    fog_key : str or None
        One sample, one fog: when ``data[fog_key]`` holds a fog (a :class:`~fogsim.physics.fog.Fog`
        or its ``stated()`` dict, e.g. drawn for the camera of the same sample), it is used
        instead of a new draw; the applied fog is written there (None: always draw, write nothing).
    **fog_kwargs
        Further :func:`fogsim.lidar.fog_points` options (``return_mode``, ``lost``,
        ``soft_gain``, ...); ``mode`` is ``'physical'`` (closed form, default) or
        ``'waveform'`` (received signal; its noise always comes from the augmentor's generator;
        ``return_mode='dual'`` gives beams two rows, and the point-wise masks follow them).
    """

    def __init__(self, beta: Any = None, *, mor_range: Any = None, beta_range: Any = None,
                 sensor: Any = "hdl64",
                 intensity_scale: str = "unit", sensor_origin_m: Any = None,
                 points_key: str = "points",
                 label_column: bool = False, label_key: str | None = "fog_labels",
                 params_key: str | None = "fog_params", p: float = 1.0,
                 seed: int | np.random.Generator | None = None, range_noise: bool = True,
                 fog_key: str | None = "fog",
                 mask_keys: Any = ("pts_semantic_mask", "pts_instance_mask"),
                 fog_return_mask_values: dict | None = None, intensity_column: int | None = None,
                 worker_seeding: bool = True, **fog_kwargs: Any) -> None:
        self.beta = density_sampler(beta, mor_range=mor_range, beta_range=beta_range)
        self.mask_keys = tuple(mask_keys or ())
        self.fog_return_mask_values = dict(fog_return_mask_values or {})
        if intensity_column is not None and (not isinstance(intensity_column, int) or intensity_column < 3):
            raise FogsimInputError(f"intensity_column={intensity_column!r}: expected an int >= 3")
        self.intensity_column = intensity_column
        self.worker_seeding = bool(worker_seeding)
        self.fog_key = fog_key
        self.sensor = get_sensor(sensor)
        resolve_scale(intensity_scale)  # fog_points' own check, here rather than in a worker
        self.intensity_scale = intensity_scale
        self.points_key = points_key
        self.label_column = bool(label_column)
        self.label_key = label_key
        self.params_key = params_key
        self.p = check_probability(p)  # the one check every transform shares
        self.mode = fog_kwargs.pop("mode", "physical")
        if self.mode not in ("physical", "waveform"):
            raise FogsimInputError(f"mode={self.mode!r}: LidarFogAugmentor uses the physical "
                                   "(closed-form) or the waveform (received-signal) mode; call "
                                   "fogsim.lidar.fog_points(mode='reference') directly for the reference")
        for bad in ("rng", "sensor", "intensity_scale", "fog"):
            if bad in fog_kwargs:
                raise FogsimInputError(f"{bad}: set it through the LidarFogAugmentor arguments")
        import inspect

        known = set(inspect.signature(fog_points).parameters) - {"points", "mode", "rng", "sensor",
                                                                  "intensity_scale", "fog"}
        unknown = sorted(set(fog_kwargs) - known)
        if unknown:  # refused here, not at the first call inside a DataLoader worker
            raise FogsimInputError(f"{unknown[0]}={fog_kwargs[unknown[0]]!r}: not an argument of "
                                   "LidarFogAugmentor or fogsim.lidar.fog_points (its keywords: "
                                   f"{', '.join(sorted(known))})")
        if sensor_origin_m is not None:
            fog_kwargs["sensor_origin_m"] = sensor_origin_m
        self._check_fog_kwargs(fog_kwargs)
        self.fog_kwargs = fog_kwargs
        self.range_noise = bool(range_noise)
        self.reseed(seed)

    def _check_fog_kwargs(self, kw: dict[str, Any]) -> None:
        """The checks :func:`fog_points` makes of its options, made once when the augmentor is
        built (one-line errors naming the option)."""
        _validate_origin(kw.get("sensor_origin_m"))
        if kw.get("sensor_to_world") is not None:
            _sensor_to_world(kw["sensor_to_world"])
        cfg = get_lidar_config(kw.get("config"))
        overrides = {k: v for k, v in kw.items()
                     if k not in ("config", "sensor_origin_m", "sensor_to_world") and v is not None
                     and getattr(cfg, k) != v}
        if cfg.mode != self.mode:
            overrides["mode"] = self.mode
        cfg.with_(**overrides)  # validates every option, as fog_points does

    def reseed(self, seed: int | np.random.Generator | None) -> None:
        """Replace the seed (an int >= 0, None) or the generator itself (a
        ``numpy.random.Generator``, then used in every process as it is)."""
        if isinstance(seed, bool) or not (seed is None or isinstance(seed, (int, np.integer, np.random.Generator))):
            raise FogsimInputError(f"seed={seed!r}: expected an int >= 0, a numpy.random.Generator "
                                   "or None")
        if isinstance(seed, (int, np.integer)) and seed < 0:
            raise FogsimInputError(f"seed={seed!r}: expected an int >= 0 (numpy seeds are "
                                   "non-negative), a numpy.random.Generator or None")
        self._seed = seed
        self._rng = seed if isinstance(seed, np.random.Generator) else None
        self._rng_key: Any = "fixed" if isinstance(seed, np.random.Generator) else None

    @staticmethod
    def _stream() -> Any:
        """("worker", id, worker seed) inside a torch DataLoader worker, else "main".

        The worker seed is ``get_worker_info().seed``: drawn by the DataLoader from the main
        process's generator for each epoch (each new iterator), and not changed by a
        ``worker_init_fn`` -- ``torch.initial_seed()`` is, by OpenPCDet's (``torch.manual_seed(666
        + worker_id)`` in every epoch and on every rank)."""
        tud = sys.modules.get("torch.utils.data")
        info = tud.get_worker_info() if tud is not None else None
        if info is None:
            return "main"
        return ("worker", int(info.id), int(info.seed))

    @property
    def rng(self) -> np.random.Generator:
        """The generator of this process (re-derived once per DataLoader worker)."""
        if self._rng_key == "fixed":
            return self._rng
        key = self._stream() if self.worker_seeding else "main"
        if self._rng is None or key != self._rng_key:
            if key == "main":
                self._rng = np.random.default_rng(self._seed)
            else:
                _, wid, tseed = key
                base = [] if self._seed is None else [int(self._seed)]
                self._rng = np.random.default_rng(np.random.SeedSequence(
                    [*base, wid, tseed & 0xFFFFFFFFFFFFFFFF]))
            self._rng_key = key
        return self._rng

    @rng.setter
    def rng(self, value: np.random.Generator) -> None:
        self.reseed(value)

    def sample_parameters(self) -> dict[str, Any]:
        """Draw the parameters of one call: the fog medium (as its ``stated()`` dict), its beta
        (1/m) and MOR (m), and whether fog is applied."""
        fog = self.beta.sample_fog(self.rng)
        applied = self.p >= 1.0 or bool(self.rng.random() < self.p)
        if not applied or fog.sigma_t_per_m <= 0:
            return {"beta_per_m": 0.0, "mor_m": math.inf, "applied": False, "fog": None}
        return {"beta_per_m": fog.sigma_t_per_m, "mor_m": fog.mor_m, "applied": True,
                "fog": fog.stated()}

    def parameters_for(self, fog: Any) -> dict[str, Any]:
        """The parameters of a given fog (a :class:`~fogsim.physics.fog.Fog` or its ``stated()``
        dict), e.g. the one the camera of the same sample was fogged with."""
        from fogsim.physics.medium import FogMedium, medium_from_dict

        med = medium_from_dict(fog) if isinstance(fog, dict) else fog
        if not isinstance(med, FogMedium):
            raise FogsimInputError(f"{self.fog_key or 'fog'}={fog!r}: expected a fogsim.Fog or its "
                                   "stated() dict (e.g. the camera's fog of the same sample)")
        if not isinstance(med, Fog):
            raise FogsimInputError(f"fog={fog!r}: the LiDAR model takes a homogeneous fogsim.Fog "
                                   "(heterogeneous media along beams: planned)")
        if med.sigma_t_per_m <= 0:
            return {"beta_per_m": 0.0, "mor_m": math.inf, "applied": False, "fog": None}
        return {"beta_per_m": med.sigma_t_per_m, "mor_m": med.mor_m, "applied": True,
                "fog": med.stated()}

    def __call__(self, data: dict | None = None, *, data_dict: dict | None = None) -> dict:
        """Fog ``data[points_key]`` in place of the dict entry; returns the same dict.

        ``data_dict=`` is OpenPCDet's keyword (``DataAugmentor.forward`` calls
        ``aug(data_dict=...)``)."""
        if data_dict is not None:
            if data is not None:
                raise FogsimInputError("data and data_dict: give the sample once")
            data = data_dict
        if not isinstance(data, dict):
            raise FogsimInputError(f"data: expected a dict with {self.points_key!r}, got "
                                   f"{type(data).__name__}")
        if self.points_key not in data:
            raise FogsimInputError(f"{self.points_key}: missing from the sample dict "
                                   f"(keys: {', '.join(map(str, data))})")
        raw = data[self.points_key]
        if raw is None:
            raise FogsimInputError(f"{self.points_key}: None; expected an (N, F) array with F >= 4 "
                                   "(x, y, z, intensity, ...)")
        wrapper = raw if hasattr(raw, "tensor") and hasattr(raw, "new_point") else None
        torch_mod = sys.modules.get("torch")
        as_tensor = wrapper is None and torch_mod is not None and isinstance(raw, torch_mod.Tensor)
        if wrapper is not None:
            pts = raw.tensor.detach().cpu().numpy()
        elif as_tensor:  # a plain torch tensor: fogged on the host, returned as a tensor like it
            pts = raw.detach().cpu().numpy()
        else:
            pts = np.asarray(raw)
        shared = data.get(self.fog_key) if self.fog_key else None
        # one sample, one fog: a fog already drawn for this sample (e.g. by the camera) is reused
        params = self.parameters_for(shared) if shared is not None else self.sample_parameters()
        out = self.apply(data, pts, params, wrapper)
        if as_tensor:
            fogged = np.ascontiguousarray(out[self.points_key])
            out[self.points_key] = torch_mod.from_numpy(fogged).to(device=raw.device, dtype=raw.dtype)
        if self.fog_key and params["fog"] is not None:
            out[self.fog_key] = params["fog"]
        return out

    transform = __call__  # mmcv ``BaseTransform`` style: ``transform(results) -> results``

    def _intensity_column(self, points: np.ndarray, wrapper: Any) -> int:
        if self.intensity_column is not None:
            col = self.intensity_column
        else:
            dims = getattr(wrapper, "attribute_dims", None) or {}
            named: set[int] = set()
            for v in dims.values():
                named.update(int(c) for c in (v if isinstance(v, (list, tuple)) else [v]))
            free = [c for c in range(3, points.shape[1]) if c not in named]
            col = free[0] if free else 3
        if points.ndim != 2 or col >= points.shape[1]:
            raise FogsimInputError(f"{self.points_key}: expected an (N, F) array with an intensity "
                                   f"column {col}, got shape {points.shape}")
        return col

    def apply(self, data: dict, points: np.ndarray, params: dict[str, Any],
              wrapper: Any = None) -> dict:
        """Apply given parameters (``sample_parameters()`` output) to ``points``; fills ``data``."""
        if points.ndim != 2 or points.shape[1] < 4:
            raise FogsimInputError(f"{self.points_key}: expected an (N, F) array with F >= 4, "
                                   f"got shape {points.shape}")
        n = points.shape[0]
        if params["applied"]:
            from fogsim.physics.medium import medium_from_dict

            fog = medium_from_dict(params["fog"]) if params.get("fog") else Fog.from_beta(params["beta_per_m"])
            icol = self._intensity_column(points, wrapper)
            perm = [0, 1, 2, icol] + [c for c in range(3, points.shape[1]) if c != icol]
            work = points if icol == 3 else points[:, perm]
            noise = self.range_noise or self.mode == "waveform"
            res = fog_points(work, fog, sensor=self.sensor, mode=self.mode,
                             intensity_scale=self.intensity_scale,
                             rng=self.rng if noise else None, **self.fog_kwargs)
            out, labels, kept = res.points, res.labels_out, res.rows_source
            if icol != 3:
                out = out[:, np.argsort(perm)]
            dims = getattr(wrapper, "attribute_dims", None) or {}
            if isinstance(dims.get("height"), (int, np.integer)):  # height above the floor moves with z
                hc = int(dims["height"])
                out[:, hc] += out[:, 2] - points[kept, 2].astype(out.dtype)
            counts = res.counts()
        else:
            out, labels, kept = points.copy(), np.zeros(n, np.uint8), np.arange(n)
            counts = {name: 0 for name in LABEL_NAMES.values()}  # the same four keys as fogged
            counts["unchanged"] = int(n)
        for key in self.mask_keys:
            m = data.get(key)
            if m is None or not hasattr(m, "__len__") or len(m) != n:
                continue
            m = np.asarray(m)[kept]
            if key in self.fog_return_mask_values:
                m = m.copy()
                m[labels == 2] = self.fog_return_mask_values[key]
            data[key] = m
        if self.label_column:
            out = np.concatenate([out, labels[:, None].astype(out.dtype)], axis=1)
        if wrapper is None:
            data[self.points_key] = out
        elif out.shape[1] == wrapper.tensor.shape[1]:
            data[self.points_key] = wrapper.new_point(out)
        else:  # mmdet3d BasePoints with one more column: rebuild with the new points_dim
            data[self.points_key] = type(wrapper)(wrapper.tensor.new_tensor(out),
                                                  points_dim=out.shape[1],
                                                  attribute_dims=getattr(wrapper, "attribute_dims", None))
        if self.label_key is not None:
            data[self.label_key] = labels
        if self.params_key is not None:
            data[self.params_key] = {**params, "sensor": self.sensor.name, "counts": counts}
        return data

    def __repr__(self) -> str:
        return (f"LidarFogAugmentor(beta={self.beta!r}, sensor={self.sensor.name!r}, "
                f"intensity_scale={self.intensity_scale!r}, p={self.p})")
