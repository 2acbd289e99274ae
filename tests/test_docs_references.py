"""Citations of the docs resolve, and nothing cites material outside the repository.

Code comments, docstrings and docs cite equations and conventions as ``docs/<page>.md#<anchor>``
(docs/physics.md, docs/reference_algorithms.md); every cited page must exist and every anchor
must be one of its headings' GitHub anchors. Specifications outside the repository
(``../shared/spec``) are never cited: what the code relies on is written down in docs/.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
SCANNED = ["src", "tests", "bench", "docs", "examples", "scripts", "README.md", "CHANGELOG.md"]

CITE = re.compile(r"docs/([A-Za-z0-9_\-]+)\.md(?:#([A-Za-z0-9_\-]+))?")
MD_LINK = re.compile(r"\]\(([A-Za-z0-9_\-]+)\.md(?:#([A-Za-z0-9_\-]+))?\)")  # relative, inside docs/
OUTSIDE = re.compile("|".join([
    r"/spec/", r"shared/spec", r"\bspec\s+sec(?:tion|\.)", r"\bspec\s*§", r"physics\s+spec",
    r"image-fog-reference", r"lidar-fog-reference", r"physics\.md\s+(?:section|§)", r"data\s+README",
]))
#: Files still citing the specifications, being reworded by their owner (see docs/physics.md and
#: docs/reference_algorithms.md for the targets). Remove a file here once it is clean.
PENDING: set[str] = set()


def _files() -> list[Path]:
    out: list[Path] = []
    for name in SCANNED:
        p = REPO / name
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            out += [f for f in sorted(p.rglob("*")) if f.suffix in (".py", ".md", ".toml", ".txt")
                    and "__pycache__" not in f.parts and f.is_file()]
    return out


def github_anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives the headings of a Markdown page (code blocks skipped)."""
    anchors: set[str] = set()
    seen: dict[str, int] = {}
    fenced = False
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def test_anchor_rule():
    md = "# Top\n```\n# not a heading\n```\n## Z-depth and ray distance\n### `fogsim render`\n## Top\n"
    assert github_anchors(md) == {"top", "z-depth-and-ray-distance", "fogsim-render", "top-1"}


def test_every_cited_page_and_anchor_exists():
    pages = {p.stem: github_anchors(p.read_text(encoding="utf-8")) for p in DOCS.glob("*.md")}
    bad = []
    for f in _files():
        text = f.read_text(encoding="utf-8", errors="replace")
        cites = [(m, CITE) for m in CITE.finditer(text)]
        if f.parent == DOCS:
            cites += [(m, MD_LINK) for m in MD_LINK.finditer(text)]
        for m, _ in cites:
            page, anchor = m.group(1), m.group(2)
            line = text.count("\n", 0, m.start()) + 1
            where = f"{f.relative_to(REPO)}:{line}"
            if page not in pages:
                bad.append(f"{where}: docs/{page}.md does not exist")
            elif anchor and anchor not in pages[page]:
                bad.append(f"{where}: docs/{page}.md has no heading with anchor #{anchor}")
    assert not bad, "\n".join(bad)


def test_nothing_cites_outside_the_repository():
    me = Path(__file__).resolve()
    found: dict[str, list[str]] = {}
    for f in _files():
        if f.resolve() == me:
            continue
        text = f.read_text(encoding="utf-8", errors="replace")
        hits = [f"{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}" for m in OUTSIDE.finditer(text)]
        if hits:
            found[str(f.relative_to(REPO))] = hits
    new = {k: v for k, v in found.items() if k not in PENDING}
    assert not new, "cite docs/physics.md or docs/reference_algorithms.md instead:\n" + "\n".join(
        f"{k}:{h}" for k, v in new.items() for h in v)
    clean = sorted(PENDING - set(found))
    if clean:
        warnings.warn(f"no longer cite the specifications; remove from PENDING: {clean}", stacklevel=1)


@pytest.mark.parametrize("page", ["physics", "reference_algorithms"])
def test_equation_pages_link_only_to_existing_pages(page):
    text = (DOCS / f"{page}.md").read_text(encoding="utf-8")
    assert "../shared" not in text and "/spec/" not in text
