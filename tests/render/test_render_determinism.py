"""Path-traced renders are bit-identical whatever the thread count, the call and the process.

``render_view(scene, k, spp=S, seed=X, threads=T)`` must give the same bytes for any ``T``, on a
second call and in a fresh interpreter, for ``scalar_rgb`` and (where its libLLVM works)
``llvm_ad_rgb``; clear and foggy, homogeneous and heterogeneous media, day and night. Tiny images,
few samples, several passes, an odd spp (a pixel's samples would straddle kernel blocks).
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from fogsim.physics.fog import Fog  # noqa: E402
from fogsim.render import (HomogeneousFog, export_scene, height_exponential_fog,  # noqa: E402
                           mitsuba_variant, noise_bank_fog, render_view)
from fogsim.render import _mitsuba  # noqa: E402
from fogsim.render import render as R  # noqa: E402
from fogsim.scene import default_intrinsics, generate_street_scene  # noqa: E402

W, H, SPP = 16, 8, 3
#: Forces two passes in the vectorised variants (16 * 8 * 3 = 384 samples).
PASS = 200


def _variants() -> list:
    llvm = pytest.param("llvm_ad_rgb", marks=pytest.mark.skipif(
        not _mitsuba.llvm_available(),
        reason="llvm_ad_rgb does not work here (no working libLLVM; set DRJIT_LIBLLVM_PATH to "
               f"one): {_mitsuba.probe_variant('llvm_ad_rgb').reason}"))
    return ["scalar_rgb", llvm]


@pytest.fixture(scope="module")
def street():
    return generate_street_scene(0, length_m=40.0)


@pytest.fixture(autouse=True)
def _restore_threads():
    import drjit as dr

    n = dr.thread_count()
    yield
    dr.set_thread_count(n)


def _medium(kind: str, street):
    c = tuple(street.camera.position_m[:2])
    if kind == "homogeneous":
        return HomogeneousFog(Fog.from_mor(150.0), top_m=60.0, extent_m=200.0, center_xy_m=c)
    if kind == "height":
        return height_exponential_fog(Fog.from_mor(200.0), top_m=60.0, extent_m=200.0,
                                      center_xy_m=c, nz=8)
    if kind == "banks":
        return noise_bank_fog(Fog.from_mor(150.0), np.random.default_rng(5), top_m=60.0,
                              extent_m=200.0, center_xy_m=c, shape=(6, 12, 12))
    return None


def _render(street, variant: str, *, medium=None, lighting: str = "day", threads=None,
            seed: int = 11) -> np.ndarray:
    r = render_view(street, default_intrinsics(W, H), width=W, height=H, spp=SPP, seed=seed,
                    variant=variant, medium=medium, lighting=lighting, threads=threads,
                    samples_per_pass=PASS)
    assert r.variant == variant
    return r.radiance_linear


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, np.float32).tobytes()).hexdigest()


@pytest.mark.parametrize("variant", _variants())
@pytest.mark.parametrize("kind,lighting", [("clear", "day"), ("homogeneous", "day"),
                                           ("banks", "night")])
def test_threads_and_repeats_are_bit_identical(street, variant, kind, lighting):
    med = _medium(kind, street)
    first = _render(street, variant, medium=med, lighting=lighting, threads=1)
    assert np.isfinite(first).all() and first.max() > 0
    for t in (2, 3, 1):
        again = _render(street, variant, medium=med, lighting=lighting, threads=t)
        assert again.tobytes() == first.tobytes(), f"threads={t}: not bit-identical to threads=1"
    if kind == "clear":  # the seed matters (the test would be empty if it did not)
        other = _render(street, variant, medium=med, lighting=lighting, threads=2, seed=12)
        assert other.tobytes() != first.tobytes()


_CHILD = textwrap.dedent("""
    import hashlib, sys, warnings
    import numpy as np
    warnings.simplefilter("ignore")
    from fogsim.physics.fog import Fog
    from fogsim.render import height_exponential_fog, render_view
    from fogsim.scene import default_intrinsics, generate_street_scene
    variant, threads = sys.argv[1], int(sys.argv[2])
    s = generate_street_scene(0, length_m=40.0)
    med = height_exponential_fog(Fog.from_mor(200.0), top_m=60.0, extent_m=200.0,
                                 center_xy_m=tuple(s.camera.position_m[:2]), nz=8)
    r = render_view(s, default_intrinsics({W}, {H}), width={W}, height={H}, spp={SPP}, seed=11,
                    variant=variant, medium=med, lighting="night", threads=threads,
                    samples_per_pass={PASS})
    print("SHA", hashlib.sha256(np.ascontiguousarray(r.radiance_linear, np.float32).tobytes()).hexdigest())
""").format(W=W, H=H, SPP=SPP, PASS=PASS)


@pytest.mark.parametrize("variant", _variants())
def test_fresh_process_gives_the_same_bytes(street, variant):
    here = _digest(_render(street, variant, medium=_medium("height", street), lighting="night",
                           threads=1))
    p = subprocess.run([sys.executable, "-c", _CHILD, variant, "2"], capture_output=True,
                       text=True, timeout=300, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    child = [ln.split()[1] for ln in p.stdout.splitlines() if ln.startswith("SHA ")]
    assert child == [here]


@pytest.mark.parametrize("variant", _variants())
def test_scene_load_order_is_reproducible(street, variant):
    """Shapes and emitters come out of two loads in the same order (Mitsuba's own mesh merging,
    ``optimize=True``, orders them by object address; the exporter merges meshes itself)."""
    mi = mitsuba_variant(variant)
    k = default_intrinsics(W, H)
    ex = export_scene(street, k, width=W, height=H, lighting="night", merge_meshes=True, mi=mi)
    merges = [v for v in ex.scene_dict.values() if isinstance(v, dict) and v.get("type") == "merge"]
    assert merges and all(len({c["type"] for c in m.values() if isinstance(c, dict)}) == 1
                          for m in merges)

    def order():
        sc = mi.load_dict(ex.scene_dict, optimize=False)
        em = [e.get_shape().id() if e.get_shape() is not None else e.id() for e in sc.emitters()]
        return [s.id() for s in sc.shapes()], em

    assert order() == order()
    again = export_scene(street, k, width=W, height=H, lighting="night", merge_meshes=True, mi=mi)
    assert list(again.scene_dict) == list(ex.scene_dict)


def test_llvm_samples_are_mitsubas_samples(street):
    """The vectorised path returns Mitsuba's own samples: one sample per pixel equals
    ``mi.render(spp=1)`` bit for bit, and the per-pixel mean of ``n`` samples is Mitsuba's film
    (same seed) up to float rounding -- the same estimator, only summed in a fixed order."""
    if not _mitsuba.llvm_available():
        pytest.skip(f"llvm_ad_rgb does not work here: {_mitsuba.probe_variant('llvm_ad_rgb').reason}")
    mi = mitsuba_variant("llvm_ad_rgb")
    med = _medium("homogeneous", street)
    ex = export_scene(street, default_intrinsics(W, H), width=W, height=H, medium=med,
                      merge_meshes=True, mi=mi)
    sc = mi.load_dict(ex.scene_dict, optimize=False)
    one = R._render_jit_pass(mi, sc, W, H, 1, 7, 1.0)[:, :, 0]
    film = np.asarray(mi.render(sc, seed=7, spp=1))[..., :3]
    assert one.tobytes() == np.ascontiguousarray(film, np.float32).tobytes()
    many = R._render_jit_pass(mi, sc, W, H, 4, 9, 0.5).astype(np.float64).mean(axis=2)
    film4 = np.asarray(mi.render(sc, seed=9, spp=4), np.float64)[..., :3]
    np.testing.assert_allclose(many, film4, rtol=1e-5, atol=1e-6)


def test_pass_plan_and_seeds_depend_on_arguments_only():
    assert R._pass_plan(W, H, SPP, PASS) == [2, 1]
    assert sum(R._pass_plan(1024, 512, 37, R.SAMPLES_PER_PASS)) == 37
    seeds = {R._pass_seed(s, k) for s in range(4) for k in range(64)}
    assert len(seeds) == 256 and all(0 <= v < 2**32 for v in seeds)
    assert R._pass_seed(2**40 + 3, 5) == R._pass_seed(2**40 + 3, 5)
