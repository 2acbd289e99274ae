"""Choosing the Mitsuba variant: a probe kernel in a subprocess, never a crash of this process.

Dr.Jit 1.5 reports the LLVM backend as soon as it loads a libLLVM, but with the libLLVM 15/16 of
Debian 12 / Ubuntu the first kernel aborts the process (``LLVM ERROR: Cannot select ...
fminimum``). These tests point ``DRJIT_LIBLLVM_PATH`` at such a library where one is installed.
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
import sys

import pytest

pytest.importorskip("mitsuba")

from fogsim.errors import FogsimDependencyError  # noqa: E402
from fogsim.render import _mitsuba  # noqa: E402

_ENV_VARS = (_mitsuba.PROBE_ENV, "FOGSIM_MITSUBA_VARIANT", "DRJIT_LIBLLVM_PATH")


def _libllvm(versions: str) -> str | None:
    """First real file among the system libLLVM of the given major versions (a regex)."""
    pats = ["/usr/lib/*/libLLVM*.so*", "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*"]
    for p in sorted({f for pat in pats for f in glob.glob(pat)}):
        name = os.path.basename(p)
        m = re.match(r"libLLVM(?:-(\d+)[.\d]*\.so.*|\.so\.(\d+).*)$", name)
        if m and re.fullmatch(versions, m.group(1) or m.group(2)) and not os.path.islink(p):
            return p
    return None


def _child_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in _ENV_VARS}
    env.update(extra)
    return env


@pytest.fixture
def fresh(monkeypatch):
    """This module's probe state as in a new process (restored afterwards)."""
    for k in _ENV_VARS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setattr(_mitsuba, "_probed", {})
    monkeypatch.setattr(_mitsuba, "_warned", False)
    return monkeypatch


@pytest.fixture
def crashing_libllvm():
    lib = _libllvm(r"1[56]")
    if lib is None:
        pytest.skip("no libLLVM 15/16 on this machine (the ones whose kernels abort Dr.Jit 1.5)")
    return lib


def test_crashing_libllvm_falls_back_to_scalar_with_one_warning(crashing_libllvm):
    """What ``fogsim demo`` does (a default-variant render), at 16x8 and 1 spp, in a fresh process."""
    code = ("from fogsim.render import render_view\n"
            "from fogsim.scene import generate_street_scene\n"
            "scene = generate_street_scene(0)\n"
            "for _ in range(2):\n"
            "    r = render_view(scene, width=16, height=8, spp=1)\n"
            "print('VARIANT', r.variant)\n")
    p = subprocess.run([sys.executable, "-c", code],
                       env=_child_env(DRJIT_LIBLLVM_PATH=crashing_libllvm),
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]  # not -6 (SIGABRT)
    variant = p.stdout.split("VARIANT ")[-1].strip()
    if variant == "llvm_ad_rgb":
        pytest.skip(f"{crashing_libllvm} works with this Dr.Jit (nothing to fall back from)")
    assert variant == "scalar_rgb"
    hits = [ln for ln in p.stderr.splitlines()
            if "libllvm" in ln.lower() or "DRJIT_LIBLLVM_PATH" in ln]
    assert len(hits) == 1, p.stderr  # one warning for two renders
    assert "MitsubaVariantWarning" in hits[0] and "scalar_rgb" in hits[0]
    assert "apt-get install libllvm19" in hits[0] and crashing_libllvm.rsplit(".so", 1)[0] in hits[0]
    assert "Fatal Python error" not in p.stderr
    assert not any(ln.startswith("LLVM ERROR") for ln in p.stderr.splitlines())  # probe's stderr kept


def test_explicit_llvm_with_crashing_libllvm_raises(fresh, crashing_libllvm):
    fresh.setenv("DRJIT_LIBLLVM_PATH", crashing_libllvm)
    res = _mitsuba.probe_variant("llvm_ad_rgb")
    if res.ok:
        pytest.skip(f"{crashing_libllvm} works with this Dr.Jit")
    assert not res.ok and res.backend and res.reason
    with pytest.raises(FogsimDependencyError, match="libllvm19") as e:
        _mitsuba.mitsuba_variant("llvm_ad_rgb")
    assert "\n" not in str(e.value) and "DRJIT_LIBLLVM_PATH" in str(e.value)
    fresh.setenv("FOGSIM_MITSUBA_VARIANT", "llvm_ad_rgb")
    with pytest.raises(FogsimDependencyError, match="libllvm19"):
        _mitsuba.mitsuba_variant()
    assert _mitsuba.llvm_available() is False  # this process survived the crashing kernel


def test_cuda_without_gpu_raises_one_line(fresh):
    import drjit as dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("Dr.Jit finds a CUDA GPU here")
    calls = []
    fresh.setattr(subprocess, "run", lambda *a, **k: calls.append(a))
    with pytest.raises(FogsimDependencyError, match="cuda_ad_rgb") as e:
        _mitsuba.mitsuba_variant("cuda_ad_rgb")
    assert "\n" not in str(e.value)
    assert _mitsuba.cuda_available() is False
    assert calls == []  # no probe subprocess where Dr.Jit has no CUDA backend
    assert "cuda_ad_rgb" in _mitsuba.VARIANTS


def test_probe_is_cached_in_process_and_for_children(fresh):
    import drjit as dr

    fresh.setattr(dr, "has_backend", lambda backend: True)
    calls = []

    def fake_run(cmd, **kw):  # a crash, as with libLLVM 15
        calls.append(cmd)
        return subprocess.CompletedProcess(cmd, -6, stdout="LIB /fake/libLLVM-15.so.1\n",
                                           stderr="LLVM ERROR: Cannot select: 0x1: f32 = fminimum\n")

    fresh.setattr(subprocess, "run", fake_run)
    assert _mitsuba.llvm_available() is False
    assert _mitsuba.llvm_available() is False
    assert len(calls) == 1 and calls[0][0] == sys.executable
    assert _mitsuba.cuda_available() is False  # cached too, so the child below probes nothing
    assert len(calls) == (2 if "cuda_ad_rgb" in _mitsuba.import_mitsuba().variants() else 1)
    res = _mitsuba.probe_variant("llvm_ad_rgb")
    assert res.library == "/fake/libLLVM-15.so.1" and "fminimum" in res.reason and "0x" not in res.reason
    cache = os.environ[_mitsuba.PROBE_ENV]
    assert json.loads(cache)["variants"]["llvm_ad_rgb"]["ok"] is False
    fresh.undo()  # real subprocess.run and has_backend again

    code = ("import subprocess\n"
            "def boom(*a, **k): raise SystemExit('probed again')\n"
            "subprocess.run = boom\n"
            "from fogsim.render import _mitsuba as m\n"
            "r = m.probe_variant('llvm_ad_rgb')\n"
            "print(r.ok, r.library)\n"
            "print(m.mitsuba_variant().variant())\n")
    p = subprocess.run([sys.executable, "-c", code], env=_child_env(**{_mitsuba.PROBE_ENV: cache}),
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.splitlines() == ["False /fake/libLLVM-15.so.1", "scalar_rgb"]
    # the default fell back with the cached reason, warning once
    assert p.stderr.count("MitsubaVariantWarning") == 1 and "fminimum" in p.stderr
    # ... and the children of a process that warned (render workers) stay silent
    warned = json.dumps({**json.loads(cache), "warned": True})
    p = subprocess.run([sys.executable, "-c", code], env=_child_env(**{_mitsuba.PROBE_ENV: warned}),
                       stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.splitlines()[-1] == "scalar_rgb" and "MitsubaVariantWarning" not in p.stderr


def test_env_cache_is_keyed_by_libllvm_path_and_mitsuba_version(fresh):
    key = _mitsuba._probe_key()
    assert "mitsuba=" in key and "DRJIT_LIBLLVM_PATH=" in key
    fresh.setenv(_mitsuba.PROBE_ENV, json.dumps(
        {"key": key, "variants": {"llvm_ad_rgb": {"ok": False, "reason": "x", "library": ""}}}))
    assert _mitsuba._env_cache(key)["llvm_ad_rgb"]["reason"] == "x"
    fresh.setenv("DRJIT_LIBLLVM_PATH", "/elsewhere/libLLVM.so")
    assert _mitsuba._env_cache(_mitsuba._probe_key()) == {}
    fresh.setenv(_mitsuba.PROBE_ENV, "not json")
    assert _mitsuba._env_cache(_mitsuba._probe_key()) == {}


def test_working_libllvm_passes_the_probe(fresh):
    lib = _libllvm(r"19|[2-9]\d")
    if lib is None:
        pytest.skip("no libLLVM >= 19 on this machine (apt-get install libllvm19)")
    fresh.setenv("DRJIT_LIBLLVM_PATH", lib)
    res = _mitsuba.probe_variant("llvm_ad_rgb")
    assert res.ok, res.reason
