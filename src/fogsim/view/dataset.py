"""The dataset browser: runs of ``fogsim cityscapes`` / ``folders`` / ``render`` under the root.

A run is a folder with a ``manifest.jsonl`` (:class:`fogsim.datasets.manifest.Manifest`, the last
record of a frame wins). Each frame's outputs are sorted into foggy images (with their density
label: ``mor_150``, ``beta_0.01``, ``mor_80_banks_seed3`` ...), transmittances and clear images.
The clear image of a frame is an output of ``fogsim render`` runs; for ``cityscapes`` and
``folders`` runs it is the input whose content digest the record holds
(:func:`fogsim.datasets.fingerprint.file_digest`), looked up by name under the root.
Also found: the pairwise density-ranking pages of :func:`fogsim.estimate.ranking.write_ranking_page`.
"""

from __future__ import annotations

import re
import threading
import warnings
from pathlib import Path

from fogsim.view.frame import IMAGE_SUFFIXES
from fogsim.view.params import BadParameter
from fogsim.view.paths import FileIndex, relative_to_root, resolve_under

MANIFEST = "manifest.jsonl"
_FOGGY_RE = re.compile(r"_foggy(?:DBF)?(?:_camera_[^_/]+)?_(.+)\.(?:png|jpe?g)$")
_LABEL_RE = re.compile(r"^(?:mor|beta|visibility|preset)_[^/]+$")


def classify_output(rel: str) -> dict:
    """``{"path", "kind": foggy|transmittance|clear|other, "density"}`` of a run's output."""
    name = Path(rel).name
    parts = Path(rel).parts
    low = rel.lower()
    out = {"path": rel, "kind": "other", "density": None}
    if not low.endswith(IMAGE_SUFFIXES):
        return out
    m = _FOGGY_RE.search(name)
    if "transmittance" in low:
        out["kind"] = "transmittance"
        m2 = re.search(r"_transmittance(?:DBF)?_(.+)\.png$", name)
        out["density"] = m2.group(1) if m2 else (parts[0][len("transmittance_"):]
                                                 if parts[0].startswith("transmittance_") else None)
    elif m:
        out["kind"], out["density"] = "foggy", m.group(1)
    elif len(parts) > 1 and _LABEL_RE.match(parts[0]):  # fogsim folders: OUT/<label>/<rel>.png
        out["kind"], out["density"] = "foggy", parts[0]
    elif parts[0] == "leftImg8bit" and name.endswith("_leftImg8bit.png"):
        out["kind"] = "clear"
    return out


class DatasetBrowser:
    """Runs (folders with a manifest.jsonl) and ranking pages under a root."""

    def __init__(self, root: Path | None, index: FileIndex | None) -> None:
        self.root, self.index = root, index
        self._lock = threading.Lock()
        self._clear: dict[tuple, str | None] = {}

    def runs(self, refresh: bool = True) -> list[dict]:
        if self.index is None:
            return []
        if refresh:
            self.index.refresh()
        out = []
        for rel in self.index.all():
            if Path(rel).name == MANIFEST:
                run = Path(rel).parent.as_posix()
                recs = self._records(run)
                dens = sorted({o["density"] for r in recs.values() for o in r["outputs"]
                               if o["kind"] == "foggy" and o["density"]})
                failed = sum(r["status"] != "ok" for r in recs.values())
                out.append({"run": run, "frames": len(recs), "failed": failed,
                            "densities": dens})
        return out

    def _records(self, run: str) -> dict[str, dict]:
        from fogsim.datasets.manifest import Manifest

        base = resolve_under(self.root, run, "run", kind="dir") if run not in ("", ".") else self.root
        mpath = resolve_under(self.root, (Path(run) / MANIFEST).as_posix(), "run")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a truncated last line: that frame is shown as absent
            recs = Manifest(mpath).load()
        out = {}
        for frame, rec in recs.items():
            outputs = [classify_output(o) for o in (rec.get("outputs") or []) if isinstance(o, str)]
            runrel = relative_to_root(self.root, base)
            for o in outputs:
                o["path"] = o["path"] if runrel == "." else f"{runrel}/{o['path']}"
            out[frame] = {"frame": frame, "status": rec.get("status", "unknown"),
                          "error": rec.get("error"), "params": rec.get("params"),
                          "timings_s": rec.get("timings_s"), "airlight": rec.get("airlight"),
                          "fogsim_version": rec.get("fogsim_version"), "outputs": outputs,
                          "_inputs": rec.get("inputs") or {}}
        return out

    def run(self, run: str, *, status: str | None = None, density: str | None = None) -> dict:
        """The frames of a run, filtered by status (``ok``/``failed``) and density label."""
        if self.root is None:
            raise BadParameter("run: no folder is served")
        recs = self._records(run)
        frames = []
        for frame, r in sorted(recs.items()):
            if status and r["status"] != status:
                continue
            if density and not any(o["density"] == density for o in r["outputs"]):
                continue
            clear = next((o["path"] for o in r["outputs"] if o["kind"] == "clear"), None)
            if clear is None:
                clear = self._find_clear(run, frame, r["_inputs"])
            frames.append({k: v for k, v in r.items() if not k.startswith("_")} | {"clear": clear})
        return {"run": run, "frames": frames, "total": len(recs)}

    def _find_clear(self, run: str, frame: str, inputs: dict) -> str | None:
        """The input image of a frame under the root, by name and content digest."""
        from fogsim.datasets.fingerprint import file_digest

        rec = next((inputs[r] for r in ("image", "left") if isinstance(inputs.get(r), dict)), None)
        digest = rec.get("digest") if rec else None
        key = (run, frame, digest)
        with self._lock:
            if key in self._clear:
                return self._clear[key]
        stem = Path(frame).name
        found = None
        prefix = "" if run in ("", ".") else run.rstrip("/") + "/"
        for rel in self.index.all():
            if prefix and rel.startswith(prefix):
                continue  # the run's own outputs
            name = Path(rel).name
            if not name.lower().endswith(IMAGE_SUFFIXES):
                continue
            if Path(name).stem not in (stem, f"{stem}_leftImg8bit") or not rel.endswith(
                    tuple(f"{frame}{s}" for s in IMAGE_SUFFIXES) + (f"{stem}_leftImg8bit.png",)):
                continue
            if digest is None or file_digest(self.root / rel) == digest:
                found = rel
                break
        with self._lock:
            self._clear[key] = found
        return found

    def ranking_pages(self) -> list[str]:
        """``index.html`` files written by :func:`fogsim.estimate.ranking.write_ranking_page`."""
        if self.index is None:
            return []
        from fogsim.estimate.ranking import FORMAT

        out = []
        for rel in self.index.all():
            if Path(rel).name == "index.html":
                try:
                    head = (self.root / rel).read_text(encoding="utf-8", errors="replace")[:200_000]
                except OSError:
                    continue
                if FORMAT in head:
                    out.append(rel)
        return out
