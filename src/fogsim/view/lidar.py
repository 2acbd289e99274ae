"""The LiDAR view: a scan before and after :func:`fogsim.lidar.fog_points`, for the canvas.

Sources: the embedded scan (``fogsim demo``'s synthetic HDL-64-like scan of the street,
:func:`fogsim.demo.lidar_demo.synthetic_scan`, re-cast for the chosen sensor preset) or a point
cloud under the served root, read with :func:`fogsim.io.pointcloud.read_points` (PandaSet pickles
are refused: a request never unpickles a file). The fog call is ``fogsim lidar``'s
(:func:`fogsim.lidar.fog_points` with the sensor preset, mode and seed), so
:meth:`LidarViewer.command` gives the command line of a file source.
"""

from __future__ import annotations

import base64
import shlex
import threading
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np

from fogsim.view.frame import IMAGE_SUFFIXES, EmbeddedScene
from fogsim.view.params import BadParameter, choice, integer, number, number_text
from fogsim.view.paths import FileIndex, resolve_under

#: Point-cloud files the view lists (the formats read_points detects from the name).
CLOUD_SUFFIXES = (".bin", ".pcd", ".ply", ".las", ".laz", ".npy", ".feather", ".parquet")
MODES = ("physical", "waveform", "reference")
#: Most points sent to the browser per cloud (a regular subsample beyond).
MAX_POINTS = 200_000


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


class LidarViewer:
    """Scans (embedded or under the root) fogged as ``fogsim lidar`` fogs them."""

    def __init__(self, root: Path | None, embedded: EmbeddedScene, index: FileIndex | None) -> None:
        self.root, self.embedded, self.index = root, embedded, index
        self._lock = threading.RLock()
        self._clouds: OrderedDict[tuple, tuple] = OrderedDict()

    def sources(self) -> list[dict]:
        out = [{"id": "embedded", "label": "embedded street scan (fogsim demo)",
                "camera": "embedded"}]
        if self.index is not None:
            files = self.index.all()
            images = {}
            for f in files:
                if f.lower().endswith(IMAGE_SUFFIXES):
                    images.setdefault(Path(f).stem, f)
            for f in files:
                if f.lower().endswith(CLOUD_SUFFIXES) and not f.lower().endswith(".pkl.gz"):
                    if f.lower().endswith(".npy") and ("depth" in f or "distance" in f):
                        continue  # depth maps, not clouds
                    out.append({"id": f, "label": f, "camera": images.get(Path(f).stem.split(".")[0])})
                if len(out) > 500:
                    break
        return out

    def _cloud(self, source: str, sensor: str):
        """(points, columns info, intensity scale, name) of a source."""
        if source == "embedded":
            pts, _labels = self.embedded.scan(sensor)
            return pts, "unit", "embedded"
        if self.root is None:
            raise BadParameter("source: no folder is served (start fogsim view with a PATH)")
        path = resolve_under(self.root, source, "source")
        if path.name.lower().endswith(".pkl.gz"):
            raise BadParameter("source: PandaSet pickles are not read by the viewer")
        key = (str(path), path.stat().st_mtime_ns)
        with self._lock:
            if key not in self._clouds:
                from fogsim.io.pointcloud import read_points

                cloud = read_points(path)
                self._clouds[key] = (cloud.points, cloud.intensity_scale)
                while len(self._clouds) > 4:
                    self._clouds.popitem(last=False)
            pts, scale = self._clouds[key]
        return pts, scale, str(path)

    def query(self, q) -> dict:
        from fogsim.lidar import SENSOR_PRESETS

        return {
            "source": q.get("source") or "embedded",
            "mor": number(q, "mor", lo=0.0, hi=1e6, lo_open=True, default=50.0),
            "sensor": choice(q, "sensor", tuple(sorted(SENSOR_PRESETS)), "hdl64"),
            "mode": choice(q, "mode", MODES, "physical"),
            "seed": integer(q, "seed", lo=0, hi=2**31 - 1, default=0),
        }

    def scan(self, q) -> dict:
        """Before/after points (base64 float32 xyz, uint8 labels) and the label counts."""
        from fogsim.lidar import LIDAR_WAVEFORM, fog_points
        from fogsim.physics.fog import Fog

        p = self.query(q)
        pts, scale, name = self._cloud(p["source"], p["sensor"])
        t0 = time.perf_counter()
        with self._lock:
            res = fog_points(pts, Fog.from_mor(p["mor"]), sensor=p["sensor"],
                             config=LIDAR_WAVEFORM if p["mode"] == "waveform" else None,
                             mode=p["mode"], intensity_scale=scale if scale != "auto" else "unit",
                             rng=np.random.default_rng(p["seed"]), lost="drop",
                             return_mode="strongest")  # fogsim lidar's defaults
        secs = time.perf_counter() - t0
        before = np.asarray(pts[:, :3], dtype=np.float32)
        after = np.asarray(res.points[:, :3], dtype=np.float32)
        lb, la = res.labels.astype(np.uint8), res.labels_out.astype(np.uint8)
        sb = slice(None, None, max(1, -(-before.shape[0] // MAX_POINTS)))
        sa = slice(None, None, max(1, -(-after.shape[0] // MAX_POINTS)))
        from fogsim.lidar import LABEL_NAMES

        return {"source": p["source"], "name": name, "mor_m": p["mor"], "sensor": p["sensor"],
                "mode": p["mode"], "seconds": round(secs, 4),
                "counts": res.counts(), "label_names": {str(k): v for k, v in LABEL_NAMES.items()},
                "n_before": int(before.shape[0]), "n_after": int(after.shape[0]),
                "before_xyz": _b64(before[sb]), "before_labels": _b64(lb[sb]),
                "after_xyz": _b64(after[sa]), "after_labels": _b64(la[sa]),
                "command": self.command(p, name)}

    def command(self, p: dict, name: str) -> str | None:
        if p["source"] == "embedded":
            return None
        argv = ["lidar", name, "--mor", number_text(p["mor"]), "--sensor", p["sensor"],
                "--mode", p["mode"]] + (["--seed", str(p["seed"])] if p["seed"] else [])
        return "fogsim " + shlex.join(argv + ["-o", "foggy" + "".join(Path(name).suffixes[-1:]),
                                              "--labels", "labels.npy"])
