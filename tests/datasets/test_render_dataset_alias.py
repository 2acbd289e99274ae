"""``fogsim.render.dataset`` moved to ``fogsim.datasets.render``; the old path is an alias for one
release that warns once, naming the new location (needs no Mitsuba)."""

from __future__ import annotations

import sys
import warnings


def test_old_path_warns_and_reexports_the_same_objects():
    import fogsim.datasets.render as new

    sys.modules.pop("fogsim.render.dataset", None)  # a fresh import, whatever ran before
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        import fogsim.render.dataset as old
    dep = [w for w in caught if issubclass(w.category, FutureWarning)]
    assert len(dep) == 1
    assert "fogsim.datasets.render" in str(dep[0].message)
    assert dep[0].filename == __file__  # points at the importing line, not at importlib
    assert old.__all__ == new.__all__
    for name in new.__all__:
        assert getattr(old, name) is getattr(new, name)


def test_new_path_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from fogsim.datasets.render import process_frame, run_render_dataset  # noqa: F401
