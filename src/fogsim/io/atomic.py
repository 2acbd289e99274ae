"""Safe file output: atomic, all-or-nothing per call, never over an input, with the umask applied.

Every fogsim writer goes through :func:`atomic_path`. It yields a temporary path next to the
target; the writer fills it; then

* outside a transaction the temporary file is renamed over the target at once (atomic: either the
  complete file exists under its final name or nothing does);
* inside :func:`all_or_nothing` (every CLI call, every dataset frame) the rename is deferred until
  the whole call has succeeded; if anything fails, every temporary file of the call is removed and
  no output of the call appears.

Guarantees (docs/reliability.md):

* a special target (``/dev/null``, a FIFO, a character device) is written into directly, never
  replaced by a regular file;
* outputs get mode ``0o666 & ~umask`` like any file the user creates (``mkstemp``'s 0600 is not
  kept);
* an output that resolves to a protected input of the same call (:func:`protect_inputs`), or that
  another output of the same call already claims, is refused with a one-line
  :class:`~fogsim.errors.FogsimInputError` before anything is written;
* temporary names are ``.<name>.fogsim-<host>-<pid>-<random>.tmp<suffix>``, so that a resumed run
  can remove the leftovers of a killed one (:func:`remove_stale_temporaries`) without touching
  those of a run still alive. ``<host>`` is the start of the host name and a hash of all of it
  (:func:`host_tag`), so two hosts never share one (pods of one Kubernetes deployment differ
  only at the end of their names). Where ``<name>`` would make the temporary name longer than
  the file system allows (``NAME_MAX``, 255 bytes on most), its end is cut, never the rest; a
  target name that is itself too long is refused naming it (:func:`check_name_length`).
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import hashlib
import os
import re
import shutil
import socket
import stat
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from fogsim.errors import FogsimInputError


def host_tag(hostname: str) -> str:
    """The ``<host>`` of fogsim's temporary names: the first 16 characters of ``hostname`` (each
    character outside ``[A-Za-z0-9_]`` as ``_``), ``_``, and 12 hex digits of the BLAKE2b digest of
    the whole name, so that two hosts share a tag only if 48-bit digests collide (pods of one
    Kubernetes deployment, ``workers-5f7b9c8d4-abcde`` and ``...-fghij``, differ only at the end)."""
    readable = re.sub(r"[^A-Za-z0-9_]", "_", hostname)[:16] or "host"
    digest = hashlib.blake2b(hostname.encode("utf-8", "surrogateescape"), digest_size=6).hexdigest()
    return f"{readable}_{digest}"


_HOSTNAME = socket.gethostname()
_HOST = host_tag(_HOSTNAME)
#: The tag fogsim wrote before it hashed the host name: the name cut to 32 characters. A
#: temporary file of this host carrying it is judged by its pid as before, but only where the
#: name was not cut (a cut name may be another host's too; those files wait for the age rule).
_LEGACY_HOST = re.sub(r"[^A-Za-z0-9_]", "_", _HOSTNAME)[:32] or "host"
_LEGACY_HOST_EXACT = len(_HOSTNAME) <= 32
#: Characters of the random part ``tempfile.mkstemp`` puts between prefix and suffix.
_RANDOM_CHARS = 8
_TMP_RE = re.compile(r"^\.(?P<name>.+)\.fogsim-(?P<host>[A-Za-z0-9_]+)-(?P<pid>\d+)-[^.]*\.tmp(\.[^.]*)?$")


def current_umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux ``/proc``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _is_special(p: Path) -> bool:
    """True for an existing target that is not a regular file or a directory (FIFO, device, socket)."""
    try:
        mode = os.stat(p).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


class Transaction:
    """The outputs of one call (see :func:`all_or_nothing`)."""

    def __init__(self) -> None:
        self.pending: list[tuple[Path, Path, bool]] = []  # (tmp, final, special)
        self.claimed: dict[str, Path] = {}
        self.inputs: list[tuple[Path, str]] = []
        self.areas: list[str] = []  # resolved input folders no output may resolve inside
        self.created_dirs: list[Path] = []
        self.written: set[str] = set()
        self.removals: list[Path] = []  # files to delete once the outputs are in place

    # -- checks ------------------------------------------------------------------------
    def protect(self, path: str | os.PathLike[str], what: str = "input") -> None:
        self.inputs.append((Path(path), what))

    def protect_area(self, folder: str | os.PathLike[str]) -> None:
        """Refuse every output that resolves to ``folder`` or inside it (an input tree)."""
        self.areas.append(os.path.realpath(folder))

    def check(self, final: Path, param: str | None = None) -> None:
        """Refuse ``final`` if it is an input, lies inside a protected input folder (through a
        symlinked output folder) or is already an output of this call."""
        name = f"{param} {final}" if param else str(final)
        if self.areas:
            _refuse_inside(final, os.path.realpath(final.parent), self.areas)
        for inp, what in self.inputs:
            same = os.path.realpath(inp) == os.path.realpath(final) or (
                inp.exists() and final.exists() and _same_file(inp, final))
            if same:
                raise FogsimInputError(f"{name}: this output is also the {what} {inp} of the same "
                                       "call; refusing to overwrite an input")
        key = os.path.realpath(final)
        if key in self.claimed:
            raise FogsimInputError(f"{name}: two outputs of the same call resolve to this file "
                                   f"(names collide, e.g. two densities that format alike); "
                                   "make the names unique")
        self.claimed[key] = final

    # -- commit / abort ----------------------------------------------------------------
    def commit(self) -> None:
        try:
            while self.pending:
                tmp, final, special = self.pending[0]
                _finish(tmp, final, special)
                self.pending.pop(0)
        except BaseException:
            self.abort()  # e.g. a full disk while renaming: remove what is left
            raise
        for p in self.removals:  # only now: a failed call removes nothing
            if os.path.realpath(p) not in self.written:
                with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                    p.unlink()
                    with contextlib.suppress(OSError):  # and its folder, if that is now empty
                        p.parent.rmdir()
        self.removals.clear()

    def abort(self) -> None:
        for tmp, _final, _special in self.pending:
            with contextlib.suppress(OSError):
                tmp.unlink()
        self.pending.clear()
        for d in reversed(self.created_dirs):  # folders this call created and left empty
            with contextlib.suppress(OSError):
                d.rmdir()


_TX: contextvars.ContextVar[Transaction | None] = contextvars.ContextVar("fogsim_tx", default=None)


@contextlib.contextmanager
def all_or_nothing(inputs: Iterable[tuple[str | os.PathLike[str], str]] = (),
                   areas: Iterable[str | os.PathLike[str]] = ()) -> Iterator[Transaction]:
    """Run a block whose outputs appear together at its end, or not at all.

    Parameters
    ----------
    inputs : iterable of (path, what)
        Files the block reads; an output that resolves to one of them is refused.
    areas : iterable of paths
        Input folders (a dataset's input roots); an output that resolves to one of them or
        inside one (a symlinked output folder pointing into the inputs) is refused.
    """
    tx = Transaction()
    for p, what in inputs:
        if p:
            tx.protect(p, what)
    for a in areas:
        if a:
            tx.protect_area(a)
    token = _TX.set(tx)
    try:
        yield tx
        _TX.reset(token)
        token = None
        tx.commit()
    except BaseException:
        tx.abort()
        raise
    finally:
        if token is not None:
            _TX.reset(token)


def protect_inputs(*paths: tuple[str | os.PathLike[str] | None, str]) -> None:
    """Add ``(path, what)`` inputs to the current transaction (no-op outside one)."""
    tx = _TX.get()
    if tx is not None:
        for p, what in paths:
            if p:
                tx.protect(p, what)


def check_output_folder(folder: str | os.PathLike[str], name: str) -> Path:
    """Refuse an output folder that cannot be one: its nearest existing ancestor is a file, or is
    not writable, or is named by an empty string (which would mean the current folder). Nothing
    is created. ``name`` starts the one-line error."""
    if isinstance(folder, str) and not folder.strip():
        raise FogsimInputError(f"{name}: expected a folder name, got an empty string (write '.' for "
                               "the current folder)")
    anc = Path(folder)
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if anc.exists() and not anc.is_dir():
        raise FogsimInputError(f"{name}: {anc} is a file, not a folder")
    if anc.exists() and not os.access(anc, os.W_OK | os.X_OK):
        raise FogsimInputError(f"{name}: folder {anc} is not writable")
    return Path(folder)


def _inside(real: str, areas: Iterable[str]) -> str | None:
    """The first of ``areas`` (resolved folders) that ``real`` (a resolved path) is or lies in."""
    for a in areas:
        if real == a or real.startswith(a.rstrip(os.sep) + os.sep):
            return a
    return None


def _refuse_inside(path: str | os.PathLike[str], real: str, areas: Iterable[str]) -> None:
    area = _inside(real, areas)
    if area is not None:
        where = "is" if real == area else "lies inside"
        shown = f"resolves to {real}, which " if os.path.normpath(os.path.abspath(path)) != real else ""
        raise FogsimInputError(f"{path}: output path {shown}{where} the input folder {area}; "
                               "refusing to write over inputs (a symlinked output folder?): remove "
                               "the link or choose another output folder")


def input_areas(roots: Iterable[str | os.PathLike[str] | None],
                files: Iterable[str | os.PathLike[str] | None] = ()) -> list[str]:
    """The resolved input folders of a dataset run: its input ``roots`` and the real folder of
    every input file in ``files`` (a symlinked sub-folder of an input tree points elsewhere).
    Each distinct folder is resolved once, so this is cheap for many files."""
    areas: dict[str, None] = {}
    for r in roots:
        if r:
            areas[os.path.realpath(r)] = None
    seen: set[str] = set()
    for f in files:
        if not f:
            continue
        d = os.path.dirname(os.fspath(f))
        if d not in seen:
            seen.add(d)
            areas[os.path.realpath(d)] = None
    return list(areas)


def check_outputs_outside_inputs(outputs: Iterable[str | os.PathLike[str]], areas: list[str],
                                 files: Iterable[str | os.PathLike[str]] = ()) -> None:
    """Refuse, before any work, an output whose folder resolves (through symlinks) to one of the
    input ``areas`` (:func:`input_areas`) or inside one, or an output file that is a link to one
    of the input ``files``: one line naming the output. Each distinct folder is resolved once."""
    checked: set[str] = set()
    links = []
    for o in outputs:
        o = os.fspath(o)
        d = os.path.dirname(o)
        if d not in checked:
            checked.add(d)
            _refuse_inside(d, os.path.realpath(d), areas)
        if os.path.islink(o):  # rare: only then are the inputs resolved
            links.append(o)
    if links:
        real_files = {os.path.realpath(f) for f in files if f}
        for o in links:
            if os.path.realpath(o) in real_files:
                raise FogsimInputError(f"{o}: this output is a link to the input "
                                       f"{os.path.realpath(o)}; refusing to write over inputs")


def check_not_a_folder_name(path: str | os.PathLike[str], param: str | None = None) -> None:
    """Refuse a file name given as a folder, ending in a path separator: ``Path`` drops it, so
    ``-o out/`` would silently become a file named ``out``."""
    seps = tuple(c for c in (os.sep, os.altsep) if c)
    if isinstance(path, str) and path.endswith(seps):
        raise FogsimInputError(f"{param + ' ' if param else ''}{path}: names a folder (ends in "
                               f"{path[-1]!r}); expected a file name")


def name_max(folder: str | os.PathLike[str]) -> int:
    """The longest file name, in bytes, the file system of ``folder`` (or of its nearest existing
    ancestor) allows: ``os.pathconf(folder, "PC_NAME_MAX")``, 255 where that cannot be asked."""
    d = Path(folder)
    while not os.path.isdir(d) and d != d.parent:  # isdir: False, not an error, for a too long name
        d = d.parent
    try:
        n = int(os.pathconf(d, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):  # no pathconf (Windows), or not answered
        return 255
    return n if n > 0 else 255


def _name_bytes(name: str) -> int:
    return len(os.fsencode(name))


def check_name_length(path: str | os.PathLike[str], param: str | None = None) -> None:
    """Refuse an output whose file name, or the name of one of its folders, is longer than the
    file system allows (:func:`name_max`), with one line that names it and the limit (the OS
    answers ``File name too long`` to any look at such a path, naming no part of it)."""
    final = Path(path)
    limit = name_max(final.parent)
    name = f"{param} {final}" if param else str(final)
    n = _name_bytes(final.name)
    if n > limit:
        raise FogsimInputError(f"{name}: the file name is {n} bytes long, over the {limit}-byte limit "
                               f"of the file system in {final.parent}; choose a shorter name")
    for part in final.parent.parts:
        n = _name_bytes(part)
        if n > limit and part not in (final.anchor, os.sep):
            raise FogsimInputError(f"{name}: the folder name {part[:24]}... is {n} bytes long, over "
                                   f"the {limit}-byte limit of the file system; choose a shorter name")


def _cut_to_bytes(text: str, limit: int) -> str:
    """The longest start of ``text`` that encodes (``os.fsencode``) to at most ``limit`` bytes,
    cut between characters, never inside one."""
    out, n = [], 0
    for ch in text:
        b = _name_bytes(ch)
        if n + b > limit:
            break
        out.append(ch)
        n += b
    return "".join(out)


def temporary_affixes(name: str, suffix: str, limit: int) -> tuple[str, str]:
    """The ``mkstemp`` prefix and suffix of the temporary file for an output named ``name``
    (``suffix`` its suffix) in a folder whose names may have ``limit`` bytes.

    The temporary name is ``.<name>.fogsim-<host>-<pid>-<random>.tmp<suffix>`` (the form
    :func:`remove_stale_temporaries` recognises). Where that would exceed ``limit`` bytes the
    end of ``<name>`` is cut (at least one character is kept; the random part keeps the names
    apart); where even that is too long (a suffix of some 200 bytes, which names no format) the
    suffix is left out too.
    """
    tail = f".fogsim-{_HOST}-{os.getpid()}-"
    for sfx in (f".tmp{suffix}", ".tmp"):
        room = limit - _name_bytes("." + tail + sfx) - _RANDOM_CHARS
        if _name_bytes(name) <= room:
            return f".{name}{tail}", sfx
        cut = _cut_to_bytes(name, room) if room > 0 else ""
        if cut:
            return f".{cut}{tail}", sfx
    return f".{name[:1]}{tail}", ".tmp"  # a file system of very short names: let the OS say so


def check_output_path(path: str | os.PathLike[str], param: str | None = None) -> Path:
    """Validate an output path before any work: not a directory, not an input, not claimed twice.

    Returns the path. Inside a transaction the path is claimed, so a later output of the same call
    that resolves to the same file is refused.
    """
    final = Path(path)
    name = f"{param} {final}" if param else str(final)
    if str(path) in ("", ".", "..") or final.name in ("", ".", ".."):
        raise FogsimInputError(f"{name}: expected a file name, got a folder")
    check_not_a_folder_name(path, param)
    check_name_length(final, param)  # first: the OS answers ENAMETOOLONG to any look at it
    if final.is_dir():
        raise FogsimInputError(f"{name}: is an existing folder; expected a file name")
    if not _is_special(final):
        check_output_folder(final.parent, name)
    tx = _TX.get()
    if tx is not None:
        tx.check(final, param)
    return final


def _mkdirs(folder: Path, tx: Transaction | None) -> None:
    missing = []
    d = folder
    while not d.exists() and d != d.parent:
        missing.append(d)
        d = d.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise FogsimInputError(f"{folder}: a file is in the way of this output folder") from None
    except OSError as exc:
        raise FogsimInputError(f"{folder}: cannot create the output folder ({exc.strerror})") from None
    if tx is not None:
        tx.created_dirs.extend(reversed(missing))


def remove_on_commit(path: str | os.PathLike[str]) -> None:
    """Delete ``path`` (an earlier run's output this call does not write again) when the current
    :func:`all_or_nothing` call succeeds; outside one, at once. A file this call writes is kept."""
    p = Path(path)
    tx = _TX.get()
    if tx is not None:
        tx.removals.append(p)
    else:
        with contextlib.suppress(FileNotFoundError, IsADirectoryError):
            p.unlink()


def make_output_folder(folder: str | os.PathLike[str]) -> Path:
    """Create ``folder`` (and its missing parents) for outputs; inside :func:`all_or_nothing` the
    folders it created are removed again if the call fails (when left empty)."""
    d = Path(folder)
    _mkdirs(d, _TX.get())
    return d


def fsync_enabled() -> bool:
    """Whether outputs are fsync'ed before their rename (default yes; ``FOGSIM_FSYNC=0`` turns it
    off, e.g. on a scratch filesystem where durability after a power loss does not matter)."""
    return os.environ.get("FOGSIM_FSYNC", "1").strip().lower() not in ("0", "false", "no", "off")


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _finish(tmp: Path, final: Path, special: bool) -> None:
    try:
        if special:  # copy into the FIFO / device, never replace it
            with open(tmp, "rb") as src, open(final, "wb") as dst:
                shutil.copyfileobj(src, dst)
            with contextlib.suppress(OSError):
                tmp.unlink()
        else:
            if fsync_enabled():  # the bytes reach the disk before the name does: after a power
                _fsync_file(tmp)  # loss the output is complete or absent, never empty
            os.replace(tmp, final)
    except OSError as exc:
        named = _write_error_naming(exc, final, tmp)
        if named is exc:
            raise
        raise named from exc


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path for ``path``; it becomes ``path`` when the write (or the call) succeeds.

    The temporary name keeps the suffix of ``path`` so that format-sniffing writers (OpenCV,
    numpy, matplotlib) pick the right format, and fits the file system's name limit
    (:func:`temporary_affixes`); a ``path`` whose own name is over that limit is refused
    (:func:`check_name_length`). On any exception the temporary file is removed.
    Inside :func:`all_or_nothing` the rename waits for the end of the transaction. A name ending
    in a path separator (``out.png/``) is refused (:func:`check_not_a_folder_name`).
    """
    check_not_a_folder_name(path)
    final = Path(path)
    check_name_length(final)
    tx = _TX.get()
    if tx is not None:
        key = os.path.realpath(final)
        if key in tx.written:
            raise FogsimInputError(f"{final}: two outputs of the same call resolve to this file "
                                   "(names collide); make the names unique")
        if key not in tx.claimed:
            check_output_path(final)
        tx.written.add(key)
    else:
        if final.is_dir():
            raise FogsimInputError(f"{final}: is an existing folder; expected a file name")
    special = _is_special(final)
    folder = Path(tempfile.gettempdir()) if special else final.parent
    if not special:
        _mkdirs(folder, tx)
    prefix, suffix = temporary_affixes(final.name, final.suffix, name_max(folder))
    try:
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    except OSError as exc:
        raise FogsimInputError(f"{final}: cannot write in {folder} ({exc.strerror})") from None
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
    finally:
        os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tx is not None:
            tx.pending.append((tmp_path, final, special))
        else:
            _finish(tmp_path, final, special)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        named = _write_error_naming(exc, final, tmp_path)
        if named is exc:
            raise
        raise named from exc
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host still runs. A zombie (killed, not yet reaped: a SIGKILLed
    cluster worker whose parent died too, in a container whose init does not reap) answers
    ``kill(pid, 0)`` but writes nothing more: dead (Linux ``/proc/<pid>/stat`` state Z or X)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X", "x")


def remove_stale_temporaries(root: str | os.PathLike[str], *, other_host_age_s: float = 86400.0) -> list[Path]:
    """Remove fogsim temporary files under ``root`` left by killed runs; return what was removed.

    A temporary file is stale when its process (named in the file name) is gone on this host, or,
    for a file written by another host (a cluster node), when it is older than
    ``other_host_age_s``. Files of live runs are left alone, so concurrent runs are safe. The
    host is told by its tag (:func:`host_tag`); a file named by an earlier fogsim, whose tag was
    the host name cut to 32 characters, counts as this host's only if this host's name is not
    longer than that (a cut name may be another host's: such a file waits for the age rule).
    """
    removed = []
    root = Path(root)
    if not root.is_dir():
        return removed
    now = time.time()
    for dirpath, _dirs, files in os.walk(root):
        for fn in files:
            m = _TMP_RE.match(fn)
            if not m:
                continue
            p = Path(dirpath) / fn
            host = m["host"]
            if host == _HOST or (host == _LEGACY_HOST and _LEGACY_HOST_EXACT):
                stale = not _pid_alive(int(m["pid"]))
            else:
                try:
                    stale = now - p.stat().st_mtime > other_host_age_s
                except OSError:
                    continue
            if stale:
                with contextlib.suppress(OSError):
                    p.unlink()
                    removed.append(p)
    return removed


#: numpy's message for a short write (``tofile``/``save`` on a full disk): no errno, no name.
_SHORT_WRITE = re.compile(r"^\d+ requested and \d+ written$")


def _write_error_naming(exc: OSError, final: Path, tmp: Path) -> OSError:
    """The OSError of a failed write, naming the output file (not its temporary) and saying
    "No space left on device" for the short writes and wrapped errno-28 messages that writers
    (numpy, pyarrow) raise without an errno or a file name. Other errors that already name a
    file other than the temporary pass unchanged."""
    text = str(exc)
    full = (exc.errno in (errno.ENOSPC, errno.EDQUOT) or bool(_SHORT_WRITE.match(text.strip()))
            or "No space left on device" in text or "[errno 28]" in text.lower())
    if full:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(final))
    if exc.filename in (None, str(tmp), tmp):
        return OSError(exc.errno, exc.strerror or text, str(final)) if exc.errno else \
            OSError(errno.EIO, f"cannot write ({text})", str(final))
    return exc


def describe_os_error(exc: OSError) -> str:
    """One line for an OSError: ``<file>: <reason>`` (read-only, full disk, permission, ...)."""
    reason = exc.strerror or errno.errorcode.get(exc.errno or 0, "") or str(exc)
    if exc.filename:
        return f"{exc.filename}: {reason}"
    return reason
