"""Import Mitsuba 3 on demand and pick a variant (nothing here runs at ``import fogsim``).

Variants tried, in order, unless one is asked for (argument or ``FOGSIM_MITSUBA_VARIANT``):

1. ``cuda_ad_rgb`` -- on an NVIDIA GPU (Dr.Jit's CUDA backend); tried only where Dr.Jit finds
   a CUDA driver and device;
2. ``llvm_ad_rgb`` -- vectorised and JIT-compiled on the CPU, several times faster than scalar
   for the volumetric path tracer; it needs a working LLVM shared library (``libLLVM.so``);
3. ``scalar_rgb`` -- works everywhere Mitsuba installs, one ray at a time per thread.

A JIT variant is used only after a *probe* -- a tiny volumetric render with that variant in a
subprocess -- finished and printed OK: Dr.Jit 1.5 says the LLVM backend is there as soon as it
loads *some* libLLVM, but with the libLLVM 15 and 16 of Debian 12 / Ubuntu 22.04-24.04 the first
kernel aborts the whole process ("LLVM ERROR: Cannot select ... fminimum"). A failed probe makes
the default fall back to ``scalar_rgb`` with one :class:`MitsubaVariantWarning` per process, and
makes an explicit request for that variant raise :class:`FogsimDependencyError`.

The probe runs once per interpreter (cached here) and its answer is also kept in the environment
variable ``FOGSIM_MITSUBA_PROBE`` (JSON, keyed by the Mitsuba version and
``DRJIT_LIBLLVM_PATH``), so worker processes, which inherit ``os.environ``, do not probe again.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import warnings
from dataclasses import dataclass
from typing import Any

from fogsim.errors import FogsimDependencyError, FogsimInputError

#: Variants fogsim renders with, fastest first.
VARIANTS: tuple[str, ...] = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")

#: Environment variable caching the probe results for child processes.
PROBE_ENV = "FOGSIM_MITSUBA_PROBE"
#: Seconds a probe subprocess may take before the variant counts as not working.
PROBE_TIMEOUT_S = 120.0

_INSTALL = "pip install 'fogsim[mitsuba]' (or: pip install mitsuba)"
_LLVM_FIX = ("install LLVM 19 (apt-get install libllvm19; Dr.Jit 1.5 needs LLVM >= 15, and the "
             "libLLVM 15 and 16 of current distributions crash its kernels) or set "
             "DRJIT_LIBLLVM_PATH to a working libLLVM.so")
_LLVM = (f"the llvm_ad_rgb variant needs a working LLVM shared library: {_LLVM_FIX}; "
         "or use variant='scalar_rgb'")
_CUDA = ("the cuda_ad_rgb variant needs an NVIDIA GPU with its driver (libcuda.so) that Dr.Jit "
         "can use; or use variant='llvm_ad_rgb' / 'scalar_rgb'")


class MitsubaVariantWarning(RuntimeWarning):
    """A faster Mitsuba variant does not work here; fogsim renders with a slower one."""


@dataclass(frozen=True)
class ProbeResult:
    """Outcome of running a tiny kernel with one Mitsuba variant in a subprocess.

    Attributes
    ----------
    ok : bool
        The kernel ran and the subprocess printed OK.
    reason : str
        Why not (one line, empty when ``ok``).
    library : str
        The libLLVM the probe loaded (LLVM variants, where known; else ``""``).
    backend : bool
        Dr.Jit found the backend (a libLLVM, a CUDA driver and GPU): False means "not installed"
        rather than "installed but broken".
    """

    ok: bool
    reason: str = ""
    library: str = ""
    backend: bool = True


_PROBE_SCRIPT = r"""
import sys
variant = sys.argv[1]
import drjit as dr
backend = dr.JitBackend.CUDA if variant.startswith("cuda") else dr.JitBackend.LLVM
if not dr.has_backend(backend):
    print("NOBACKEND", flush=True)
    sys.exit(3)
try:
    with open("/proc/self/maps") as f:
        libs = [ln.split()[-1] for ln in f if "libLLVM" in ln]
    if libs:
        print("LIB " + libs[0], flush=True)
except OSError:
    pass
import mitsuba as mi
mi.set_variant(variant)
x = mi.Float([1.0, 2.0, 3.0])
y = dr.minimum(x, 2.0) + dr.maximum(x, 1.5)
dr.eval(y)
T = mi.ScalarTransform4f
scene = mi.load_dict({
    "type": "scene",
    "integrator": {"type": "volpath", "max_depth": 4},
    "sensor": {"type": "perspective", "fov": 60,
               "to_world": T().look_at(origin=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 4, "height": 4, "rfilter": {"type": "box"}},
               "sampler": {"type": "independent", "sample_count": 2}},
    "sky": {"type": "constant"},
    "fog": {"type": "cube", "bsdf": {"type": "null"},
            "interior": {"type": "homogeneous", "sigma_t": 1.0, "albedo": 0.8,
                         "phase": {"type": "hg", "g": 0.8}}},
    "ground": {"type": "rectangle", "to_world": T().translate([0, 0, -2]).scale(3)},
})
img = mi.render(scene, seed=1, spp=2)
total = float(dr.sum(dr.ravel(img))[0])
print("OK" if total == total else "NAN", flush=True)
"""

_probed: dict[tuple[str, str], ProbeResult] = {}
_warned = False


def import_mitsuba() -> Any:
    """Return the ``mitsuba`` module or raise :class:`FogsimDependencyError` saying what to install."""
    try:
        import mitsuba
    except ImportError:
        raise FogsimDependencyError(f"path-traced rendering needs Mitsuba 3: {_INSTALL}") from None
    return mitsuba


def _probe_key() -> str:
    """What a cached probe answer depends on: Mitsuba's version and ``DRJIT_LIBLLVM_PATH``."""
    try:
        from importlib.metadata import version

        ver = version("mitsuba")
    except Exception:  # noqa: BLE001 - metadata missing: fall back to the module
        ver = str(getattr(import_mitsuba(), "__version__", "?"))
    return f"mitsuba={ver};DRJIT_LIBLLVM_PATH={os.environ.get('DRJIT_LIBLLVM_PATH', '')}"


def _env_doc(key: str) -> dict:
    """``$FOGSIM_MITSUBA_PROBE`` parsed, or ``{}`` when absent, corrupt or for another key."""
    try:
        d = json.loads(os.environ.get(PROBE_ENV, ""))
    except ValueError:
        return {}
    if not isinstance(d, dict) or d.get("key") != key or not isinstance(d.get("variants"), dict):
        return {}
    return d


def _env_cache(key: str) -> dict:
    """The probe results cached in the environment for ``key``: ``{variant: {...}}``."""
    return _env_doc(key).get("variants", {})


def _env_update(key: str, **fields: Any) -> None:
    d = {"key": key, "variants": {}, **_env_doc(key)}
    d.update(fields)
    os.environ[PROBE_ENV] = json.dumps(d, sort_keys=True)


def _store(variant: str, key: str, res: ProbeResult) -> None:
    _probed[(variant, key)] = res
    variants = dict(_env_cache(key))
    variants[variant] = {"ok": res.ok, "reason": res.reason, "library": res.library,
                         "backend": res.backend}
    _env_update(key, variants=variants)


def _run_probe(variant: str) -> ProbeResult:
    """Run :data:`_PROBE_SCRIPT` for ``variant`` in a subprocess (environment passed through)."""
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE_SCRIPT, variant], env=dict(os.environ),
                           stdin=subprocess.DEVNULL, capture_output=True, text=True,
                           errors="replace", timeout=PROBE_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        return ProbeResult(False, f"a test render with {variant} did not finish in "
                                  f"{PROBE_TIMEOUT_S:g} s")
    except OSError as e:
        return ProbeResult(False, f"could not start the probe subprocess: {e}")
    out = p.stdout.splitlines()
    lib = next((ln[4:].strip() for ln in out if ln.startswith("LIB ")), "")
    if p.returncode == 0 and "OK" in out:
        return ProbeResult(True, "", lib)
    err = [ln.strip() for ln in p.stderr.splitlines() if ln.strip()]
    llvm_err = next((ln for ln in err if ln.startswith("LLVM ERROR")), "")
    if "NOBACKEND" in out:
        name = variant[:4]
        why = next((ln for ln in err if "jit_" in ln and name in ln.lower()), "")
        reason = f"Dr.Jit found no usable {name.upper()} backend" + (f" ({why})" if why else "")
        return ProbeResult(False, reason, lib, backend=False)
    elif p.returncode < 0 or p.returncode == 134:
        code = -p.returncode if p.returncode < 0 else 6
        reason = f"a test render with {variant} crashed (signal {code})"
        if llvm_err:
            reason += f": {_shorten(llvm_err)}"
    elif "NAN" in out:
        reason = f"a test render with {variant} gave NaN"
    else:
        reason = (f"a test render with {variant} failed (exit {p.returncode})"
                  + (f": {_shorten(llvm_err or err[-1])}" if err else ""))
    return ProbeResult(False, reason, lib)


def _shorten(line: str, n: int = 160) -> str:
    line = " ".join(re.sub(r"0x[0-9a-fA-F]+:?", "", line).split()).replace(" ,", ",").rstrip(" ,")
    return line if len(line) <= n else line[: n - 3] + "..."


def probe_variant(variant: str) -> ProbeResult:
    """Whether the JIT ``variant`` (``cuda_ad_rgb`` or ``llvm_ad_rgb``) really renders here.

    A tiny volpath render runs in a subprocess (so a crashing libLLVM cannot take this process
    down), once per interpreter and ``DRJIT_LIBLLVM_PATH``; the answer is cached in this module
    and in ``$FOGSIM_MITSUBA_PROBE`` for child processes. No subprocess is started where Mitsuba
    lacks the variant or Dr.Jit does not even find the backend.
    """
    if variant not in ("cuda_ad_rgb", "llvm_ad_rgb"):
        raise FogsimInputError(f"variant={variant!r}: only cuda_ad_rgb and llvm_ad_rgb are probed")
    mi = import_mitsuba()
    key = _probe_key()
    res = _probed.get((variant, key))
    if res is not None:
        return res
    cached = _env_cache(key).get(variant)
    if isinstance(cached, dict) and isinstance(cached.get("ok"), bool):
        res = ProbeResult(cached["ok"], str(cached.get("reason", "")), str(cached.get("library", "")),
                          bool(cached.get("backend", True)))
        _probed[(variant, key)] = res
        return res
    if variant not in mi.variants():
        res = ProbeResult(False, f"this Mitsuba build has no {variant} variant", backend=False)
    else:
        import drjit as dr

        backend = dr.JitBackend.CUDA if variant.startswith("cuda") else dr.JitBackend.LLVM
        try:
            has = bool(dr.has_backend(backend))
        except Exception:  # noqa: BLE001 - any failure means "not available"
            has = False
        if not has:
            what = "CUDA driver/GPU" if variant.startswith("cuda") else "libLLVM"
            res = ProbeResult(False, f"Dr.Jit found no {what}", backend=False)
        else:
            res = _run_probe(variant)
    _store(variant, key, res)
    return res


def llvm_available() -> bool:
    """True if Mitsuba is installed and its ``llvm_ad_rgb`` variant rendered a probe kernel.

    See :func:`probe_variant`: Dr.Jit finding a ``libLLVM`` is not enough (libLLVM 15/16 abort).
    """
    try:
        return probe_variant("llvm_ad_rgb").ok
    except Exception:  # noqa: BLE001 - any failure means "not available"
        return False


def cuda_available() -> bool:
    """True if Mitsuba is installed and its ``cuda_ad_rgb`` variant rendered a probe kernel."""
    try:
        return probe_variant("cuda_ad_rgb").ok
    except Exception:  # noqa: BLE001 - any failure means "not available"
        return False


def _why(variant: str) -> str:
    """The cached probe's reason (and libLLVM) for ``variant``, one line; starts no probe."""
    res = _probed.get((variant, _probe_key()))
    if res is None:
        return "not probed"
    lib = f" (libLLVM: {res.library})" if res.library else ""
    return f"{res.reason}{lib}" if res.reason else "the probe failed"


def _warn_fallback(stacklevel: int) -> None:
    """One warning per process: llvm_ad_rgb found a libLLVM but failed its probe.

    Child processes of a process that warned (``"warned"`` in ``$FOGSIM_MITSUBA_PROBE``, e.g.
    render workers) stay silent: the user has seen it once.
    """
    global _warned
    key = _probe_key()
    if _warned or _env_doc(key).get("warned"):
        return
    _warned = True
    _env_update(key, warned=True)
    warnings.warn(f"Mitsuba's llvm_ad_rgb variant does not work here -- {_why('llvm_ad_rgb')}; "
                  f"rendering with scalar_rgb (slower). Fix: {_LLVM_FIX}; set "
                  "FOGSIM_MITSUBA_VARIANT=scalar_rgb to silence this warning.",
                  MitsubaVariantWarning, stacklevel=stacklevel + 1)


def _default_variant(mi: Any) -> str:
    avail = mi.variants()
    if "cuda_ad_rgb" in avail and cuda_available():
        return "cuda_ad_rgb"
    if "llvm_ad_rgb" in avail:
        if llvm_available():
            return "llvm_ad_rgb"
        res = _probed.get(("llvm_ad_rgb", _probe_key()))
        # warn where a libLLVM was found but broke (not where there is none at all)
        if res is not None and res.backend:
            _warn_fallback(stacklevel=3)
    return "scalar_rgb"


def mitsuba_variant(variant: str | None = None) -> Any:
    """Import Mitsuba, select ``variant`` (default: the fastest that works) and return ``mitsuba``.

    Parameters
    ----------
    variant : {"cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb"} or None
        None: ``$FOGSIM_MITSUBA_VARIANT`` if set, else the first of :data:`VARIANTS` whose probe
        render works (:func:`probe_variant`; ``scalar_rgb`` is not probed). Falling back from
        ``llvm_ad_rgb`` because its libLLVM crashed warns once (:class:`MitsubaVariantWarning`).

    Raises
    ------
    FogsimDependencyError
        Mitsuba is not installed, or ``cuda_ad_rgb`` / ``llvm_ad_rgb`` was asked for and does not
        work here (no GPU; libLLVM missing or crashing).
    FogsimInputError
        ``variant`` is not one of :data:`VARIANTS`.
    """
    mi = import_mitsuba()
    if variant is None:
        variant = os.environ.get("FOGSIM_MITSUBA_VARIANT") or None
    if variant is None:
        variant = _default_variant(mi)
    if variant not in VARIANTS:
        raise FogsimInputError(f"variant={variant!r}: expected one of {', '.join(VARIANTS)}")
    if variant not in mi.variants():
        raise FogsimDependencyError(f"this Mitsuba build has no {variant} variant: {_INSTALL}")
    if variant == "llvm_ad_rgb" and not llvm_available():
        raise FogsimDependencyError(f"{_LLVM} ({_why(variant)})")
    if variant == "cuda_ad_rgb" and not cuda_available():
        raise FogsimDependencyError(f"{_CUDA} ({_why(variant)})")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi
