"""Running the viewer: uvicorn on a socket bound here (port 0 picks a free port), in the
foreground (``fogsim view``) or in a thread (tests, benchmarks, screenshots)."""

from __future__ import annotations

import contextvars
import socket
import sys
import threading
import time
from pathlib import Path

from fogsim.errors import FogsimDependencyError, FogsimInputError


def _web_stack():
    try:
        import starlette  # noqa: F401
        import uvicorn
    except ModuleNotFoundError as exc:
        raise FogsimDependencyError(f"fogsim view needs {exc.name}: pip install 'fogsim[view]'") from None
    return uvicorn


def bind(host: str = "127.0.0.1", port: int = 0) -> socket.socket:
    """A listening TCP socket on ``host:port`` (0: a free port)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise FogsimInputError(f"--host {host}: cannot resolve ({exc.strerror})") from None
    family, kind, proto, _, addr = infos[0]
    # proto IPPROTO_TCP (not 0): asyncio then sets TCP_NODELAY on the accepted connections (a
    # response's header and body writes would otherwise wait ~40 ms for the delayed ACK)
    sock = socket.socket(family, kind, proto or socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise FogsimInputError(f"--host {host} --port {port}: cannot listen there ({exc.strerror})") from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def url_of(sock: socket.socket) -> str:
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/"


def allowed_hosts_for(host: str) -> list[str] | None:
    """Host names the app accepts: the loopback names when bound there, else any (the user chose
    to expose it)."""
    import ipaddress

    from fogsim.view.app import LOOPBACK_HOSTS

    if host in ("127.0.0.1", "localhost", "::1"):
        return list(LOOPBACK_HOSTS)
    try:
        loopback = ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        loopback = False
    if loopback:  # another loopback address (127.0.0.2, ...): still guard against DNS rebinding
        return [*LOOPBACK_HOSTS, host, f"[{host}]" if ":" in host else host]
    return None


def _server(app, log_level: str = "warning"):
    uvicorn = _web_stack()
    config = uvicorn.Config(app, log_level=log_level, access_log=False, lifespan="off")
    return uvicorn.Server(config)


def serve(root: str | Path | None, *, host: str = "127.0.0.1", port: int = 8765,
          open_browser: bool = False, announce=print) -> None:
    """Serve ``root`` until interrupted (Ctrl-C)."""
    _web_stack()
    from fogsim.view.app import create_app

    app = create_app(root, allowed_hosts=allowed_hosts_for(host))
    sock = bind(host, port)
    url = url_of(sock)
    announce(f"fogsim view: serving {app.state.root or 'the embedded demo data'} at {url} "
             "(Ctrl-C to stop)")
    if allowed_hosts_for(host) is None:  # bound beyond this machine: say what that means
        print(f"fogsim view: warning: --host {host} is reachable from other machines: anyone who can "
              "reach the port can read the files under the served folder (no authentication)",
              file=sys.stderr)
    if open_browser:
        import webbrowser

        webbrowser.open(url)
    server = _server(app)
    try:
        # a fresh context: the server's writes (the embedded frame's files) never join a caller's
        # all-or-nothing transaction, which would hold them until the server stops
        contextvars.Context().run(server.run, sockets=[sock])
    finally:
        sock.close()


class ServerThread:
    """The viewer in a background thread on a free port (``with ServerThread(root) as url:``)."""

    def __init__(self, root: str | Path | None = None, host: str = "127.0.0.1", port: int = 0,
                 app=None) -> None:
        _web_stack()
        from fogsim.view.app import create_app

        self.app = app if app is not None else create_app(root, allowed_hosts=allowed_hosts_for(host))
        self.sock = bind(host, port)
        self.url = url_of(self.sock)
        self.server = _server(self.app)
        self.server.config.install_signal_handlers = False  # not the main thread
        self.thread = threading.Thread(target=contextvars.Context().run,  # as serve()
                                       args=(self.server.run,), kwargs={"sockets": [self.sock]},
                                       daemon=True, name="fogsim-view")

    def start(self, timeout_s: float = 30.0) -> str:
        self.thread.start()
        t0 = time.monotonic()
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() - t0 > timeout_s:
                raise RuntimeError("fogsim view: the server thread did not start")
            time.sleep(0.02)
        return self.url

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.sock.close()

    def __enter__(self) -> str:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
