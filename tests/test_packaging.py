"""The package as packagers and pip users see it: one version, metadata, sdist contents,
`python -m fogsim`, `fogsim --version`, shell completion, README links that work on PyPI."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tarfile
from importlib import metadata
from pathlib import Path

import pytest

import fogsim

ROOT = Path(__file__).resolve().parents[1]


def test_one_version_everywhere():
    assert metadata.version("fogsim") == fogsim.__version__
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" in project["project"]["dynamic"] and "version" not in project["project"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "fogsim.__version__"}
    assert f"## [{fogsim.__version__}]" in (ROOT / "CHANGELOG.md").read_text()
    assert f"version: {fogsim.__version__}" in (ROOT / "CITATION.cff").read_text()


def test_metadata_has_urls_and_classifiers():
    md = metadata.metadata("fogsim")
    urls = md.get_all("Project-URL") or []
    assert any(u.startswith("Source, https://") for u in urls)
    assert any(u.startswith("Changelog, https://") for u in urls)
    classifiers = md.get_all("Classifier") or []
    assert "Typing :: Typed" in classifiers and any("Python :: 3.1" in c for c in classifiers)


def test_citation_cff_is_valid_yaml():
    yaml = pytest.importorskip("yaml")
    doc = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert doc["cff-version"] and doc["title"] and doc["authors"] and doc["license"] == "Apache-2.0"


def test_readme_links_work_outside_the_repository():
    """PyPI renders the README without the repository: no relative links."""
    text = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert links
    bad = [u for u in links if not re.match(r"(https?://|#|mailto:)", u)]
    assert not bad, f"relative links break on PyPI: {bad}"


def test_python_dash_m_and_version_lists_dependencies():
    p = subprocess.run([sys.executable, "-m", "fogsim", "--version"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0
    out = p.stdout
    assert out.startswith(f"fogsim {fogsim.__version__}\n")
    for dist in ("numpy", "scipy", "numba", "opencv"):
        assert dist in out
    assert "extras found:" in out and "extras missing:" in out


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_bash_completion_completes_commands_options_and_choices(tmp_path):
    p = subprocess.run([sys.executable, "-m", "fogsim", "completion", "bash"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0
    script = tmp_path / "fogsim.bash"
    script.write_text(p.stdout)
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0

    def complete(*words: str) -> list[str]:
        arr = " ".join(f"'{w}'" for w in ("fogsim",) + words)
        cmd = f"source {script}; COMP_WORDS=({arr}); COMP_CWORD={len(words)}; _fogsim; " \
              'printf "%s\\n" "${COMPREPLY[@]}"'
        r = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, cwd=tmp_path)
        return r.stdout.split()

    assert set(complete("li")) == {"lidar", "lidar-power"}
    assert "--ray-address" in complete("cityscapes", "--ray")
    assert set(complete("image", "--mode", "")) == {"physical", "reference"}
    assert set(complete("render", "--engine", "")) == {"local", "ray"}


def test_sdist_carries_tests_docs_and_metadata(tmp_path):
    pytest.importorskip("build")
    p = subprocess.run([sys.executable, "-m", "build", "--sdist", "--no-isolation", "--outdir",
                        str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    (sdist,) = tmp_path.glob("fogsim-*.tar.gz")
    with tarfile.open(sdist) as tf:
        names = {n.split("/", 1)[1] for n in tf.getnames() if "/" in n}
    for must in ("pyproject.toml", "README.md", "LICENSE", "CHANGELOG.md", "CITATION.cff", "Makefile",
                 "tests/conftest.py", "tests/test_packaging.py", "docs/reliability.md",
                 "docs/scaling.md", "src/fogsim/__init__.py", "src/fogsim/py.typed"):
        assert must in names, must
    assert not [n for n in names if ".venv" in n or "demo_out" in n or "__pycache__" in n]
    assert not [n for n in names if "shared/data" in n]
