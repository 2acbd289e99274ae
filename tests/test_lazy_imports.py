"""Subpackages load lazily (lazy_loader, SPEC 1): importing them pulls in no numba kernels, SciPy,
OpenCV, Matplotlib or optional extras until a name is used; ``__all__`` and ``dir()`` still list
every public name, and each resolves."""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import subprocess
import sys

import pytest

LAZY = ["scene", "lidar", "datasets", "camera", "viz", "integrations", "augment", "io", "render"]
HEAVY = ["numba", "scipy.ndimage", "cv2", "skimage", "matplotlib", "mitsuba", "drjit", "ray", "torch",
         "albumentations", "laspy", "OpenEXR", "warp",
         # fogsim's own numba-compiled kernel modules
         "fogsim.scene.raycast", "fogsim.scene.shading", "fogsim.lidar._kernel", "fogsim.image"]

_PROBE = f"""
import json, sys
HEAVY = {HEAVY!r}
loaded = lambda: sorted(m for m in HEAVY if m in sys.modules)
import fogsim.scene, fogsim.lidar, fogsim.datasets, fogsim.camera, fogsim.viz
import fogsim.integrations, fogsim.augment, fogsim.io, fogsim.render
out = {{"after_import": loaded()}}
fogsim.render.render_view, fogsim.render.mitsuba_variant, fogsim.render.HomogeneousFog
fogsim.datasets.run_tasks, fogsim.datasets.render.run_render_dataset
out["after_render_and_datasets"] = loaded()
fogsim.scene.cast_rays
out["after_cast_rays"] = loaded()
print(json.dumps(out))
"""


def _run(code: str, **env: str) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k != "EAGER_IMPORT"}
    e.update(env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e,
                          timeout=300, check=False)


def test_importing_subpackages_loads_nothing_heavy_until_used():
    p = _run(_PROBE)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["after_import"] == []
    # fogsim.render never imports Mitsuba before a render; fogsim.datasets never imports Ray
    # before a Ray run
    assert not {"mitsuba", "drjit", "ray"} & set(out["after_render_and_datasets"])
    # using a name loads its module (and what it needs), no more
    assert {"numba", "fogsim.scene.raycast", "fogsim.scene.shading"} <= set(out["after_cast_rays"])
    assert not {"mitsuba", "ray", "torch"} & set(out["after_cast_rays"])


def test_every_attached_name_resolves_eagerly():
    # lazy_loader's EAGER_IMPORT imports every attached submodule and name at package import: a
    # misspelt name or module in an __init__ fails here rather than on a user's first access
    skip = [m for m in ("albumentations", "kornia", "torchvision") if importlib.util.find_spec(m) is None]
    pkgs = [p for p in LAZY if not (p == "integrations" and skip)]
    p = _run("import " + ", ".join(f"fogsim.{p}" for p in pkgs), EAGER_IMPORT="1")
    assert p.returncode == 0, p.stderr


@pytest.mark.parametrize("name", LAZY)
def test_all_and_dir_list_the_public_names(name):
    pkg = importlib.import_module(f"fogsim.{name}")
    names = pkg.__all__
    assert isinstance(names, list) and len(set(names)) == len(names)
    assert all(isinstance(n, str) and not n.startswith("_") for n in names)
    listed = set(dir(pkg))
    assert set(names) <= listed
    for n in names:
        assert getattr(pkg, n) is not None
    # what dir() lists beyond __all__ is the package's submodules (lazily attached)
    for n in listed - set(names):
        assert importlib.util.find_spec(f"fogsim.{name}.{n}") is not None, n
    ns: dict = {}
    exec(f"from fogsim.{name} import *", ns)  # noqa: S102 - the star import under test
    assert set(ns) - {"__builtins__"} == set(names)


def test_submodules_are_attributes_of_their_package():
    import fogsim.io
    import fogsim.scene

    assert fogsim.scene.labels.ROAD == 7  # was reachable after `import fogsim.scene` before
    assert fogsim.io.npy.__name__ == "fogsim.io.npy"
    with pytest.raises(AttributeError):
        fogsim.scene.no_such_name  # noqa: B018
