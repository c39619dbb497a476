r"""The console's local web server (stdlib ``http.server`` + Server-Sent Events).

==========================  ======  ==============================================================
path                        method  answer
==========================  ======  ==============================================================
``/``                       GET     the page (``static/index.html``)
``/static/<file>``          GET     the page's assets (shipped in the package; no CDN)
``/api/meta``               GET     ``feed.meta()`` plus ``commands`` (true when actions go out)
``/api/series``             GET     ``feed.series()`` (a replay's time line; 404 for live)
``/api/events``             GET     ``text/event-stream``: ``feed.snapshot()`` every ``period``
                                    s (``event: snapshot``), a ``ping`` comment otherwise
``/api/command``            POST    a JSON command → ``commands.send`` (docs/console.md);
                                    400 with the reason if invalid, 409 without a sink
==========================  ======  ==============================================================

Every request must carry the access token (``?token=…`` or the ``X-Smms-Token`` header) and a
``Host`` of this server's loopback address (against DNS rebinding); anything else gets 403,
pages, data and events alike. The server listens on 127.0.0.1 only.

Bounds: at most :data:`MAX_CONNECTIONS` connections at once (one more is closed at once and
counted), every socket operation times out after :data:`IO_TIMEOUT` s (an idle or slow
connection is closed), a command body is at most :data:`MAX_BODY` bytes and
:data:`MAX_JSON_DEPTH` levels deep (400 otherwise). A client that resets or times out is
counted in :meth:`ConsoleServer.stats`, never printed; any other failure of a request is one
line on stderr.
"""

from __future__ import annotations

import hmac
import json
import math
import secrets
import socket
import sys
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlsplit

from smms.console.feeds import Feed

CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".png": "image/png",
                 ".txt": "text/plain; charset=utf-8"}
MAX_CONNECTIONS = 32  # concurrent connections (the page needs 2-3: events, commands, assets)
IO_TIMEOUT = 10.0  # s per socket operation (read or write) of a connection
MAX_BODY = 65536  # bytes of a command body
MAX_JSON_DEPTH = 16  # nesting of a command body (a command is 2 deep)
CSP = ("default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; "
       "connect-src 'self'; frame-ancestors 'none'")


def static_files() -> dict[str, bytes]:
    """The page's assets by file name (read once from the package's ``static/``)."""
    root = resources.files("smms.console") / "static"
    return {p.name: p.read_bytes() for p in root.iterdir()
            if p.is_file() and p.name.rsplit(".", 1)[-1] in ("html", "js", "css", "png", "txt")}


def json_depth_ok(raw: bytes, limit: int = MAX_JSON_DEPTH) -> bool:
    """True if the brackets of ``raw`` (outside strings) nest at most ``limit`` deep (checked
    before ``json.loads``, whose recursion a deep body would exhaust)."""
    depth, in_str, esc = 0, False, False
    for b in raw:
        if in_str:
            if esc:
                esc = False
            elif b == 0x5C:  # backslash
                esc = True
            elif b == 0x22:
                in_str = False
        elif b == 0x22:
            in_str = True
        elif b in (0x5B, 0x7B):
            depth += 1
            if depth > limit:
                return False
        elif b in (0x5D, 0x7D):
            depth -= 1
    return True


class _Server(ThreadingHTTPServer):
    """A threading HTTP server with a bounded number of connections and quiet client
    resets (module notes)."""

    daemon_threads = True
    #: listen backlog (socketserver's default, 5, drops a burst's further SYNs: each such
    #: client then waits for TCP's 1 s retransmit; measured 8 s to open 52 connections)
    request_queue_size = 128

    def __init__(self, address, handler, max_connections: int = MAX_CONNECTIONS) -> None:
        super().__init__(address, handler)
        self._slots = threading.BoundedSemaphore(max_connections)
        self.counts = {"refused_connections": 0, "client_resets": 0, "errors": 0}

    def process_request(self, request, client_address) -> None:
        if not self._slots.acquire(blocking=False):
            self.counts["refused_connections"] += 1
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    def handle_error(self, request, client_address) -> None:
        exc = sys.exc_info()[1]
        if isinstance(exc, ConnectionError | TimeoutError | socket.timeout):
            self.counts["client_resets"] += 1
            return
        self.counts["errors"] += 1
        sys.stderr.write(f"smms console: a request failed: {type(exc).__name__}: {exc}\n")


class ConsoleServer:
    """Serves the console page for one :class:`~smms.console.feeds.Feed` (module table).

    Parameters
    ----------
    feed : Feed
    commands : object with ``send(dict) -> dict``, optional
        Where the operator's actions go (:class:`smms.console.commands.Commands`); None for a
        replay (the page hides the live controls).
    port : int
        0 picks a free port.
    token : str, optional
        Access token (default: 32 random URL-safe bytes).
    period : float
        Seconds between two snapshots on the event stream.
    io_timeout : float
        Seconds a connection's socket read or write may wait (default :data:`IO_TIMEOUT`);
        an idle or stalled client is closed after it.

    Examples
    --------
    >>> srv = ConsoleServer(ReplayFeed(Result.load("out/run"))).start()  # doctest: +SKIP
    >>> print(srv.url)                                                     # doctest: +SKIP
    """

    host = "127.0.0.1"

    def __init__(self, feed: Feed, commands: Any = None, *, port: int = 0,
                 token: str | None = None, period: float = 0.1,
                 io_timeout: float = IO_TIMEOUT) -> None:
        if not (math.isfinite(io_timeout) and io_timeout > 0):
            raise ValueError(f"console io_timeout {io_timeout!r}: must be a positive number of "
                             "seconds")
        self.feed = feed
        self.commands = commands
        self.token = token or secrets.token_urlsafe(32)
        if not all(ch.isalnum() or ch in "-_" for ch in self.token):
            raise ValueError("console token: use letters, digits, '-' and '_' only")
        self.period = float(period)
        self.files = static_files()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._cache: dict[str, bytes] = {}
        handler = type("Handler", (_Handler,), {"console": self, "timeout": float(io_timeout)})
        try:
            self.httpd = _Server((self.host, int(port)), handler)
        except OSError as exc:
            raise ValueError(f"console port {port}: cannot listen on {self.host}:{port}: "
                             f"{exc.strerror or exc} (give another port, or 0 for a free "
                             "one)") from None
        self.port = int(self.httpd.server_address[1])

    def stats(self) -> dict[str, int]:
        """Connections refused over the bound, client resets/time-outs, failed requests."""
        return dict(self.httpd.counts)

    @property
    def url(self) -> str:
        """The page's address with the token."""
        return f"http://{self.host}:{self.port}/?token={self.token}"

    def start(self) -> ConsoleServer:
        """Serve on a daemon thread; returns self."""
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="smms-console",
                                        kwargs={"poll_interval": 0.1}, daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve on this thread until :meth:`stop` (or KeyboardInterrupt)."""
        self.httpd.serve_forever(poll_interval=0.1)

    def stop(self) -> None:
        """Stop serving, end the event streams, close the socket (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self) -> ConsoleServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ data
    def json_of(self, what: str) -> bytes | None:
        """The body of ``/api/<what>`` (meta and series are cached: they do not change)."""
        if what in self._cache:
            return self._cache[what]
        if what == "meta":
            obj = dict(self.feed.meta())
            obj["commands"] = self.commands is not None
        elif what == "series":
            obj = self.feed.series()
            if obj is None:
                return None
        else:
            return None
        data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
        self._cache[what] = data
        return data


class _Handler(BaseHTTPRequestHandler):
    console: ConsoleServer
    server_version = "smms-console"
    sys_version = ""
    protocol_version = "HTTP/1.1"
    timeout = IO_TIMEOUT  # socket timeout of every read and write (StreamRequestHandler)

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        pass  # quiet: the CLI prints the URL, requests are not logged

    # ------------------------------------------------------------------ helpers
    def _send(self, status: int, body: bytes, ctype: str = "text/plain; charset=utf-8") -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Content-Security-Policy", CSP)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _authorized(self) -> tuple[bool, str, dict[str, list[str]]]:
        parts = urlsplit(self.path)
        query = parse_qs(parts.query)
        c = self.console
        host = (self.headers.get("Host") or "").strip()
        if host not in (f"{c.host}:{c.port}", f"localhost:{c.port}"):
            return False, parts.path, query
        given = (query.get("token") or [""])[0] or self.headers.get("X-Smms-Token", "")
        ok = hmac.compare_digest(given.encode(), c.token.encode())
        return ok, parts.path, query

    def _forbidden(self) -> None:
        self._send(HTTPStatus.FORBIDDEN,
                   b"<!doctype html><title>403</title><p>403 Forbidden: this console needs the "
                   b"access token of the URL that smms printed.</p>", "text/html; charset=utf-8")

    # ------------------------------------------------------------------ verbs
    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        ok, path, _ = self._authorized()
        if not ok:
            self._forbidden()
            return
        c = self.console
        if path in ("/", "/index.html"):
            page = c.files["index.html"].replace(b"__QUERY__", f"?token={c.token}".encode())
            self._send(HTTPStatus.OK, page, CONTENT_TYPES[".html"])
        elif path.startswith("/static/"):
            name = path[len("/static/"):]
            data = c.files.get(name)
            if data is None:
                self._send(HTTPStatus.NOT_FOUND, b"not found")
            else:
                self._send(HTTPStatus.OK, data, CONTENT_TYPES["." + name.rsplit(".", 1)[-1]])
        elif path in ("/api/meta", "/api/series"):
            data = c.json_of(path[len("/api/"):])
            if data is None:
                self._send(HTTPStatus.NOT_FOUND, b"no series: a live feed streams /api/events")
            else:
                self._send(HTTPStatus.OK, data, "application/json")
        elif path == "/api/events":
            self._events()
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found")

    do_HEAD = do_GET

    def do_POST(self) -> None:  # noqa: N802 - stdlib name
        ok, path, _ = self._authorized()
        if not ok:
            self._forbidden()
            return
        if path != "/api/command":
            self._send(HTTPStatus.NOT_FOUND, b"not found")
            return
        from smms.console.commands import CommandError

        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if not 0 < length <= MAX_BODY:
            self.close_connection = True  # the unread body must not be taken as a request
            self._send(HTTPStatus.BAD_REQUEST, b"a JSON body of at most 64 KiB is needed")
            return
        body = self.rfile.read(length)
        c = self.console
        if c.commands is None:
            self._send(HTTPStatus.CONFLICT, b"this console has no command sink (a replay)")
            return
        if not json_depth_ok(body):
            self._send(HTTPStatus.BAD_REQUEST, f"a command is a flat JSON object (this body "
                       f"nests deeper than {MAX_JSON_DEPTH} levels)".encode())
            return
        try:
            sent = c.commands.send(json.loads(body))
        except (ValueError, CommandError, RecursionError) as exc:  # JSONDecodeError: ValueError
            self._send(HTTPStatus.BAD_REQUEST, str(exc).encode())
            return
        self._send(HTTPStatus.OK, json.dumps(sent).encode(), "application/json")

    def _events(self) -> None:
        c = self.console
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        try:
            self.wfile.write(f"event: hello\ndata: {json.dumps({'mode': c.feed.mode})}\n\n"
                             .encode())
            self.wfile.flush()
            idle = 0.0
            while not c._stop.wait(c.period):
                snap = c.feed.snapshot()
                if snap is not None:
                    data = json.dumps(snap, separators=(",", ":"), allow_nan=False)
                    self.wfile.write(f"event: snapshot\ndata: {data}\n\n".encode())
                    self.wfile.flush()
                else:
                    idle += c.period
                    if idle >= 5.0:
                        idle = 0.0
                        self.wfile.write(b": ping\n\n")
                        self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, OSError):
            return
