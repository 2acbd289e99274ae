"""Shared fixtures. Golden data live in ../shared/data (licensed; never copied into the repo)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (derandomize), so a CI run that passes
# passes again on the same code: a fuzz failure found by chance must not decide whether a change
# lands. To explore new examples locally: HYPOTHESIS_PROFILE=explore make test (a failure prints
# its @reproduce_failure blob; add the case as a plain test).
settings.register_profile("fogsim", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True, max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fogsim"))

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("FOGSIM_SHARED_DATA", REPO.parent / "shared" / "data"))


def load_script(name: str):
    """``scripts/<name>.py`` imported as a module (the scripts are not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def shared_path(*parts: str) -> Path:
    """Path into ../shared/data, or skip the test with the reason when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"reference data not available: {p} (golden tests need ../shared/data)")
    return p
