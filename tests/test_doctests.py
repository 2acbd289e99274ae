"""The docstring examples of fogsim run as tests (``make test`` runs them with everything else).

One test per module of ``src/fogsim`` that has examples (``>>>``). A module that needs an optional
extra (torch, albumentations) is skipped, with the reason, when the extra is not installed; any
other import error fails. Mitsuba and Ray are imported only inside functions, so modules that
use them are collected everywhere (their examples that render say ``# doctest: +SKIP``).
"""

from __future__ import annotations

import doctest
import importlib
import importlib.util
import io
from pathlib import Path

import pytest

import fogsim

SRC = Path(fogsim.__file__).resolve().parent

#: module (or package prefix) -> the import name of the optional extra it needs
EXTRAS = {"fogsim.torch": "torch", "fogsim.integrations.albumentations": "albumentations",
          "fogsim.integrations.torchvision": "torchvision", "fogsim.integrations.kornia": "kornia",
          "fogsim.integrations.mmdet3d": "mmengine", "fogsim.integrations.depth_source": "torch",
          "fogsim.io.vdb": "warp", "fogsim.render.denoise": "pyoidn"}
#: modules never imported here
NOT_RUN = {
    "fogsim.__main__": "runs the command line",
    "fogsim.render.dataset": "deprecated alias, tested in tests/datasets/test_render_dataset_alias.py",
}
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
#: modules whose examples are known to fail, with why; their owner fixes the example or the code
#: and removes the entry (an entry that passes shows as XPASS in the summary)
KNOWN_FAILING: dict[str, str] = {}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules_with_examples() -> list[str]:
    # a cheap text check, so that collection imports nothing
    return [_module_name(p) for p in sorted(SRC.rglob("*.py"))
            if _module_name(p) not in NOT_RUN and ">>>" in p.read_text(encoding="utf-8")]


def _needed_extra(name: str) -> str | None:
    for prefix, extra in EXTRAS.items():
        if (name == prefix or name.startswith(prefix + ".")) and importlib.util.find_spec(extra) is None:
            return extra
    return None


def test_modules_are_found():
    names = _modules_with_examples()
    assert "fogsim.scene.model" in names and "fogsim" in names


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN_FAILING[n], strict=False))
    if n in KNOWN_FAILING else n for n in _modules_with_examples()])
def test_docstring_examples(name, tmp_path, monkeypatch):
    extra = _needed_extra(name)
    if extra is not None:
        pytest.skip(f"needs the optional extra {extra!r}")
    monkeypatch.chdir(tmp_path)  # examples that write files write them here
    module = importlib.import_module(name)
    tests = [t for t in doctest.DocTestFinder(exclude_empty=True).find(module, name) if t.examples]
    assert tests, f"{name}: '>>>' in the source but no docstring examples found"
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    report = io.StringIO()
    for t in sorted(tests, key=lambda t: t.name):
        runner.run(t, out=report.write)
    assert runner.failures == 0, f"{runner.failures} failing example(s) in {name}:\n{report.getvalue()}"
