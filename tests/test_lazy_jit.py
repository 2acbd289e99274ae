"""The lazy-JIT mechanism keys numba's disk cache by the modules a kernel inlines."""

from __future__ import annotations

import types

from fogsim._lazy_jit import LazyKernels


def _module(tmp_path, name: str, text: str) -> types.ModuleType:
    path = tmp_path / f"{name}.py"
    path.write_text(text)
    mod = types.ModuleType(name)
    mod.__file__ = str(path)
    return mod


def test_a_change_in_a_dependency_changes_the_cache_key(tmp_path):
    dep = _module(tmp_path, "dep", "x = 1\n")
    ns: dict = {}
    k = LazyKernels(ns, depends_on=(dep,))
    before = k.dependency_digest()
    (tmp_path / "dep.py").write_text("x = 2\n")
    assert k.dependency_digest() != before and len(before) == 12
    assert LazyKernels({}).dependency_digest() == ""


def test_compiled_kernels_carry_the_digest_and_still_run(tmp_path):
    dep = _module(tmp_path, "dep2", "y = 3\n")

    def twice(a):  # pragma: no cover - numba
        return 2 * a

    ns = {"twice": twice}
    k = LazyKernels(ns, depends_on=(dep,))
    k.register()(twice)
    k.compile()
    assert ns["twice"](21) == 42
    assert ns["twice"].py_func.__qualname__.endswith("__dep" + k.dependency_digest())


def test_the_night_and_field_image_kernels_declare_what_they_inline():
    from fogsim.image import _fused, _night_kernels
    from fogsim.physics import _field_image, field, point_airlight

    assert set(_night_kernels.kernels._depends_on) == {point_airlight, _fused}
    assert _field_image._KERNELS._depends_on == (field,)
