"""Human judgement of fog density: a static pairwise "which image is foggier?" page.

* :func:`write_ranking_page` -- copies the images into a folder and writes ``index.html``, one
  self-contained page (inline JS/CSS, no network) that shows two images per trial, records each
  judgement in the browser's ``localStorage`` and offers them as ``judgements.json``;
* :func:`read_judgements` -- reads and validates that file;
* :func:`agreement`, :func:`agreement_report` -- the share of (decided) human judgements that
  agree with a score per image (true beta, the estimator's beta, the FADE density), with an exact
  binomial 95 % interval and Kendall-type counts.

See ``docs/estimate.md``, section "Human judgement: which image is foggier".
"""

from __future__ import annotations

import hashlib
import html
import json
import math
import os
import shutil
import urllib.parse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.physics.checks import as_generator, real_scalar
from fogsim.errors import FogsimInputError

__all__ = ["CHOICES", "FORMAT", "agreement", "agreement_report", "beta_from_mor",
           "SKIPPED", "draw_pairs", "format_agreement", "read_judgements", "read_trials",
           "write_ranking_page"]

#: The ``format`` tag of the embedded trial list and of the downloaded judgements.
FORMAT = "fogsim-judgements"
#: The recorded choices: the left image is foggier, the right one, or the subject can't tell.
CHOICES = ("left", "right", "cant_tell")
#: The page's record of a trial whose images did not load (shown blank): no judgement;
#: :func:`read_judgements` leaves it out.
SKIPPED = "skipped"
_TRIALS_ID = "fogsim-trials"


def beta_from_mor(mor_m: Any) -> Any:
    """Extinction coefficient ``ln(20) / MOR`` [1/m] (Koschmieder, 5 % contrast threshold)."""
    if np.ndim(mor_m):
        return math.log(20.0) / np.asarray(mor_m, dtype=float)
    return math.log(20.0) / float(mor_m)


def draw_pairs(n_images: int, n_pairs: int, rng: Any = 0) -> list[tuple[int, int]]:
    """Seeded balanced pairs ``(left, right)`` of image indices.

    Each trial takes the least-shown image (random tie-break) and, as its partner, the least-shown
    other image, preferring the pair shown least often so far; sides are randomised and the trial
    order shuffled. Every image therefore appears ``2 n_pairs / n_images`` times, give or take one.
    """
    if int(n_images) < 2:
        raise FogsimInputError(f"images: need at least 2 images for pairs, got {n_images}")
    if int(n_pairs) < 1:
        raise FogsimInputError(f"n_pairs: expected a positive integer, got {n_pairs!r}")
    g = as_generator(rng)
    n = int(n_images)
    shown = np.zeros(n, dtype=int)
    together = np.zeros((n, n), dtype=int)
    out: list[tuple[int, int]] = []
    for _ in range(int(n_pairs)):
        jitter = g.random(n)
        a = int(np.lexsort((jitter, shown))[0])
        key_pair = together[a].astype(float)
        key_shown = shown.astype(float)
        key_shown[a] = np.inf
        b = int(np.lexsort((g.random(n), key_pair, key_shown))[0])
        shown[a] += 1
        shown[b] += 1
        together[a, b] += 1
        together[b, a] += 1
        out.append((a, b) if g.random() < 0.5 else (b, a))
    order = g.permutation(len(out))
    return [out[i] for i in order]


def _unique_names(paths: list[Path], keep: Sequence[bool] | None = None) -> list[str]:
    """Unique ids (file names; ``_1``, ``_2`` suffixes on a clash), in order, except that the
    paths flagged in ``keep`` (images already in the page's ``images/`` folder) keep their own
    name whatever precedes them: a rebuild never gives that name, and its file, to another image."""
    keep = [False] * len(paths) if keep is None else list(keep)
    names: list[str | None] = [None] * len(paths)
    seen: set[str] = set()
    for i, p in enumerate(paths):
        if keep[i] and p.name not in seen:
            names[i] = p.name
            seen.add(p.name)
    for i, p in enumerate(paths):
        if names[i] is not None:
            continue
        name, k = p.name, 1
        while name in seen:
            name = f"{p.stem}_{k}{p.suffix}"
            k += 1
        seen.add(name)
        names[i] = name
    return names  # type: ignore[return-value]


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _truth_list(truth_mor_m: Any, paths: list[Path], names: list[str]) -> list[float | None]:
    if truth_mor_m is None:
        return [None] * len(paths)
    if isinstance(truth_mor_m, Mapping):
        out = []
        for p, name in zip(paths, names):
            v = next((truth_mor_m[k] for k in (name, p.name, str(p), p.stem) if k in truth_mor_m),
                     None)
            out.append(None if v is None else float(v))
    else:
        vals = list(truth_mor_m)
        if len(vals) != len(paths):
            raise FogsimInputError(f"truth_mor_m: expected {len(paths)} values (one per image), "
                                   f"got {len(vals)}")
        out = [None if v is None else float(v) for v in vals]
    for v, name in zip(out, names):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise FogsimInputError(f"truth_mor_m: MOR of {name} must be a positive number in "
                                   f"metres, got {v!r}")
    return out


def _explicit_pairs(pairs: Any, names: list[str], paths: list[Path]) -> list[tuple[int, int]]:
    index: dict[str, int] = {}
    for i, (n, p) in enumerate(zip(names, paths)):
        for k in (n, p.name, str(p)):
            index.setdefault(k, i)
    out = []
    for k, pr in enumerate(pairs):
        try:
            a, b = pr
        except (TypeError, ValueError) as exc:
            raise FogsimInputError(f"pairs[{k}]: expected (left, right), got {pr!r}") from exc
        ij = []
        for v in (a, b):
            if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                if not 0 <= int(v) < len(names):
                    raise FogsimInputError(f"pairs[{k}]: image index {v} out of range "
                                           f"0..{len(names) - 1}")
                ij.append(int(v))
            elif str(v) in index:
                ij.append(index[str(v)])
            else:
                raise FogsimInputError(f"pairs[{k}]: unknown image {v!r}")
        if ij[0] == ij[1]:
            raise FogsimInputError(f"pairs[{k}]: an image paired with itself ({names[ij[0]]})")
        out.append((ij[0], ij[1]))
    if not out:
        raise FogsimInputError("pairs: expected at least one pair, got none")
    return out


def write_ranking_page(images: Sequence[str | Path], out_dir: str | Path, *,
                       pairs: Sequence[tuple[Any, Any]] | None = None, n_pairs: int = 60,
                       rng: Any = 0, truth_mor_m: Any = None, title: str = "Which image is foggier?",
                       copy: bool = True) -> Path:
    """Write a static pairwise-comparison page ``out_dir/index.html``; returns its path.

    Parameters
    ----------
    images : sequence of paths
        The images to compare (PNG/JPEG/WebP... anything a browser shows). Their ids are their file
        names in ``out_dir/images/`` (made unique with ``_1``, ``_2`` suffixes; an image already
        in ``out_dir/images/``, a rebuild, keeps its name, and the others go around it). The
        copies are planned first and written through temporary files: no input is overwritten.
    out_dir : path
        Created if needed. The images are copied to ``out_dir/images/`` (``copy=False``: referenced
        by a relative path from ``out_dir`` instead, so the folders must move together).
    pairs : sequence of (left, right), optional
        Explicit trials as image indices, ids or the given paths, shown as given (no side
        randomisation). Default: ``n_pairs`` balanced, seeded pairs (:func:`draw_pairs`).
    n_pairs : int
        Number of drawn trials.
    rng : int or numpy Generator
        Seed of the pairs.
    truth_mor_m : sequence or mapping, optional
        True MOR [m] per image (same order, or keyed by path/name), stored in the embedded trial
        list (never shown) so that :func:`read_trials` can give the truth later.
    """
    paths = [Path(p) for p in images]
    if len(paths) < 2:
        raise FogsimInputError(f"images: need at least 2 images, got {len(paths)}")
    for p in paths:
        if not p.is_file():
            raise FogsimInputError(f"{p}: image file not found")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    img_dir = out / "images"
    # plan first: an input already in images/ (a rebuild) keeps its name, so that no other
    # input's copy lands on it; no copy ever replaces an input (in place: the file itself)
    home = [copy and Path(os.path.abspath(p)).parent == Path(os.path.abspath(img_dir)) for p in paths]
    names = _unique_names(paths, home)
    mor = _truth_list(truth_mor_m, paths, names)
    srcs = []
    if copy:
        img_dir.mkdir(exist_ok=True)
        from fogsim.io.atomic import atomic_path

        for p, name in zip(paths, names):
            dst = img_dir / name
            if dst.exists() and _same_file(dst, p):
                continue  # the input itself
            # a temporary file renamed over dst: a link there is replaced, never written
            # through (its target, perhaps another input, stays as it was)
            with atomic_path(dst) as tmp:
                shutil.copyfile(p, tmp)
        srcs = [_url("images/" + name) for name in names]
    else:
        srcs = [_url(Path(os.path.relpath(p.resolve(), out.resolve())).as_posix()) for p in paths]
    idx = (_explicit_pairs(pairs, names, paths) if pairs is not None
           else draw_pairs(len(paths), n_pairs, rng))
    imgs = []
    for name, src, m in zip(names, srcs, mor):
        rec: dict[str, Any] = {"id": name, "src": src}
        if m is not None:
            rec["mor_m"] = m
        imgs.append(rec)
    trials = [{"trial": k, "left": names[a], "right": names[b]} for k, (a, b) in enumerate(idx)]
    body = {"format": FORMAT, "version": 1, "images": imgs, "trials": trials}
    page_id = hashlib.sha1(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]
    body["page_id"] = page_id
    # inside <script>: "</script" and "<!--" would end or change the script element; "<" as the
    # JSON escape \u003c keeps the text valid JSON that parses to the same names (ASCII JSON: a
    # non-UTF-8 file name's lone surrogates are \udcXX escapes)
    data = json.dumps(body, indent=1).replace("<", "\\u003c")
    page = _TEMPLATE.replace("@@TITLE@@", html.escape(title)).replace("@@DATA@@", data)
    from fogsim.io.atomic import atomic_write_text

    return atomic_write_text(out / "index.html", page)


def _url(rel: str) -> str:
    """A relative POSIX path as a URL path: each component percent-encoded (``#``, ``?``,
    ``%``, spaces... would otherwise end the path or be decoded by the browser). A file name that
    is not valid UTF-8 (its bytes held as lone surrogates, PEP 383) is encoded as its own bytes
    (``fog\\xff.png`` -> ``fog%FF.png``, the URL the browser requests for that file)."""
    return "/".join(urllib.parse.quote(part.encode("utf-8", "surrogateescape"), safe="")
                    for part in rel.split("/"))


def read_trials(page: str | Path) -> dict:
    """The trial list embedded in a page of :func:`write_ranking_page` (``index.html`` or its
    folder): ``{"format", "version", "page_id", "images": [{"id", "src", "mor_m"?}],
    "trials": [{"trial", "left", "right"}]}``."""
    p = Path(page)
    if p.is_dir():
        p = p / "index.html"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read the ranking page ({exc.strerror})") from exc
    start_tag = f'<script type="application/json" id="{_TRIALS_ID}">'
    i = text.find(start_tag)
    j = text.find("</script>", i + 1)
    if i < 0 or j < 0:
        raise FogsimInputError(f"{p}: no embedded trial list (not a fogsim ranking page)")
    try:
        return json.loads(text[i + len(start_tag):j])
    except json.JSONDecodeError as exc:
        raise FogsimInputError(f"{p}: embedded trial list is not valid JSON ({exc.msg})") from exc


def read_judgements(path: str | Path) -> list[dict]:
    """Read and validate a downloaded ``judgements.json``.

    Accepts the page's file (``{"format": "fogsim-judgements", "judgements": [...]}``) or a bare
    list. Each judgement must have ``left`` and ``right`` (distinct image ids), ``choice`` in
    :data:`CHOICES` and a non-negative ``rt_ms``. Returns the judgements as dicts with an added
    ``foggier`` (the chosen image id, ``None`` for can't-tell); the page's records of trials
    whose images failed to load (``choice`` :data:`SKIPPED`) are no judgements and left out. Raises a one-line
    :class:`FogsimInputError` naming the file and the problem.
    """
    p = Path(path)
    try:
        raw = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read judgements ({exc.strerror})") from exc
    try:
        doc = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise FogsimInputError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    if isinstance(doc, dict):
        if doc.get("format", FORMAT) != FORMAT:
            raise FogsimInputError(f"{p}: format is {doc.get('format')!r}, expected {FORMAT!r}")
        if "judgements" not in doc:
            raise FogsimInputError(f"{p}: no 'judgements' list")
        items = doc["judgements"]
    else:
        items = doc
    if not isinstance(items, list):
        raise FogsimInputError(f"{p}: 'judgements' must be a list, got {type(items).__name__}")
    out = []
    for k, j in enumerate(items):
        where = f"{p}: judgement {k}"
        if not isinstance(j, dict):
            raise FogsimInputError(f"{where}: expected an object, got {type(j).__name__}")
        for key in ("left", "right", "choice", "rt_ms"):
            if key not in j:
                raise FogsimInputError(f"{where}: missing {key!r}")
        if not (isinstance(j["left"], str) and isinstance(j["right"], str) and j["left"]
                and j["right"]):
            raise FogsimInputError(f"{where}: 'left' and 'right' must be image ids (strings)")
        if j["left"] == j["right"]:
            raise FogsimInputError(f"{where}: left and right are the same image {j['left']!r}")
        if j["choice"] == SKIPPED:  # an image did not load: the trial was not judged
            continue
        if j["choice"] not in CHOICES:
            raise FogsimInputError(f"{where}: choice {j['choice']!r} not one of {list(CHOICES)}")
        rt = j["rt_ms"]
        if isinstance(rt, bool) or not isinstance(rt, (int, float)) or not math.isfinite(rt) \
                or rt < 0:
            raise FogsimInputError(f"{where}: rt_ms must be a non-negative number, got {rt!r}")
        rec = dict(j)
        rec["foggier"] = None if j["choice"] == "cant_tell" else j[j["choice"]]
        out.append(rec)
    return out


def _binomial_ci(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a binomial proportion."""
    if n == 0:
        return (math.nan, math.nan)
    from scipy.stats import beta

    a = (1.0 - level) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a, k + 1, n - k))
    return (lo, hi)


def _score(scores: Mapping, image: Any) -> float | None:
    """The score of ``image`` as a float (NaN and inf kept: unscored), None when absent."""
    v = scores.get(image)
    if v is None:
        return None
    if isinstance(v, (float, np.floating)) and math.isnan(v):
        return math.nan
    return real_scalar(v, f"scores[{image!r}]", allow_inf=True,
                       expected="a number (the image's score; NaN or inf: unscored)")


def agreement(judgements: Sequence[Mapping], scores: Mapping[str, float], *,
              higher_is_foggier: bool = True, level: float = 0.95) -> dict:
    """Share of decided human judgements that agree with a score per image.

    A judgement (left, right, choice) is *concordant* when the image judged foggier has the
    foggier score (higher, or lower with ``higher_is_foggier=False``, e.g. for MOR), *discordant*
    otherwise. Can't-tell judgements (``human_ties``), pairs with equal scores (``score_ties``)
    and pairs with an image missing from ``scores`` or a non-finite score (``unscored``) are
    excluded from ``agreement = concordant / (concordant + discordant)``; ``ci`` is the exact
    binomial interval at ``level`` (a confidence level in (0, 1), 0.95 by default).
    ``gamma = (C - D) / (C + D)`` (Goodman-Kruskal) and ``kendall_tau_b``
    (``(C - D) / sqrt((n0 - n_human_ties)(n0 - n_score_ties))`` over the scored judgements,
    can't-tell as a human tie) summarise the same counts on a -1..1 scale.

    ``scores`` maps image ids to numbers (Python or numpy scalars; NaN and inf count as
    unscored); a value that is not a number (a string, a bool) is refused.
    """
    level = real_scalar(level, "level", lo=0.0, hi=1.0, lo_open=True, hi_open=True,
                        expected="a confidence level in (0, 1), e.g. 0.95")
    if not isinstance(scores, Mapping):
        raise FogsimInputError(f"scores: expected a mapping of image id to score, got "
                               f"{type(scores).__name__}")
    sign = 1.0 if higher_is_foggier else -1.0
    C = D = ht = st = both = unscored = 0
    for k, j in enumerate(judgements):
        try:
            left, right, choice = j["left"], j["right"], j["choice"]
        except (KeyError, TypeError) as exc:
            raise FogsimInputError(f"judgements[{k}]: expected left, right and choice") from exc
        if choice not in CHOICES:
            raise FogsimInputError(f"judgements[{k}]: choice {choice!r} not one of {list(CHOICES)}")
        sl, sr = _score(scores, left), _score(scores, right)
        if sl is None or sr is None or not (math.isfinite(sl) and math.isfinite(sr)):
            unscored += 1
            continue
        diff = sign * (sl - sr)   # > 0: the score says left is foggier
        if choice == "cant_tell":
            ht += 1
            if diff == 0:
                both += 1
            continue
        if diff == 0:
            st += 1
            continue
        if (diff > 0) == (choice == "left"):
            C += 1
        else:
            D += 1
    n = C + D
    n0 = n + ht + st
    n_score_ties = st + both
    denom = math.sqrt((n0 - ht) * (n0 - n_score_ties)) if n0 else 0.0
    return {
        "n": n,
        "agreement": C / n if n else math.nan,
        "ci": _binomial_ci(C, n, level),
        "level": level,
        "concordant": C,
        "discordant": D,
        "human_ties": ht,
        "score_ties": st,
        "unscored": unscored,
        "gamma": (C - D) / n if n else math.nan,
        "kendall_tau_b": (C - D) / denom if denom else math.nan,
    }


def agreement_report(judgements: Sequence[Mapping], score_sets: Mapping[str, Mapping[str, float]],
                     *, higher_is_foggier: bool | Mapping[str, bool] = True,
                     level: float = 0.95) -> dict[str, dict]:
    """:func:`agreement` for several scores, e.g. ``{"truth": beta, "estimator": beta_hat,
    "fade": density}``; ``higher_is_foggier`` is one bool or one per name (default ``True``)."""
    out = {}
    for name, scores in score_sets.items():
        hf = (higher_is_foggier.get(name, True) if isinstance(higher_is_foggier, Mapping)
              else higher_is_foggier)
        out[name] = agreement(judgements, scores, higher_is_foggier=bool(hf), level=level)
    return out


def format_agreement(report: Mapping[str, Mapping]) -> str:
    """A plain-text table of :func:`agreement_report`."""
    head = (f"{'score':<12} {'n':>5} {'agree':>7} {'95% CI':>15} {'tau_b':>7} "
            f"{'cant':>5} {'sties':>5} {'unsc':>5}")
    lines = [head]
    for name, r in report.items():
        lo, hi = r["ci"]
        lines.append(f"{name:<12} {r['n']:>5d} {r['agreement']:>7.3f} "
                     f"{f'{lo:.3f}-{hi:.3f}':>15} {r['kendall_tau_b']:>7.3f} "
                     f"{r['human_ties']:>5d} {r['score_ties']:>5d} {r['unscored']:>5d}")
    return "\n".join(lines)


_TEMPLATE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>@@TITLE@@</title>
<style>
body { font-family: system-ui, sans-serif; margin: 0; background: #777; color: #111; }
header, footer { padding: 8px 16px; background: #ddd; }
h1 { font-size: 1.3em; margin: 0 0 4px 0; }
#pair { display: flex; justify-content: center; gap: 12px; padding: 12px; }
#pair figure { margin: 0; flex: 1 1 0; max-width: 48vw; text-align: center; }
#pair img { max-width: 100%; max-height: 70vh; display: block; margin: 0 auto; }
#buttons { text-align: center; padding: 8px; }
#buttons button { font-size: 1.1em; margin: 0 8px; padding: 8px 20px; }
#bar { height: 8px; background: #bbb; }
#bar div { height: 8px; width: 0; background: #2a7; }
#done { display: none; text-align: center; padding: 24px; background: #eee; }
kbd { border: 1px solid #888; border-radius: 3px; padding: 0 4px; background: #fff; }
</style>
</head>
<body>
<header>
<h1>@@TITLE@@</h1>
<div>Choose the image with <b>more fog</b>: <kbd>a</kbd> left, <kbd>d</kbd> right,
<kbd>s</kbd> can't tell. Progress: <span id="progress">0 / 0</span></div>
</header>
<div id="bar"><div></div></div>
<main>
<div id="pair">
<figure><img id="left" alt="left image"></figure>
<figure><img id="right" alt="right image"></figure>
</div>
<div id="buttons">
<button id="b-left" type="button">left (a)</button>
<button id="b-cant" type="button">can't tell (s)</button>
<button id="b-right" type="button">right (d)</button>
</div>
<div id="done">All trials done - thank you. Please download the judgements.</div>
</main>
<footer>
<button id="download" type="button">download judgements.json</button>
<button id="reset" type="button">start over</button>
<span id="status"></span>
</footer>
<script type="application/json" id="fogsim-trials">@@DATA@@</script>
<script>
(function () {
  "use strict";
  var DATA = JSON.parse(document.getElementById("fogsim-trials").textContent);
  var KEY = "fogsim-ranking-" + DATA.page_id;
  var src = {};
  DATA.images.forEach(function (im) { src[im.id] = im.src; });
  var trials = DATA.trials;
  var judgements = [];
  try { judgements = JSON.parse(localStorage.getItem(KEY) || "[]"); } catch (e) { judgements = []; }
  var shownAt = null, busy = true;
  var L = document.getElementById("left"), R = document.getElementById("right");

  function save() {
    try { localStorage.setItem(KEY, JSON.stringify(judgements)); }
    catch (e) { document.getElementById("status").textContent = "could not save: " + e; }
  }
  function progress() {
    var k = judgements.length, n = trials.length;
    document.getElementById("progress").textContent = k + " / " + n;
    document.querySelector("#bar div").style.width = (n ? 100 * k / n : 0) + "%";
  }
  function preload(i) {
    if (i < trials.length) { new Image().src = src[trials[i].left]; new Image().src = src[trials[i].right]; }
  }
  function show() {
    progress();
    var i = judgements.length;
    if (i >= trials.length) {
      document.getElementById("pair").style.display = "none";
      document.getElementById("buttons").style.display = "none";
      document.getElementById("done").style.display = "block";
      busy = true;
      return;
    }
    busy = true;
    var t = trials[i], pending = 2, failed = [];
    function settle() {
      pending -= 1;
      if (pending !== 0) { return; }
      if (failed.length) {  // a blank image is no judgement: record the trial as skipped
        judgements.push({trial: t.trial, left: t.left, right: t.right, choice: "skipped",
                         reason: "image failed to load: " + failed.join(", "), rt_ms: 0,
                         time: new Date().toISOString()});
        document.getElementById("status").textContent =
          "trial " + t.trial + " skipped: could not load " + failed.join(", ");
        save();
        setTimeout(show, 0);
        return;
      }
      shownAt = performance.now(); busy = false;
    }
    L.onload = R.onload = settle;
    L.onerror = function () { failed.push(src[t.left]); settle(); };
    R.onerror = function () { failed.push(src[t.right]); settle(); };
    L.src = src[t.left]; R.src = src[t.right];
    preload(i + 1);
  }
  function choose(choice) {
    if (busy) { return; }
    var i = judgements.length, t = trials[i];
    judgements.push({trial: t.trial, left: t.left, right: t.right, choice: choice,
                     rt_ms: Math.round(performance.now() - shownAt),
                     time: new Date().toISOString()});
    save();
    show();
  }
  document.getElementById("b-left").onclick = function () { choose("left"); };
  document.getElementById("b-right").onclick = function () { choose("right"); };
  document.getElementById("b-cant").onclick = function () { choose("cant_tell"); };
  document.addEventListener("keydown", function (ev) {
    if (ev.repeat || ev.ctrlKey || ev.metaKey || ev.altKey) { return; }
    var k = ev.key.toLowerCase();
    if (k === "a") { choose("left"); } else if (k === "d") { choose("right"); }
    else if (k === "s") { choose("cant_tell"); }
  });
  document.getElementById("download").onclick = function () {
    var doc = {format: DATA.format, version: DATA.version, page_id: DATA.page_id,
               n_trials: trials.length, user_agent: navigator.userAgent,
               downloaded: new Date().toISOString(), judgements: judgements};
    var blob = new Blob([JSON.stringify(doc, null, 1)], {type: "application/json"});
    var url = URL.createObjectURL(blob);
    var a = document.createElement("a");
    a.href = url; a.download = "judgements.json";
    document.body.appendChild(a); a.click(); document.body.removeChild(a);
    setTimeout(function () { URL.revokeObjectURL(url); }, 1000);
  };
  document.getElementById("reset").onclick = function () {
    if (confirm("Delete the " + judgements.length + " recorded judgements and start over?")) {
      judgements = []; save();
      document.getElementById("pair").style.display = "";
      document.getElementById("buttons").style.display = "";
      document.getElementById("done").style.display = "none";
      show();
    }
  };
  show();
})();
</script>
</body>
</html>
"""
