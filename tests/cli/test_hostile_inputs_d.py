"""The generated bash completion offers the choices of positionals and of options taking several
values (not file names); ``fogsim render`` refuses options that contradict each other."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from fogsim.cli.completion_cmd import bash_script
from fogsim.cli.main import main as fogsim_main


@pytest.fixture(scope="module")
def script(tmp_path_factory):
    p = tmp_path_factory.mktemp("completion") / "fogsim.bash"
    p.write_text(bash_script())
    return p


def test_script_names_positional_and_multi_value_choices(script):
    text = script.read_text()
    assert "'bash zsh'" in text  # fogsim completion SHELL
    assert "cityscapes:--refine) COMPREPLY=($(compgen -W 'guided dbf none'" in text
    assert "render:--camera-model) COMPREPLY=($(compgen -W 'automotive cityscapes ideal phone'" in text
    assert "cityscapes:--refine|" in text or "|cityscapes:--refine" in text  # one or more values


needs_bash = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")


def complete(script, tmp_path, *words: str) -> list[str]:
    """COMPREPLY of ``fogsim WORDS...`` (the last word being completed), in a folder holding one
    file, ``afile.txt``, so that a file-name completion shows."""
    (tmp_path / "afile.txt").write_text("x")
    arr = " ".join(f"'{w}'" for w in ("fogsim",) + words)
    cmd = (f"source {script}; COMP_WORDS=({arr}); COMP_CWORD={len(words)}; _fogsim; "
           'printf "%s\\n" "${COMPREPLY[@]}"')
    r = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, cwd=tmp_path, timeout=30)
    assert r.returncode == 0 and not r.stderr, r.stderr
    return r.stdout.split()


@needs_bash
def test_bash_syntax(script):
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0


@needs_bash
@pytest.mark.parametrize("words, want", [
    (("completion", ""), {"bash", "zsh"}),                      # a positional with choices
    (("completion", "z"), {"zsh"}),
    (("--debug", "completion", ""), {"bash", "zsh"}),
    (("completion", "bash", ""), {"afile.txt"}),                 # past it: files
    (("render", "--camera-model", ""), {"automotive", "cityscapes", "ideal", "phone"}),
    (("render", "--camera-model", "ph"), {"phone"}),
    (("cityscapes", "--refine", ""), {"guided", "dbf", "none"}),
    (("cityscapes", "--refine", "guided", ""), {"guided", "dbf", "none"}),  # one or more values
    (("cityscapes", "--refine", "guided", "dbf", "d"), {"dbf"}),
    (("cityscapes", "root", "--refine", "guided", "--list", ""), {"afile.txt"}),
    (("cityscapes", "--refine", "guided", "--l"), {"--limit", "--list"}),
    (("render", "--lighting", "day", ""), {"day", "night"}),
    (("image", "--mode", ""), {"physical", "reference"}),       # one value ...
    (("image", "--mode", "physical", ""), {"afile.txt"}),       # ... then the positional: files
    (("image", "--mode=physical", ""), {"afile.txt"}),
    (("view", ""), {"afile.txt"}),
])
def test_bash_completes(script, tmp_path, words, want):
    assert set(complete(script, tmp_path, *words)) == want


# -- 6: render --fog banks --fog-field ---------------------------------------------------------

@pytest.mark.parametrize("fog", ["banks", "height"])
def test_render_fog_with_a_fog_field_is_refused(tmp_path, capsys, fog):
    """Regression: ``--fog banks --fog-field patches`` rendered the patches field but recorded
    "fog": "banks" in the manifest."""
    out = tmp_path / "o"
    rc = fogsim_main(["render", "--scenes", "1", "--fog", fog, "--fog-field", "patches",
                      "--mor", "150", "-o", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("fogsim render: error: ") and "--fog-field" in err[0]
    assert f"--fog {fog}" in err[0], err
    assert not out.exists()
