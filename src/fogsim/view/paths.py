"""Files under the served root only: every path a request names is resolved and checked.

A request names files by a path relative to the root given to ``fogsim view``. The path is
refused (:class:`PathRefused`, HTTP 403) when it is absolute, holds a NUL byte or a backslash,
or resolves -- after ``..`` segments and symbolic links -- to a place outside the root; a path
inside the root that does not exist is :class:`PathMissing` (HTTP 404).
"""

from __future__ import annotations

import os
from pathlib import Path

from fogsim.errors import FogsimInputError

#: Folders never listed (version control, caches, virtual environments).
SKIP_DIRS = frozenset({".git", ".hg", ".svn", "__pycache__", ".venv", "venv", "node_modules",
                       ".mypy_cache", ".pytest_cache", ".tox"})
#: At most this many files are indexed under a root (a huge tree is cut, with a note).
MAX_INDEXED_FILES = 200_000


class PathRefused(FogsimInputError):
    """A request path that leaves the served root (HTTP 403)."""


class PathMissing(FogsimInputError):
    """A request path inside the root that names no file (HTTP 404)."""


def resolve_under(root: Path, rel: str, what: str = "path", *, must_exist: bool = True,
                  kind: str = "file") -> Path:
    """The file ``root / rel``, resolved, if it lies inside ``root``.

    Parameters
    ----------
    root : Path
        The served root, already resolved (:func:`os.path.realpath`).
    rel : str
        The request's path, relative to the root (``/`` separators).
    what : str
        The parameter's name, for the error message.
    must_exist : bool
        Refuse (404) a path that does not exist.
    kind : {'file', 'dir', 'any'}
        What the path must be.

    Raises
    ------
    PathRefused
        Absolute paths, NUL bytes, backslashes, and paths that resolve outside the root
        (``..`` segments, symbolic links that point out).
    PathMissing
        Nothing (of the expected kind) at that path.
    """
    if not isinstance(rel, str) or rel == "":
        raise PathMissing(f"{what}: expected a path relative to the served folder")
    shown = _shown(rel)
    if "\x00" in rel or "\\" in rel or rel.startswith("/") or os.path.isabs(rel) or ":" in rel[:3]:
        raise PathRefused(f"{what} {shown}: only paths relative to the served folder are served")
    try:
        p = Path(os.path.realpath(root / rel))
        inside = p == root or root in p.parents
        ok = inside and (not must_exist or {"file": p.is_file, "dir": p.is_dir, "any": p.exists}[kind]())
    except (OSError, ValueError) as exc:  # a name too long, a symbolic link loop, ...: no file
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else type(exc).__name__
        raise PathMissing(f"{what} {shown}: no such file in the served folder ({reason})") from None
    if not inside:
        raise PathRefused(f"{what} {shown}: outside the served folder")
    parts = Path(os.path.relpath(p, root)).parts if p != root else ()
    if any(s.startswith(".") or s in SKIP_DIRS for s in parts):  # as the index: .git, .env, ...
        raise PathRefused(f"{what} {shown}: hidden files and folders ({', '.join(sorted(SKIP_DIRS)[:3])}, "
                          "dot-files, ...) are not served")
    if not ok:
        raise PathMissing(f"{what} {shown}: no such {'folder' if kind == 'dir' else 'file'} "
                          "in the served folder")
    return p


def _shown(rel: str, limit: int = 200) -> str:
    """``rel`` quoted for an error message, cut to ``limit`` characters (a request may be huge)."""
    return repr(rel) if len(rel) <= limit else f"{rel[:limit]!r}... ({len(rel)} characters)"


def relative_to_root(root: Path, path: Path) -> str:
    """``path`` (inside ``root``) as a ``/``-separated relative path."""
    return Path(os.path.relpath(path, root)).as_posix()


class FileIndex:
    """The regular files under a root (no symbolic links followed out, hidden folders and
    :data:`SKIP_DIRS` skipped), as sorted relative paths; rebuilt by :meth:`refresh`."""

    def __init__(self, root: Path, max_files: int = MAX_INDEXED_FILES) -> None:
        self.root = root
        self.max_files = max_files
        self.files: list[str] = []
        self.truncated = False
        self._built = False

    def refresh(self) -> FileIndex:
        files: list[str] = []
        truncated = False
        for dirpath, dirnames, filenames in os.walk(self.root, followlinks=False):
            dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS and not d.startswith("."))
            for name in sorted(filenames):
                full = Path(dirpath) / name
                if name.startswith(".") or full.is_symlink() or not full.is_file():
                    continue
                files.append(relative_to_root(self.root, full))
                if len(files) >= self.max_files:
                    truncated = True
                    break
            if truncated:
                break
        self.files, self.truncated, self._built = sorted(files), truncated, True
        return self

    def all(self) -> list[str]:
        if not self._built:
            self.refresh()
        return self.files

    def with_suffix(self, suffixes: tuple[str, ...]) -> list[str]:
        return [f for f in self.all() if f.lower().endswith(suffixes)]
