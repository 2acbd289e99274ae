"""``fogsim --version`` reports every extra pyproject.toml declares (it listed 11 of 19)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from fogsim.cli import version_info

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"


def _names(reqs):
    return tuple(re.match(r"[A-Za-z0-9._-]+", r).group(0) for r in reqs if not r.startswith("fogsim"))


def test_the_fallback_lists_match_pyproject():
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    extras = {k: _names(v) for k, v in project["optional-dependencies"].items()
              if k not in ("test", "dev")}
    assert dict(version_info.EXTRAS) == extras
    assert version_info.CORE == _names(project["dependencies"])


def test_version_text_names_every_extra():
    core, extras = version_info._declared()
    text = version_info.version_text()
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    for extra in project["optional-dependencies"]:
        if extra not in ("test", "dev"):
            assert re.search(rf"\b{re.escape(extra)}\b", text.split("core:")[1]), extra
    assert {e for e, _ in extras} == set(project["optional-dependencies"]) - {"test", "dev"}
