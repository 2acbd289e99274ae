"""The ASGI app of ``fogsim view`` (starlette; optional extra ``fogsim[view]``).

Routes (all ``GET``; every error is one line of JSON, ``{"error": "..."}``):

* ``/`` and ``/static/...`` -- the single-page app (package data ``fogsim/view/static``);
* ``/api/info`` -- the served folder, fogsim's version, ranking pages found;
* ``/api/frames``, ``/api/frame/image?what=foggy|transmittance|clear|depth&fmt=jpeg|png&...``,
  ``/api/frame/info?...`` (the ``fogsim image`` command of the view and what was applied),
  ``/api/frame/input/clear.png|distance_m.npy`` (the embedded frame's files);
* ``/api/lidar/sources``, ``/api/lidar/scan?source=&mor=&sensor=&mode=&seed=``;
* ``/api/runs``, ``/api/run?run=&status=&density=``, ``/api/thumb?path=&w=``;
* ``/files/PATH`` -- a file under the served folder (nothing else: 403 outside it, 404 missing).

Status codes: 400 for a bad parameter (:class:`fogsim.view.params.BadParameter`, or any
:class:`~fogsim.errors.FogsimInputError` of the fog code), 403 for a path leaving the served
folder, 404 for a missing file. Requests whose ``Host`` is not the bound address are refused
(DNS rebinding), responses carry ``X-Content-Type-Options: nosniff``.
"""

from __future__ import annotations

import json
import os
import threading
from collections import OrderedDict
from pathlib import Path

from fogsim import __version__
from fogsim.errors import FogsimInputError
from fogsim.view.dataset import DatasetBrowser
from fogsim.view.frame import FIELD_KINDS, EmbeddedScene, FrameViewer, encode
from fogsim.view.lidar import LidarViewer
from fogsim.view.params import BadParameter, choice, integer
from fogsim.view.paths import FileIndex, PathMissing, PathRefused, resolve_under

STATIC_DIR = Path(__file__).with_name("static")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")
_CSP = ("default-src 'self'; img-src 'self' data: blob:; style-src 'self'; script-src 'self'; "
        "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'")


def _status(exc: Exception) -> int:
    if isinstance(exc, PathRefused):
        return 403
    if isinstance(exc, PathMissing):
        return 404
    return 400


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class ViewState:
    """What the app serves: the root, the caches of the three views."""

    def __init__(self, root: str | os.PathLike[str] | None) -> None:
        if root is not None:
            p = Path(os.path.realpath(root))
            if not p.exists():
                raise FogsimInputError(f"{root}: no such file or folder")
            self.start_file = None
            if p.is_file():  # fogsim view IMAGE: its folder is served, the image preselected
                self.start_file = p.name
                p = p.parent
            self.root: Path | None = p
        else:
            self.root, self.start_file = None, None
        self.index = FileIndex(self.root) if self.root else None
        self.embedded = EmbeddedScene()
        self.frames = FrameViewer(self.root, self.embedded, self.index)
        self.lidar = LidarViewer(self.root, self.embedded, self.index)
        self.datasets = DatasetBrowser(self.root, self.index)
        self._thumbs: OrderedDict[tuple, bytes] = OrderedDict()
        self._lock = threading.Lock()

    def thumb(self, rel: str, width: int) -> bytes:
        import cv2

        from fogsim.io.images import read_image_raw

        if self.root is None:
            raise BadParameter("path: no folder is served")
        p = resolve_under(self.root, rel, "path")
        key = (str(p), p.stat().st_mtime_ns, width)
        with self._lock:
            hit = self._thumbs.get(key)
        if hit is not None:
            return hit
        img = read_image_raw(p, "image")
        if img.dtype != "uint8":
            img = (img.astype("float64") * (255.0 / max(1, float(img.max())))).astype("uint8")
        h = max(1, round(img.shape[0] * width / img.shape[1]))
        small = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA) if width < img.shape[1] else img
        data = encode(small, "jpeg", 85)
        with self._lock:
            self._thumbs[key] = data
            while len(self._thumbs) > 512:
                self._thumbs.popitem(last=False)
        return data


def create_app(root: str | os.PathLike[str] | None = None, *,
               allowed_hosts: list[str] | tuple[str, ...] | None = LOOPBACK_HOSTS):
    """The starlette app serving ``root`` (a folder, an image in it, or None: embedded data only).

    ``allowed_hosts``: the ``Host`` names accepted (default: the loopback names; None: any).
    """
    from starlette.applications import Starlette
    from starlette.middleware import Middleware
    from starlette.middleware.trustedhost import TrustedHostMiddleware
    from starlette.responses import FileResponse, JSONResponse, Response
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    state = ViewState(root)

    def error(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status, headers={"Cache-Control": "no-store"})

    def guarded(fn):
        def endpoint(request):
            try:
                return fn(request)
            except (BadParameter, PathRefused, PathMissing, FogsimInputError) as exc:
                return error(_status(exc), _one_line(exc))
            except MemoryError:
                return error(400, "out of memory (input too large for this machine?)")
            except Exception as exc:  # noqa: BLE001 - a bug: one line, the server goes on
                return error(500, f"internal error: {type(exc).__name__}: {_one_line(exc)}")
        endpoint.__name__ = fn.__name__
        return endpoint

    def jsonr(data) -> Response:
        from fogsim.datasets.manifest import json_safe  # a manifest's NaN is null, not a 500

        return Response(json.dumps(json_safe(data), allow_nan=False), media_type="application/json",
                        headers={"Cache-Control": "no-store"})

    def image_response(data: bytes, fmt: str, extra: dict | None = None) -> Response:
        return Response(data, media_type="image/png" if fmt == "png" else "image/jpeg",
                        headers={"Cache-Control": "no-store", **(extra or {})})

    def q(request) -> dict:
        return dict(request.query_params)

    @guarded
    def index(request):
        return FileResponse(STATIC_DIR / "index.html", headers={"Content-Security-Policy": _CSP,
                                                                "Cache-Control": "no-store"})

    @guarded
    def info(request):
        from fogsim.lidar import SENSOR_PRESETS

        return jsonr({"fogsim_version": __version__, "root": str(state.root) if state.root else None,
                      "start_file": state.start_file, "field_kinds": list(FIELD_KINDS),
                      "sensors": sorted(SENSOR_PRESETS),
                      "ranking_pages": state.datasets.ranking_pages()})

    @guarded
    def frames(request):
        if state.index is not None and request.query_params.get("refresh") == "1":
            state.index.refresh()
        return jsonr({"frames": state.frames.frames()})

    @guarded
    def frame_image(request):
        params = q(request)
        what = choice(params, "what", ("foggy", "transmittance", "clear", "depth"), "foggy")
        fmt = choice(params, "fmt", ("jpeg", "png"), "jpeg")
        quality = integer(params, "quality", lo=10, hi=100, default=90)
        if what in ("clear", "depth"):
            return image_response(encode(state.frames.picture(params, what), fmt, quality), fmt)
        r = state.frames.render(params)
        img = r.foggy if what == "foggy" else r.transmittance_u8
        return image_response(encode(img, fmt, quality), fmt,
                              {"X-Fogsim-Seconds": f"{r.seconds:.4f}"})

    @guarded
    def frame_info(request):
        params = q(request)
        r = state.frames.render(params)
        cmd = state.frames.command(params)
        return jsonr({"command": cmd["command"], "argv": cmd["argv"], "parameters": r.parameters,
                      "fog_seconds": round(r.seconds, 4),
                      "shape": list(r.foggy.shape), "embedded": not params.get("rgb")})

    @guarded
    def frame_input(request):
        name = request.path_params["name"]
        rgb, dist, _k = state.embedded.files()
        files = {"clear.png": (rgb, "image/png"), "distance_m.npy": (dist, "application/octet-stream")}
        if name not in files:
            raise PathMissing(f"{name}: the embedded frame has clear.png and distance_m.npy")
        path, mt = files[name]
        return FileResponse(path, media_type=mt, filename=name)

    @guarded
    def lidar_sources(request):
        return jsonr({"sources": state.lidar.sources()})

    @guarded
    def lidar_scan(request):
        return jsonr(state.lidar.scan(q(request)))

    @guarded
    def runs(request):
        return jsonr({"runs": state.datasets.runs(refresh=True)})

    @guarded
    def run(request):
        params = q(request)
        return jsonr(state.datasets.run(params.get("run", ""),
                                        status=choice(params, "status", ("ok", "failed"), None),
                                        density=params.get("density") or None))

    @guarded
    def thumb(request):
        params = q(request)
        w = integer(params, "w", lo=16, hi=2048, default=240)
        return image_response(state.thumb(params.get("path", ""), w), "jpeg")

    @guarded
    def files(request):
        if state.root is None:
            raise PathMissing("no folder is served (start fogsim view with a PATH)")
        p = resolve_under(state.root, request.path_params["path"], "path")
        # a served file is data: an HTML or SVG file of the dataset must not run script on the
        # app's origin (it could read every file under PATH): sandboxed, no scripts
        return FileResponse(p, headers={"Cache-Control": "no-store",
                                        "Content-Security-Policy": "sandbox; default-src 'none'; "
                                        "img-src 'self' data:; style-src 'unsafe-inline'"})

    routes = [
        Route("/", index),
        Route("/api/info", info),
        Route("/api/frames", frames),
        Route("/api/frame/image", frame_image),
        Route("/api/frame/info", frame_info),
        Route("/api/frame/input/{name}", frame_input),
        Route("/api/lidar/sources", lidar_sources),
        Route("/api/lidar/scan", lidar_scan),
        Route("/api/runs", runs),
        Route("/api/run", run),
        Route("/api/thumb", thumb),
        Route("/files/{path:path}", files),
        Mount("/static", StaticFiles(directory=STATIC_DIR), name="static"),
    ]

    async def not_found(request, exc):
        code = getattr(exc, "status_code", 404)
        return error(code, getattr(exc, "detail", None) or "not found")

    middleware = []
    if allowed_hosts is not None:
        middleware.append(Middleware(TrustedHostMiddleware, allowed_hosts=list(allowed_hosts)))

    app = Starlette(routes=routes, middleware=middleware,
                    exception_handlers={404: not_found, 405: not_found})

    return SecurityHeaders(app, state)


class SecurityHeaders:
    """The ASGI app with ``X-Content-Type-Options: nosniff`` and ``Referrer-Policy: no-referrer``
    on every response; ``state`` is the :class:`ViewState`."""

    def __init__(self, app, state: ViewState) -> None:
        self.app, self.state = app, state

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_wrapped(message):
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []),
                                      (b"x-content-type-options", b"nosniff"),
                                      (b"referrer-policy", b"no-referrer")]
            await send(message)

        await self.app(scope, receive, send_wrapped)
