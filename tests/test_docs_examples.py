"""The code examples of README.md and docs/*.md are true: the Python runs, the command lines parse.

**Python blocks.** Every fenced ```python block of README.md and docs/*.md is one test, with the
id ``<page>:L<line of the fence>``. A page is one session, as for a reader who pastes its blocks
one after another into one interpreter: its blocks run in page order in one namespace, with the
working directory a temporary directory of the page's own (pytest's ``tmp_path_factory``, entered
with ``monkeypatch.chdir``), so a later block may use the names and files of an earlier one.
Under ``pytest -n`` a worker that gets a later block first replays the page's earlier blocks.
Markers are HTML comments on the lines right before the fence (several may follow one another,
or share one comment with ``;``)::

    <!-- docs-test: skip (needs the Cityscapes dataset) -->   not run here, with the reason
    <!-- docs-test: xfail (reason) -->    a confirmed code bug (strict: shows when it is fixed)
    <!-- docs-test: fresh -->             starts a new session: needs nothing of the blocks above

A block marked skip is left out and the page goes on without it. A block that imports an optional
extra (torch, albumentations, kornia, mitsuba, warp, pcdet, ...), or a fogsim module that needs one
(:data:`EXTRAS`), is skipped with the reason where the extra is not installed
(``importlib.util.find_spec``), as is a block that raises
:class:`~fogsim.errors.FogsimDependencyError`; such a block, one that fails or one marked xfail
ends its session: the later blocks of the session are skipped, naming it. Files a page reads but
does not make (``left.png``, ``depth.npy``, a KITTI scan ``000000.bin``, ``lights.json``, ...) are
provided by :data:`FILES`: small synthetic files under exactly the names the page uses, written
into the page's directory before its first block. A FutureWarning (fogsim's deprecations) or a
DeprecationWarning of the example's own calls fails the block. Each block runs in seconds; one
that would train or render for minutes is marked skip.

**Command lines.** Every command line starting with ``fogsim `` (optionally after ``$ ``) in a
fenced bash/sh/shell/console (or untagged) block, with ``\\`` continuations joined (and the
indented ``[...]`` lines of a usage synopsis), and every inline code span starting with
``fogsim `` (or holding ``$(fogsim ...)``) is one test, parsed by the real parser
(:func:`fogsim.cli.main.build_parser`, as ``fogsim.cli.main.main`` builds it) without running
it. Only the fogsim part of a shell line is taken (up to a pipe, ``&&``, ``;`` or a redirect); a
usage synopsis is expanded (``[...]`` brackets dropped, each ``a|b`` alternative parsed in
turn); an upper-case placeholder (``N``, ``VALUE``) that a typed option refuses is replaced by
1, or dropped with its option. An inline span, or a line with ``...``, may name only part of a
call (``fogsim image --night``): missing required arguments get placeholders. A parse error
(argparse's exit 2) or a deprecated spelling fails the test, naming the page, line and command.
"""

from __future__ import annotations

import ast
import contextlib
import importlib.metadata
import importlib.util
import io
import json
import os
import re
import shlex
import textwrap
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

#: fogsim module (or package prefix) -> the import names of the optional extras it needs
EXTRAS: dict[str, tuple[str, ...]] = {
    "fogsim.torch": ("torch",), "fogsim.learn": ("torch",),
    "fogsim.integrations.albumentations": ("albumentations",),
    "fogsim.integrations.torchvision": ("torchvision", "torch"),
    "fogsim.integrations.kornia": ("kornia", "torch"),
    "fogsim.integrations.mmdet3d": ("mmengine",),
    "fogsim.integrations.depth_source": ("torch",),
    "fogsim.io.vdb": ("warp",), "fogsim.render": ("mitsuba",), "fogsim.render.denoise": ("pyoidn",),
    "fogsim.splat.gsplat_backend": ("gsplat", "torch"),
}
#: import name -> the pip extra that installs it (for the skip reason)
PIP_EXTRA = {"torch": "torch", "albumentations": "albumentations", "kornia": "kornia",
             "torchvision": "torchvision", "mmengine": "mmdet3d", "warp": "vdb",
             "mitsuba": "mitsuba", "pyoidn": "denoise", "gsplat": "gsplat", "ray": "ray",
             "transformers": "depth", "laspy": "las", "OpenEXR": "exr", "pycocotools": "metrics",
             "starlette": "view", "rerun": "rerun", "pyarrow": "datasets", "pandas": "datasets"}

MARKER = re.compile(r"^\s*<!--\s*docs-test:\s*(.*?)\s*-->\s*$")
DIRECTIVE = re.compile(r"^(skip|xfail|fresh)\b\s*(?:\((.*)\))?\s*$", re.S)
FENCE_OPEN = re.compile(r"^(\s*)(`{3,})\s*([\w+-]*)")
SHELL_LANGS = {"bash", "sh", "shell", "console", "zsh", ""}


def _rel(page: Path) -> str:
    try:
        return page.relative_to(REPO).as_posix()
    except ValueError:   # a page outside the repository (the extraction's own test)
        return page.name


# ---------------------------------------------------------------------------------------------
# Markdown parsing
# ---------------------------------------------------------------------------------------------
@dataclass
class Block:
    page: str
    line: int                        # 1-based line of the opening fence
    lang: str
    code: str
    markers: list[tuple[str, str]] = field(default_factory=list)   # (directive, reason)

    @property
    def id(self) -> str:
        return f"{self.page}:L{self.line}"

    def marker(self, name: str) -> str | None:
        for d, reason in self.markers:
            if d == name:
                return reason
        return None


def _markers(lines: list[str], fence_index: int, where: str) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    i = fence_index - 1
    while i >= 0 and MARKER.match(lines[i]):
        for part in MARKER.match(lines[i]).group(1).split(";"):
            m = DIRECTIVE.match(part.strip())
            if not m:
                raise ValueError(f"{where}: unknown docs-test marker {part.strip()!r} "
                                 "(expected skip (reason), xfail (reason) or fresh)")
            if m.group(1) in ("skip", "xfail") and not (m.group(2) or "").strip():
                raise ValueError(f"{where}: docs-test {m.group(1)} needs a reason in parentheses")
            out.append((m.group(1), (m.group(2) or "").strip()))
        i -= 1
    return out


def fenced_blocks(page: Path) -> list[Block]:
    """Every fenced block of a page (info string's first word as the language)."""
    lines = page.read_text(encoding="utf-8").splitlines()
    rel = _rel(page)
    out: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE_OPEN.match(lines[i])
        if not m:
            i += 1
            continue
        ticks = m.group(2)
        close = re.compile(r"^\s*" + ticks + r"`*\s*$")
        j = i + 1
        while j < len(lines) and not close.match(lines[j]):
            j += 1
        body = "\n".join(lines[i + 1:j])
        out.append(Block(rel, i + 1, m.group(3).lower(), textwrap.dedent(body) + "\n",
                         _markers(lines, i, f"{rel}:L{i + 1}")))
        i = j + 1
    return out


def python_blocks() -> list[Block]:
    return [b for p in PAGES for b in fenced_blocks(p) if b.lang in ("python", "py", "python3")]


# ---------------------------------------------------------------------------------------------
# Files the pages read (written into a page's directory before it runs, only where named)
# ---------------------------------------------------------------------------------------------
def _street(h: int = 48, w: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """A small clear street-like image (uint8 sRGB) and its z-depth in metres (inf: sky)."""
    rows = np.arange(h)[:, None] * np.ones((1, w))
    z = np.where(rows < h // 3, np.inf, 4.0 + 400.0 / (1.0 + np.maximum(rows - h // 3, 0)))
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = 60 + (np.arange(w) * 150 // w)[None, :]
    rgb[..., 1] = 80 + (rows * 100 // h).astype(np.uint8)
    rgb[..., 2] = 90
    rgb[: h // 3] = (170, 190, 215)
    return rgb, z


def _write_png(path: Path, img: np.ndarray) -> None:
    from fogsim.io.images import write_image

    write_image(path, img)


def _f_left_png(path: Path) -> None:
    _write_png(path, _street()[0])


def _f_depth_npy(path: Path) -> None:
    np.save(path, _street()[1])


def _f_camera_json(path: Path) -> None:
    path.write_text(json.dumps({"fx": 80.0, "fy": 80.0, "cx": 47.5, "cy": 23.5}))


def _f_transmittance_png(path: Path) -> None:
    z = _street()[1]
    _write_png(path, np.round(255 * np.exp(-0.02 * z)).astype(np.uint8))


def _f_kitti_bin(path: Path) -> None:
    rng = np.random.default_rng(0)
    n = 2000
    az = rng.uniform(-np.pi, np.pi, n)
    el = rng.uniform(np.radians(-24.9), np.radians(2.0), n)
    r = rng.uniform(3.0, 80.0, n)
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el),
                    rng.uniform(0.0, 1.0, n)], axis=1).astype(np.float32)
    pts.tofile(path)


def _f_lights_json(path: Path) -> None:   # two street lamps, camera frame (x right, y down)
    path.write_text(json.dumps([{"position_m": [-4.0, -5.0, 18.0], "intensity_cd": 8000},
                                {"position_m": [4.0, -5.0, 35.0], "intensity_cd": 8000}]))


def _f_judgements_json(path: Path) -> None:
    """The ranking page's download for docs/estimate.md's renders (street_mor<M>.png): the
    foggier image (lower MOR) chosen, one pair left undecided."""
    mors = (40, 80, 150, 300, 600)
    items = []
    for i, a in enumerate(mors):
        for b in mors[i + 1:]:
            left, right = (f"street_mor{a}.png", f"street_mor{b}.png")[:: 1 if (a + b) % 3 else -1]
            choice = "cant_tell" if (a, b) == (300, 600) else ("left" if left.endswith(f"mor{a}.png")
                                                               else "right")
            items.append({"trial": len(items), "left": left, "right": right, "choice": choice,
                          "rt_ms": 900 + 10 * len(items)})
    path.write_text(json.dumps({"format": "fogsim-judgements", "judgements": items}))


def _f_smoke_nvdb(path: Path) -> None:   # a Y-up NanoVDB grid in centimetres (Houdini's)
    from fogsim import Fog
    from fogsim.io.vdb import write_nanovdb_field
    from fogsim.physics import fbm_banks

    field = fbm_banks(Fog.from_mor(60.0), np.random.default_rng(0), extent_m=40.0, top_m=10.0,
                      shape=(8, 16, 16))
    write_nanovdb_field(field, path, up_axis="y", scale_m=0.01)


#: file name used by a page -> writer; written only into the directory of a page that names it
FILES: dict[str, Callable[[Path], None]] = {
    "left.png": _f_left_png,
    "depth.npy": _f_depth_npy,
    "camera.json": _f_camera_json,
    "transmittance.png": _f_transmittance_png,
    "000000.bin": _f_kitti_bin,
    "lights.json": _f_lights_json,
    "judgements.json": _f_judgements_json,
    "smoke.nvdb": _f_smoke_nvdb,
}


# ---------------------------------------------------------------------------------------------
# Running the Python blocks
# ---------------------------------------------------------------------------------------------
def _imports(code: str) -> set[str]:
    try:
        tree = ast.parse(code)
    except SyntaxError:
        return set()
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)  # from fogsim import torch
    return names


def missing_extras(code: str) -> list[str]:
    """Import names of the optional extras a block needs that are not installed."""
    missing: list[str] = []
    for name in sorted(_imports(code)):
        root = name.split(".")[0]
        needs: tuple[str, ...] = ()
        if root == "fogsim":
            for prefix, extra in EXTRAS.items():
                if name == prefix or name.startswith(prefix + "."):
                    needs = extra
        elif importlib.util.find_spec(root) is None:
            needs = (root,)
        missing += [n for n in needs if n not in missing and importlib.util.find_spec(n) is None]
    return missing


def _extra_reason(missing: list[str]) -> str:
    extras = sorted({PIP_EXTRA[m] for m in missing if m in PIP_EXTRA})
    how = f"; pip install 'fogsim[{','.join(extras)}]'" if extras else ""
    return f"needs {', '.join(missing)} (not installed{how})"


@dataclass
class Session:
    """One page's namespace and directory, and how far its blocks have run."""
    workdir: Path
    ns: dict[str, Any]
    done: int = 0                    # blocks of the chain run so far
    broken: str | None = None        # why the chain cannot go on


_SESSIONS: dict[tuple[str, int], Session] = {}
PY_BLOCKS = python_blocks()


def _chain(block: Block) -> list[Block]:
    """The blocks of ``block``'s session up to and including it (from the last ``fresh``)."""
    page = [b for b in PY_BLOCKS if b.page == block.page]
    k = page.index(block)
    start = max([i for i in range(k + 1) if page[i].marker("fresh") is not None], default=0)
    return page[start:k + 1]


def _new_session(chain: list[Block], tmp_path_factory) -> Session:
    from fogsim.errors import FogsimDependencyError

    workdir = tmp_path_factory.mktemp(re.sub(r"\W", "_", chain[0].id))
    page_text = "\n".join(b.code for b in PY_BLOCKS if b.page == chain[0].page)
    for name, writer in FILES.items():
        if re.search(r"[\"']" + re.escape(name) + r"[\"']", page_text):
            try:
                writer(workdir / name)
            except (ImportError, FogsimDependencyError):   # its block is skipped for the extra
                pass
    return Session(workdir, {"__name__": "__docs_example__"})


def _missing(block: Block) -> str | None:
    missing = missing_extras(block.code)
    return _extra_reason(missing) if missing else None


def _exec(block: Block, session: Session) -> None:
    from fogsim.errors import FogsimDependencyError

    code = compile(block.code, f"<{block.id}>", "exec")
    cwd = os.getcwd()
    os.chdir(session.workdir)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")    # the libraries' own notes are not under test
            # ... but a deprecated spelling in an example is (fogsim deprecates with FutureWarning)
            warnings.filterwarnings("error", category=FutureWarning)
            warnings.filterwarnings("error", category=DeprecationWarning, module="__docs_example__")
            exec(code, session.ns)
    except FogsimDependencyError as exc:
        session.broken = f"{block.id} needs an optional dependency"
        pytest.skip(f"needs an optional dependency: {' '.join(str(exc).split())}")
    finally:
        os.chdir(cwd)


def _catch_up(chain: list[Block], session: Session) -> None:
    """Run the blocks of the session before the last of ``chain`` that have not run yet."""
    while not session.broken and session.done < len(chain) - 1:
        prev = chain[session.done]
        if prev.marker("skip") is not None:       # not run here; the page goes on without it
            session.done += 1
            continue
        why = _missing(prev) or (f"xfail: {prev.marker('xfail')}"
                                 if prev.marker("xfail") is not None else None)
        if why:
            session.broken = f"{prev.id} is not run ({why})"
            return
        try:
            _exec(prev, session)
        except pytest.skip.Exception:
            return
        except BaseException as exc:   # noqa: BLE001 - the earlier block's own test reports it
            session.broken = f"{prev.id} failed ({type(exc).__name__})"
            return
        session.done += 1


@pytest.mark.parametrize(
    "block",
    [pytest.param(b, id=b.id, marks=[pytest.mark.xfail(strict=True, reason=b.marker("xfail"))]
                  if b.marker("xfail") is not None else [])
     for b in PY_BLOCKS])
def test_python_block(block: Block, tmp_path_factory, monkeypatch):
    reason = block.marker("skip")
    if reason is not None:
        pytest.skip(reason)
    chain = _chain(block)
    key = (chain[0].page, chain[0].line)
    session = _SESSIONS.get(key)
    if session is None or session.done > len(chain) - 1:   # a rerun: start the page afresh
        session = _SESSIONS[key] = _new_session(chain, tmp_path_factory)
    monkeypatch.chdir(session.workdir)
    _catch_up(chain, session)   # nothing to do when the page's tests run in order
    if session.broken:
        pytest.skip(f"an earlier block of this page did not run: {session.broken}")
    reason = _missing(block)
    if reason:
        session.broken = f"{block.id} is not run ({reason})"
        pytest.skip(reason)
    try:
        _exec(block, session)
    except pytest.skip.Exception:
        raise
    except BaseException:
        session.broken = f"{block.id} failed"
        raise
    session.done += 1


# ---------------------------------------------------------------------------------------------
# Command lines
# ---------------------------------------------------------------------------------------------
@dataclass
class CommandLine:
    page: str
    line: int
    text: str                        # the fogsim command line as written (continuations joined)
    inline: bool                     # from an inline code span: may name only part of a call
    n: int = 1                       # the n-th command line of this page line

    @property
    def id(self) -> str:
        return f"{self.page}:L{self.line}" + (f"#{self.n}" if self.n > 1 else "")


START = re.compile(r"^(?:\$\s+)?fogsim\s")


def _shell_lines(block: Block) -> list[tuple[int, str]]:
    """(line, command) for each fogsim command of a shell block, continuations joined."""
    lines = block.code.splitlines()
    out: list[tuple[int, str]] = []
    i = 0
    while i < len(lines):
        raw = lines[i]
        if not START.match(raw.strip()) or raw[:1].isspace():
            i += 1
            continue
        first = i
        text = raw.rstrip()
        while True:
            if text.endswith("\\"):
                text = text[:-1].rstrip() + " "
            elif i + 1 < len(lines) and lines[i + 1][:1].isspace() and lines[i + 1].strip()[:1] == "[":
                text += " "                          # a usage synopsis' next line of [options]
            else:
                break
            i += 1
            if i >= len(lines):
                break
            text += lines[i].strip()
        out.append((block.line + 1 + first, re.sub(r"^\$\s+", "", text.strip())))
        i += 1
    return out


def _inline_spans(page: Path) -> list[tuple[int, str]]:
    """(line, text) of inline code spans outside fenced blocks that hold a fogsim command."""
    lines = page.read_text(encoding="utf-8").splitlines()
    out: list[tuple[int, str]] = []
    fenced: str | None = None
    for n, line in enumerate(lines, 1):
        m = FENCE_OPEN.match(line)
        if fenced is None and m:
            fenced = m.group(2)
            continue
        if fenced is not None:
            if re.match(r"^\s*" + fenced + r"`*\s*$", line):
                fenced = None
            continue
        for s in re.finditer(r"(?<!`)`([^`]+)`(?!`)", line):
            span = s.group(1).strip()
            for cmd in re.findall(r"\$\((fogsim\s[^)]*)\)", span):   # eval "$(fogsim ...)"
                out.append((n, cmd))
            if START.match(span):
                out.append((n, re.sub(r"^\$\s+", "", span)))
    return out


def command_lines() -> list[CommandLine]:
    out: list[CommandLine] = []
    for page in PAGES:
        rel = _rel(page)
        found = [(n, t, False) for b in fenced_blocks(page) if b.lang in SHELL_LANGS
                 for n, t in _shell_lines(b)]
        found += [(n, t, True) for n, t in _inline_spans(page)]
        seen: dict[int, int] = {}
        for n, text, inline in sorted(found, key=lambda x: x[0]):
            if not [t for t in fogsim_argv(text) if t != "..."]:
                continue                     # `fogsim ... | jq`: no command named
            seen[n] = seen.get(n, 0) + 1
            out.append(CommandLine(rel, n, text, inline, seen[n]))
    return out


SHELL_OPS = {"|", "||", "&&", "&", ";", ">", ">>", "<", "2>", "2>>", "&>", "|&", "(", ")", "$("}


def fogsim_argv(text: str) -> list[str]:
    """The arguments after ``fogsim`` of a command line, up to the first shell operator."""
    text = re.sub(r"(?<=\S)\|(?=\S)", "\x00", text)   # a|b of a usage synopsis: no pipe
    lex = shlex.shlex(text, posix=True, punctuation_chars="|&;<>")
    lex.whitespace_split = True
    lex.commenters = "#"
    tokens = list(lex)
    for i, tok in enumerate(tokens):
        if tok in SHELL_OPS or set(tok) <= set("|&;<>"):
            if tok.startswith(">") or tok.startswith("<"):
                if i > 0 and tokens[i - 1] in ("1", "2"):   # 2> err.txt: the fd is no argument
                    i -= 1
            tokens = tokens[:i]
            break
    assert tokens and tokens[0] == "fogsim", text
    return [t.replace("\x00", "|") for t in tokens[1:]]


def synopsis_variants(argv: list[str]) -> list[list[str]]:
    """A usage synopsis expanded: brackets dropped; each ``a|b`` alternative in turn."""
    toks = [t.replace("[", "").replace("]", "") for t in argv]
    toks = [t for t in toks if t]
    alts = [(i, t.split("|")) for i, t in enumerate(toks) if "|" in t and t != "|"]
    base = [t.split("|")[0] if "|" in t else t for t in toks]
    variants = [base]
    for i, options in alts:
        for o in options[1:]:
            v = list(base)
            v[i] = o
            variants.append(v)
    return variants


PLACEHOLDER = re.compile(r"^(?:[A-Z][A-Z0-9_]*(?:\.[A-Za-z0-9]+)?|<[^>]+>)$")


class _ParseError(Exception):
    pass


def _parse(parser, argv: list[str]):
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            return parser.parse_args(argv)
    except SystemExit as exc:
        if exc.code in (0, None):     # --help, --version
            return None
        raise _ParseError(err.getvalue().strip() or f"exit {exc.code}") from None


def check_argv(parser, argv: list[str], partial: bool) -> list[str]:
    """Parse ``argv``; returns the notes (placeholders supplied or dropped) or raises."""
    notes: list[str] = []
    tried: set[tuple[int, str]] = set()
    argv = list(argv)
    for _ in range(20):
        try:
            args = _parse(parser, argv)
        except _ParseError as exc:
            msg = str(exc)
            m = re.search(r"argument (\S+?)(?:/\S+)?: .*?'([^']*)'", msg)
            if m and PLACEHOLDER.match(m.group(2)) and "invalid choice" not in msg:
                # --workers N: first a value most types take, then without the option
                opt, val = m.group(1), m.group(2)
                at = [i for i, t in enumerate(argv) if i > 0 and (t == val or t.endswith("=" + val))]
                if at:
                    i = at[0]
                    if (i, val) not in tried:
                        tried.add((i, val))
                        argv[i] = argv[i][: len(argv[i]) - len(val)] + "1"
                        tried.add((i, "1"))
                        notes.append(f"placeholder {opt} {val} -> 1")
                    elif argv[i] == "1" or argv[i].endswith("=1"):
                        del argv[i - (0 if "=" in argv[i] else 1):i + 1]
                        notes.append(f"placeholder {opt} {val} dropped")
                    continue
            m = re.search(r"argument (\S+?)(?:/\S+)?: expected (?:one|at least one) argument", msg)
            if partial and m:                                  # `fogsim estimate --folder`
                opt = m.group(1)
                at = [i for i, t in enumerate(argv) if t in opt.split("/")]
                if at and (at[0] + 1 == len(argv) or argv[at[0] + 1].startswith("-")):
                    argv.insert(at[0] + 1, "X")
                    notes.append(f"partial: supplied a value for {opt}")
                    continue
            m = re.search(r"the following arguments are required: (.*?)(?: \(see |$)", msg)
            m2 = re.search(r"one of the arguments (.*?) is required", msg)
            if partial and (m or m2):
                names = [n.strip() for n in (m.group(1).split(",") if m else [m2.group(1).split()[0]])]
                for name in names:
                    if name.startswith("-"):
                        argv += [name.split("/")[0], "1"]   # a value most types take
                    else:
                        argv.insert(1 if argv and not argv[0].startswith("-") else 0, name.upper())
                notes.append(f"partial: supplied {', '.join(names)}")
                continue
            raise
        if args is not None:
            dep = list(getattr(args, "deprecations", []) or [])
            if dep:
                raise _ParseError("deprecated spelling: " + "; ".join(dep))
        return notes
    raise _ParseError("could not complete the partial command line")


CMD_LINES = command_lines()


@pytest.fixture(scope="module")
def fogsim_parser():
    from fogsim.cli.main import build_parser

    return build_parser()


@pytest.mark.parametrize("cmd", [pytest.param(c, id=c.id) for c in CMD_LINES])
def test_command_line(cmd: CommandLine, fogsim_parser):
    argv = fogsim_argv(cmd.text)
    partial = cmd.inline or "..." in argv
    argv = [t for t in argv if t != "..."]
    for variant in synopsis_variants(argv):
        try:
            check_argv(fogsim_parser, variant, partial)
        except _ParseError as exc:
            pytest.fail(f"{cmd.id}: the fogsim parser refuses\n  {cmd.text}\n"
                        f"  (as parsed: fogsim {shlex.join(variant)})\n  {exc}", pytrace=False)


# ---------------------------------------------------------------------------------------------
# The extraction itself
# ---------------------------------------------------------------------------------------------
def test_extraction_finds_the_examples():
    assert len(PY_BLOCKS) >= 30 and len(CMD_LINES) >= 80
    assert len({b.id for b in PY_BLOCKS}) == len(PY_BLOCKS)
    assert len({c.id for c in CMD_LINES}) == len(CMD_LINES)


def test_extraction_rules(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(textwrap.dedent("""\
        Run `fogsim image --night` or `eval "$(fogsim completion zsh)"`.

        <!-- docs-test: skip (needs data) -->
        ```python
        x = 1
        ```

        ```bash
        $ fogsim lidar a.bin --mor 50 \\
            -o b.bin | head   # a comment
        fogsim render --scenes N [--fog homogeneous|height] \\
              [--seed S] -o OUT
        ```
        """))
    blocks = fenced_blocks(page)
    assert blocks[0].marker("skip") == "needs data" and blocks[0].line == 4
    assert _shell_lines(blocks[1]) == [(9, "fogsim lidar a.bin --mor 50 -o b.bin | head   # a comment"),
                                       (11, "fogsim render --scenes N [--fog homogeneous|height] "
                                            "[--seed S] -o OUT")]
    assert [t for _, t in _inline_spans(page)] == ["fogsim image --night", "fogsim completion zsh"]
    assert fogsim_argv("fogsim lidar a.bin -o b.bin | head") == ["lidar", "a.bin", "-o", "b.bin"]
    assert fogsim_argv("fogsim completion bash > x") == ["completion", "bash"]
    assert fogsim_argv("fogsim view 2> err.txt") == ["view"]
    assert fogsim_argv("fogsim render --fog a|b -o x | jq") == ["render", "--fog", "a|b", "-o", "x"]
    assert synopsis_variants(["render", "[--fog", "a|b]", "-o", "OUT"]) == [
        ["render", "--fog", "a", "-o", "OUT"], ["render", "--fog", "b", "-o", "OUT"]]
    assert missing_extras("import fogsim_missing_extra_xyz\n") == ["fogsim_missing_extra_xyz"]
    assert missing_extras("from fogsim.physics import Fog\n") == []


def test_a_deprecated_spelling_fails(tmp_path):
    block = Block("p.md", 1, "python", "from fogsim.image.compose import normalize_mode\n"
                  "normalize_mode('linear')\n")
    with pytest.raises(FutureWarning, match="deprecated"):
        _exec(block, Session(tmp_path, {"__name__": "__docs_example__"}))


@pytest.mark.parametrize("argv, partial, refused", [
    (["image", "--night"], True, None),                        # inline: IMAGE supplied
    (["estimate", "--folder"], True, None),                    # inline: a value supplied
    (["render", "--scenes", "N", "-o", "OUT"], False, None),   # a placeholder for a typed option
    (["image", "--nite"], True, "unrecognized arguments: --nite"),
    (["lidar", "a.bin", "--mode", "WAVEFORM", "-o", "b.bin"], False, "invalid choice: 'WAVEFORM'"),
    (["imag", "x.png"], True, "invalid choice: 'imag'"),
    (["estimate", "x.png", "--method", "cnnn"], True, "invalid choice: 'cnnn'"),
    (["lidar", "a.bin", "--mor", "fifty", "-o", "b.bin"], False, "--mor must be a number"),
    (["image", "x.png", "--mor", "150"], False, "required: -o"),   # a full line must be complete
    (["lidar", "a.bin", "--alpha", "0.06", "-o", "b.bin"], False, "deprecated"),
])
def test_parse_rules(fogsim_parser, argv, partial, refused):
    if refused is None:
        check_argv(fogsim_parser, argv, partial)
    else:
        with pytest.raises(_ParseError, match=re.escape(refused)):
            check_argv(fogsim_parser, argv, partial)


def test_pip_extras_named_in_the_docs_exist():
    """``pip install "fogsim[a,b]"`` in the docs names extras that fogsim declares."""
    declared = set(importlib.metadata.metadata("fogsim").get_all("Provides-Extra") or [])
    bad = []
    for page in PAGES:
        for n, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            for group in re.findall(r"fogsim\[([A-Za-z0-9_,.-]+)\]", line):
                bad += [f"{_rel(page)}:L{n}: {e}" for e in group.split(",") if e not in declared]
    assert not bad, f"extras not declared in pyproject.toml ({sorted(declared)}):\n" + "\n".join(bad)
