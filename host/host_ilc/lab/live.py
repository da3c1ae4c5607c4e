"""The live view of a run: a local web page with the trial as it plays, the MAER by trial and an Abort button.

Three pieces, all standard library:

:class:`LiveHub`
    What the run has published, kept as a *snapshot* (what a browser that connects now must be shown: the run's
    header, the history of trials, the trial playing with its frames so far, the device's state and events) and
    fanned out as messages to each connected browser through its own bounded queue.  The learning loop only ever
    calls the hub's methods: each is one JSON encoding and a non-blocking put per client, under a lock that no
    network I/O ever holds.  A client whose queue is full (a slow or stalled browser) is dropped, never waited
    for; its browser reconnects and gets a fresh snapshot.
:class:`LiveServer`
    :class:`http.server.ThreadingHTTPServer` on its own threads: the page (``live_page/``, with the vendored
    uPlot), the stream of messages as server-sent events (``/events``), the snapshot as JSON (``/state``) and
    ``POST /abort``.  The stream and the abort need the run's token (:attr:`LiveServer.token`, in the URL the
    terminal prints); every socket has a timeout, request bodies are bounded, connections are capped, and only
    the listed paths exist (nothing is read from the disk by a request's path).
:class:`LiveAbort`
    The :class:`KeyboardInterrupt` that :meth:`LiveHub.check_abort` raises in the thread that drives the device
    once Abort was pressed: the run then stops on exactly the path Ctrl-C takes (the device aborts the trial,
    output 0 and feet off; the saved trials stay; ``--resume`` continues).

Nothing on the page can start a trial or change a voltage: the server has no such endpoint.

The hub's API, for a loop that drives trials (``learn``, ``identify``; ``crawl`` can feed it the same way; units
s, cm, kV; arrays are anything numpy can read):

- ``run_started(header)``: once per run; ``header`` is a dict with ``kind`` (``"learn"``, ``"identify"``, …),
  ``title``, ``t`` and ``y_d`` (the knot grid and the desired displacement, ``y_d`` may be None), and where known
  ``floor_maer``, ``target_maer``, ``noise_floor_maer``, ``noise_maer``, ``v_min_kv``, ``v_max_kv``, ``trials``,
  ``law``, ``port``, ``firmware``, ``run_dir``, ``rows`` (trials already played: a resumed run);
- ``trial_started(itn, attempt, t, volts, feet=(), label=None)``: the trial about to play (its LUT in kV and the
  foot events ``(knot, mask)``), sent before its upload: the trial's state is ``"uploading"``;
- ``trial_phase(phase)``: the trial's state on the device, confirmed by its reply: ``"armed"`` (ARM acknowledged)
  and ``"playing"`` (TRIAL_STARTED); then its row's status (``trial_ended``), or ``"aborted"`` / ``"stopped"``;
- ``frames(t, x)``: frames of the trial playing, on trial time (device s after knot 0), as they arrive;
- ``status(phase, **fields)``: where the run stands (``phase``: ``"preparing"``, ``"playing"``, ``"resting"``;
  ``itn``, ``last_itn``, ``attempt``, ``elapsed_s``, ``duration_s``, ``eta_s``);
- ``clock(fit)``: the clock sync's figures (offset_s, drift_ppm, residual_rms_s, rtt_min_s, samples_used);
- ``device_event(name, **fields)``: what the device reported (FOOT, TRIAL_DONE, a reset);
- ``trial_ended(row, y=None, banner=None)``: the trial's row (``itn``, ``attempt``, ``status``, ``maer``,
  ``true_maer``, ``reason``, …) and its aligned displacement on the knot grid;
- ``banner(level, text)``: a banner on the page (``"fault"``, ``"warning"``, ``"info"``; None clears it);
- ``stopped(text, summary=None, interrupted=False)``: the run is over, or was interrupted (Ctrl-C, Abort);
- ``check_abort()``: raise :class:`LiveAbort` if Abort was pressed; call it at least every 0.25 s while a trial
  plays and between trials.

:class:`TrialWatch` feeds one trial to the hub (the frames while it plays, from a source with ``live_frames``).
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import math
import queue
import secrets
import socket
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from host_ilc.errors import HostILCError

#: ``--live`` without an address.
DEFAULT_ADDRESS = "127.0.0.1:8765"
#: Messages a browser may fall behind by before it is dropped (it reconnects and gets a fresh snapshot).
CLIENT_QUEUE = 256
#: Browsers streaming at once (more are answered 503).
MAX_CLIENTS = 8
#: Connections served at once, of any kind (more are closed unanswered).
MAX_CONNECTIONS = 32
#: Largest request body, bytes (the abort request carries none).
MAX_BODY = 1024
#: Seconds a connection may stay silent (request) or unread (stream) before it is dropped.
SOCKET_TIMEOUT_S = 10.0
#: Seconds between keep-alive comments on an idle stream.
KEEPALIVE_S = 15.0
#: Device events kept in the snapshot.
MAX_EVENTS = 50
#: A trial's states before it ends, in order: uploaded (and verified, the clock synced), armed, playing.
IN_PROGRESS = ("uploading", "armed", "playing")
#: The page's files, by the path that serves them (nothing else is served).
PAGE_FILES = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
    "/uPlot.iife.min.js": ("uPlot.iife.min.js", "text/javascript; charset=utf-8"),
    "/uPlot.min.css": ("uPlot.min.css", "text/css; charset=utf-8"),
    "/uPlot.LICENSE": ("uPlot.LICENSE", "text/plain; charset=utf-8"),
}
_END = object()  # the stream's last message


class LiveError(HostILCError, ValueError):
    """A live view that cannot be served as asked (a bad address, a port in use, a remote address not allowed)."""


class LiveAbort(KeyboardInterrupt):
    """Abort was pressed on the live view: stop as Ctrl-C stops (the device aborts; the run can be resumed)."""


def page_text(name: str) -> str:
    """A file of the page (``live_page/NAME``), as shipped in the package."""
    return (resources.files("host_ilc.lab") / "live_page" / name).read_text(encoding="utf-8")


def numbers(values, decimals: int = 6) -> list:
    """``values`` as a JSON-ready list of floats rounded to ``decimals``; NaN and infinities become None."""
    import numpy as np

    a = np.round(np.asarray(values, dtype=float).ravel(), decimals)
    out = a.tolist()
    if not np.all(np.isfinite(a)):
        out = [v if math.isfinite(v) else None for v in out]
    return out


def _clean(value):
    """A JSON-ready copy of ``value`` (numpy scalars and arrays, NaN as None)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):  # numpy
        return _clean(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def encode(message: dict) -> bytes:
    """One message as compact JSON (no newline inside: one SSE data line)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode("utf-8")


class _Client:
    def __init__(self, size: int):
        self.queue: queue.Queue = queue.Queue(maxsize=size)
        self.lagging = False

    def offer(self, payload) -> bool:
        """Queue ``payload`` without waiting; True when this put found the queue full (the client is dropped)."""
        if self.lagging:
            return False
        try:
            self.queue.put_nowait(payload)
            return False
        except queue.Full:
            self.lagging = True
            return True


class LiveHub:
    """The run's state for the live view, and its fan-out to browsers (see the module docstring)."""

    def __init__(self, client_queue: int = CLIENT_QUEUE, max_clients: int = MAX_CLIENTS):
        self._lock = threading.Lock()
        self._clients: list[_Client] = []
        self._client_queue = client_queue
        self._max_clients = max_clients
        self._seq = 0
        self.state: dict = {
            "header": None,
            "rows": [],
            "trial": None,
            "previous": None,
            "status": None,
            "clock": None,
            "events": [],
            "banner": None,
            "stop": None,
            "abort": None,
        }
        self.abort_requested = threading.Event()
        self.closed = False
        #: counters for tests and the bench: messages published, clients dropped for lagging, streams served
        self.stats = {"messages": 0, "dropped_clients": 0, "streams": 0, "publish_s": 0.0}

    # ------------------------------------------------------------ publishing (the run's side: never blocks)
    def publish(self, kind: str, data: dict) -> None:
        """Apply a message to the snapshot and offer it to every client; never waits for one."""
        t0 = time.perf_counter()
        data = _clean(data)
        with self._lock:
            self._seq += 1
            message = {"kind": kind, "seq": self._seq, **data}
            payload = encode(message)
            self._apply(kind, data)
            for client in self._clients:
                self.stats["dropped_clients"] += client.offer(payload)
            self.stats["messages"] += 1
        self.stats["publish_s"] += time.perf_counter() - t0

    def _apply(self, kind: str, data: dict) -> None:
        """The snapshot after ``data`` (the page's app.js applies the same messages the same way)."""
        s = self.state
        if kind == "run":
            s.update(header=data["header"], rows=list(data["header"].get("rows") or []), trial=None, previous=None,
                     stop=None, banner=None)  # fmt: skip
        elif kind == "trial":
            old = s["trial"]
            if old is not None and old.get("y") is not None and old.get("status") == "ok":
                s["previous"] = {"itn": old["itn"], "y": old["y"]}
            s["trial"] = {**data, "frames_t": [], "frames_x": [], "y": None, "status": "uploading"}
        elif kind == "phase":
            if s["trial"] is not None and s["trial"].get("status") in IN_PROGRESS:
                s["trial"]["status"] = data["phase"]
        elif kind == "frames":
            if s["trial"] is not None:
                s["trial"]["frames_t"].extend(data["t"])
                s["trial"]["frames_x"].extend(data["x"])
        elif kind == "status":
            s["status"] = data
        elif kind == "clock":
            s["clock"] = data
        elif kind == "event":
            s["events"] = [*s["events"][-(MAX_EVENTS - 1) :], data]
            if s["trial"] is not None and data["name"] in ("FOOT", "TRIAL_DONE"):
                s["trial"]["feet_now"] = data.get("state", 0) if data["name"] == "FOOT" else 0
        elif kind == "trial_end":
            s["rows"].append(data["row"])
            if s["trial"] is not None:
                s["trial"]["y"] = data.get("y")
                s["trial"]["status"] = data["row"].get("status")
            # a fault's banner stays until the run ends; a failed trial's warning until the next trial ends
            kept = s["banner"] if s["banner"] and s["banner"].get("level") == "fault" else None
            s["banner"] = data.get("banner") or kept
        elif kind == "banner":
            s["banner"] = data.get("banner")
        elif kind == "stop":
            s["stop"] = data
            if s["trial"] is not None and s["trial"].get("status") in IN_PROGRESS:
                s["trial"]["status"] = "aborted" if data.get("interrupted") else "stopped"
        elif kind == "abort":
            s["abort"] = data

    def run_started(self, header: dict) -> None:
        self.publish("run", {"header": header})

    def trial_started(self, itn: int, attempt: int, t, volts, feet=(), label: str | None = None) -> None:
        duration = float(t[-1]) if len(t) else 0.0
        self.publish(
            "trial",
            {"itn": int(itn), "attempt": int(attempt), "label": label, "t": numbers(t, 5), "volts": numbers(volts, 5),
             "feet": [[int(k), int(m)] for k, m in feet], "duration_s": duration},
        )  # fmt: skip

    def trial_phase(self, phase: str) -> None:
        """The trial's state on the device (``"armed"``, ``"playing"``), as its reply confirmed it."""
        if phase not in IN_PROGRESS:
            raise ValueError(f"trial phase {phase!r}: one of {', '.join(IN_PROGRESS)}")
        self.publish("phase", {"phase": phase})

    def frames(self, t, x) -> None:
        if len(t):
            self.publish("frames", {"t": numbers(t, 4), "x": numbers(x, 6)})

    def status(self, phase: str, **fields) -> None:
        """Where the run stands: ``phase`` (``"preparing"``, ``"playing"``, ``"resting"``) and what else is known
        (``itn``, ``last_itn``, ``attempt``, ``elapsed_s``, ``duration_s``, ``eta_s``: a
        :class:`host_ilc.lab.learn.Status`'s fields)."""
        self.publish("status", {"phase": phase, **fields})

    def clock(self, fit) -> None:
        """The clock sync's figures (a :class:`~host_ilc.device.clocksync.ClockFit`, or its dict as trials store it)."""
        figures = clock_figures(fit)
        if figures is not None:
            self.publish("clock", figures)

    def device_event(self, name: str, **fields) -> None:
        self.publish("event", {"name": name, "host_s": time.time(), **fields})

    def trial_ended(self, row: dict, y=None, banner: dict | None = None) -> None:
        self.publish("trial_end", {"row": row, "y": None if y is None else numbers(y, 6), "banner": banner})

    def banner(self, level: str | None, text: str | None = None) -> None:
        self.publish("banner", {"banner": None if level is None else {"level": level, "text": text}})

    def stopped(self, text: str, summary: dict | None = None, interrupted: bool = False) -> None:
        self.publish("stop", {"text": text, "interrupted": interrupted, "summary": summary})

    # ------------------------------------------------------------ abort
    def request_abort(self, by: str = "the live view") -> bool:
        """Ask the run to stop (the server calls this for ``POST /abort``); False once the run has stopped."""
        if self.state["stop"] is not None or self.closed:
            return False
        first = not self.abort_requested.is_set()
        self.abort_requested.set()
        if first:
            self.publish("abort", {"requested": True, "by": by, "host_s": time.time()})
        return True

    def check_abort(self) -> None:
        """Raise :class:`LiveAbort` in the caller (the thread driving the device) once Abort was pressed."""
        if self.abort_requested.is_set():
            raise LiveAbort("Abort pressed on the live view")

    # ------------------------------------------------------------ the server's side
    def _copy(self) -> dict:
        """A shallow copy of the state, under the lock: published values never change, only the lists grow."""
        s = self.state
        snap = {**s, "rows": list(s["rows"]), "events": list(s["events"])}
        if s["trial"] is not None:
            tr = s["trial"]
            snap["trial"] = {**tr, "frames_t": list(tr["frames_t"]), "frames_x": list(tr["frames_x"])}
        return snap

    def subscribe(self) -> tuple[_Client, bytes] | None:
        """A new client and the snapshot message to send it first; None when too many stream already."""
        with self._lock:
            if self.closed or len(self._clients) >= self._max_clients:
                return None
            client = _Client(self._client_queue)
            self._clients.append(client)
            self.stats["streams"] += 1
            snap, seq = self._copy(), self._seq
        # encoded outside the lock: the run never waits for a large snapshot's encoding
        return client, encode({"kind": "snapshot", "seq": seq, "state": snap})

    def snapshot_message(self) -> bytes:
        """The snapshot message (what ``/state`` answers)."""
        with self._lock:
            snap, seq = self._copy(), self._seq
        return encode({"kind": "snapshot", "seq": seq, "state": snap})

    def snapshot(self) -> dict:
        """The state as a browser that connects now sees it (a copy)."""
        return json.loads(self.snapshot_message())["state"]

    def unsubscribe(self, client: _Client) -> None:
        with self._lock:
            if client in self._clients:
                self._clients.remove(client)

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def close(self) -> None:
        """End every stream (after what is queued); no client can subscribe any more."""
        with self._lock:
            self.closed = True
            for client in self._clients:
                try:
                    client.queue.put_nowait(_END)
                except queue.Full:
                    client.lagging = True


# ---------------------------------------------------------------- what learn and identify feed it
class TrialWatch:
    """One trial's feed to the hub: ``watch(timing, fit)`` for :func:`host_ilc.lab.trial.run_trial`, and
    :meth:`trial_ended` once it is saved.

    Each beat while the trial plays (at most every ``every_s``) it publishes the frames the measurement source has
    so far (a source with ``live_frames(link)``, which returns a :class:`~host_ilc.measurement.base.Measurement` of the
    frames so far or None), placed on trial time as ``learn`` aligns them (by the sync pulse, else by
    timestamps), the FOOT events the device reported, and the clock sync's figures.  When the trial ends, the
    frames the beats did not reach (all of them, for a source without ``live_frames``) follow.
    """

    def __init__(self, hub: LiveHub, source, link, every_s: float = 0.1):
        self.hub, self.source, self.link, self.every_s = hub, source, link, every_s
        self._peek = getattr(source, "live_frames", None)
        self._tau = -math.inf
        self._seen: set = set()
        self._at = -math.inf
        self._fit = None
        self.streamed = 0  # frames published while the trial played

    def __call__(self, timing, fit=None) -> None:
        now = time.monotonic()
        if now - self._at < self.every_s:
            return
        self._at = now
        self._events(self.link.events)
        if fit is not None and self._fit is not fit:
            self._fit = fit
            self.hub.clock(fit)
        if self._peek is None:
            return
        m = self._peek(self.link)
        if m is None or len(m.t) == 0:
            return
        method = "sync" if m.sync_t is not None else "timestamps"
        if method == "timestamps" and m.host_offset_s is None:
            return
        from host_ilc.measurement.base import frames_on_trial_time

        tau, x = frames_on_trial_time(m, timing, method)
        new = tau > self._tau
        if new.any():
            self.hub.frames(tau[new], x[new])
            self._tau = float(tau[new][-1])
            self.streamed += int(new.sum())

    def phase(self, name: str) -> None:
        """``on_phase`` for :func:`~host_ilc.lab.trial.run_trial`: the trial armed, then playing."""
        self.hub.trial_phase(name)

    def _events(self, frames) -> None:
        for frame in list(frames):
            name = frame.name if hasattr(frame, "name") else frame.get("name")
            if name != "FOOT":
                continue
            fields = dict(frame.fields) if hasattr(frame, "fields") else {k: v for k, v in frame.items() if k != "name"}
            key = (fields.get("sample"), fields.get("state"), getattr(frame, "seq", fields.get("seq")))
            if key not in self._seen:
                self._seen.add(key)
                self.hub.device_event("FOOT", **{k: v for k, v in fields.items() if k in ("sample", "state")})

    def trial_ended(self, res, row: dict) -> None:
        """The trial is saved: its frames (if none streamed), the device's last events, its row and banner."""
        self._events(res.events)
        if res.frames is not None:  # what the beats did not stream (all of it, for a source without live_frames)
            tau, x = res.frames
            rest = tau > self._tau
            if rest.any():
                self.hub.frames(tau[rest], x[rest])
        if res.clock:
            self.hub.clock(res.clock)
        if res.done:
            self.hub.device_event("TRIAL_DONE", **res.done)
        if res.fault == "DeviceReset":
            self.hub.device_event("RESET", reason=res.reason)
        self.hub.trial_ended(row, res.y, failure_banner(res))


def clock_figures(fit) -> dict | None:
    """The clock sync's figures for the page (a :class:`~host_ilc.device.clocksync.ClockFit` or its dict)."""
    if fit is None:
        return None
    get = fit.get if isinstance(fit, dict) else (lambda k: getattr(fit, k, None))
    return {k: get(k) for k in ("offset_s", "drift_ppm", "residual_rms_s", "rtt_min_s", "samples_used", "method")}


def failure_banner(res) -> dict | None:
    """The banner a failed trial raises: a fault, a reset or host silence (level ``fault``), else a warning."""
    if res.status == "ok":
        return None
    reason = res.reason or "the trial failed"
    done = res.done or {}
    code = done.get("reason")
    if res.port_lost:
        return {"level": "fault", "text": f"the port is gone: {reason}"}
    if res.fault == "DeviceReset" or "reset" in reason.lower():
        return {"level": "fault", "text": f"the device reset: {reason}"}
    if code == 2 or "HOST_SILENT" in reason:
        return {"level": "fault", "text": f"the device heard nothing from the host (host silence): {reason}"}
    if code == 3 or "FAULT" in reason:
        return {"level": "fault", "text": f"the device reported a fault: {reason}"}
    return {"level": "warning", "text": f"ITN {res.trial} failed: {reason}"}


# ---------------------------------------------------------------- the server
def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``[V6]:PORT``, ``:PORT`` or ``PORT`` (then the loopback) as ``(host, port)``."""
    text = text.strip()
    host, port = "127.0.0.1", text
    if text.startswith("["):
        host, sep, port = text[1:].partition("]:")
        if not sep:
            raise LiveError(f"--live {text!r}: write an IPv6 address as [ADDRESS]:PORT")
    elif ":" in text:
        host, _, port = text.rpartition(":")
        host = host or "127.0.0.1"
    try:
        number = int(port)
    except ValueError:
        raise LiveError(f"--live {text!r}: HOST:PORT, e.g. {DEFAULT_ADDRESS}") from None
    if not 0 <= number <= 65535:
        raise LiveError(f"--live {text!r}: the port must be 0 to 65535")
    return host, number


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 16

    def __init__(self, address, handler, live: LiveServer):
        self.live = live
        self._active = 0
        self._active_lock = threading.Lock()
        super().__init__(address, handler)

    def process_request(self, request, client_address):
        with self._active_lock:
            full = self._active >= MAX_CONNECTIONS
            if not full:
                self._active += 1
        if full:  # a flood of connections: closed unanswered rather than a thread each
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except Exception:
            with self._active_lock:
                self._active -= 1
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._active_lock:
                self._active -= 1

    def handle_error(self, request, client_address):
        self.live.errors += 1  # a client that went away mid-answer: nothing to print over the run's lines


class _Server6(_Server):
    address_family = socket.AF_INET6


class _Handler(BaseHTTPRequestHandler):
    server_version = "host-ilc-live"
    sys_version = ""
    protocol_version = "HTTP/1.0"  # one request per connection: no idle keep-alive threads
    timeout = SOCKET_TIMEOUT_S

    def log_message(self, format, *args):  # noqa: A002 (the base class's name)
        pass  # the terminal belongs to the run's lines

    @property
    def live(self) -> LiveServer:
        return self.server.live

    # ------------------------------------------------------------ answers
    def _send(self, status: int, body: bytes, ctype: str = "application/json", extra: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self._security_headers()
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _security_headers(self) -> None:
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")  # the token is in the page's URL
        self.send_header("X-Frame-Options", "DENY")
        self.send_header(
            "Content-Security-Policy",
            "default-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; frame-ancestors 'none'",
        )

    def _json(self, status: int, obj: dict) -> None:
        self._send(status, json.dumps(obj).encode("utf-8"))

    def _refuse(self, status: HTTPStatus, why: str) -> None:
        self.live.refused[int(status)] = self.live.refused.get(int(status), 0) + 1
        self._json(int(status), {"error": why})

    def _host_ok(self) -> bool:
        """On the loopback, only loopback names in the Host header (a DNS-rebinding page carries its own)."""
        if not self.live.loopback:
            return True
        host = (self.headers.get("Host") or "").strip()
        name = host[1:].partition("]")[0] if host.startswith("[") else host.rpartition(":")[0] or host
        return name in ("127.0.0.1", "localhost", "::1") or is_loopback(name)

    def _token_ok(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode("utf-8"), self.live.token.encode("utf-8"))

    # ------------------------------------------------------------ methods
    def do_GET(self) -> None:
        if not self._host_ok():
            return self._refuse(HTTPStatus.FORBIDDEN, "unexpected Host header")
        parts = urlsplit(self.path)
        query = parse_qs(parts.query)
        token = (query.get("token") or [None])[-1]
        if parts.path in PAGE_FILES:
            name, ctype = PAGE_FILES[parts.path]
            return self._send(200, self.live.files[name], ctype)
        if parts.path in ("/events", "/state"):
            if not self._token_ok(token):
                return self._refuse(HTTPStatus.FORBIDDEN, "this run's token is missing or wrong")
            if parts.path == "/state":
                return self._send(200, self.live.hub.snapshot_message())
            return self._stream()
        if parts.path == "/favicon.ico":
            return self._send(204, b"", "image/x-icon")
        return self._refuse(HTTPStatus.NOT_FOUND, "no such page")

    def do_HEAD(self) -> None:
        self._refuse(HTTPStatus.METHOD_NOT_ALLOWED, "GET or POST")

    def do_POST(self) -> None:
        if not self._host_ok():
            return self._refuse(HTTPStatus.FORBIDDEN, "unexpected Host header")
        if self.headers.get("Transfer-Encoding"):
            self.close_connection = True
            return self._refuse(HTTPStatus.LENGTH_REQUIRED, "give a Content-Length")
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if length < 0 or length > MAX_BODY:
            self.close_connection = True  # the body is never read
            return self._refuse(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"a body of at most {MAX_BODY} bytes")
        if length:
            self.rfile.read(length)  # bounded, and under the socket's timeout
        if urlsplit(self.path).path != "/abort":
            return self._refuse(HTTPStatus.NOT_FOUND, "no such endpoint")
        if not self._token_ok(self.headers.get("X-Live-Token")):
            return self._refuse(HTTPStatus.FORBIDDEN, "this run's token is missing or wrong")
        if not self.live.hub.request_abort(f"the live view ({self.client_address[0]})"):
            return self._json(409, {"error": "the run has already stopped"})
        self.live.aborts += 1
        return self._json(200, {"abort": "requested"})

    def _stream(self) -> None:
        got = self.live.hub.subscribe()
        if got is None:
            return self._refuse(HTTPStatus.SERVICE_UNAVAILABLE, f"at most {MAX_CLIENTS} live views at once")
        client, snapshot = got
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream; charset=utf-8")
            self._security_headers()
            self.end_headers()
            self.wfile.write(b"retry: 1000\n\ndata: " + snapshot + b"\n\n")
            while True:
                try:
                    first = client.queue.get(timeout=KEEPALIVE_S)
                except queue.Empty:
                    self.wfile.write(b": keep-alive\n\n")
                    continue
                batch = [first]
                while True:  # what else is queued: one write
                    try:
                        batch.append(client.queue.get_nowait())
                    except queue.Empty:
                        break
                end = any(p is _END for p in batch)
                data = b"".join(b"data: " + p + b"\n\n" for p in batch if p is not _END)
                if data:
                    self.wfile.write(data)
                if end or (client.lagging and client.queue.empty()):
                    break  # the run is over, or this browser fell behind: it reconnects for a fresh snapshot
        except OSError:  # the browser went away or stopped reading (the socket's timeout)
            pass
        finally:
            self.live.hub.unsubscribe(client)
            self.close_connection = True


class LiveServer:
    """The live view's web server, on its own daemon threads (see the module docstring).

    ``LiveServer(hub, "127.0.0.1", 8765)`` serves at once; :attr:`url` (with the token) is what to open. A port
    of 0 takes a free one.  Binding an address that is not the loopback needs ``allow_remote=True``; :attr:`warning`
    then says what that exposes.
    """

    def __init__(self, hub: LiveHub, host: str = "127.0.0.1", port: int = 8765, allow_remote: bool = False,
                 token: str | None = None):  # fmt: skip
        self.hub = hub
        self.loopback = is_loopback(host)
        if not self.loopback and not allow_remote:
            raise LiveError(
                f"--live {host}:{port} is not a loopback address: anyone who can reach it could watch the run. "
                "Add --live-allow-remote to serve it there anyway, or serve 127.0.0.1 and tunnel to it "
                "(ssh -L 8765:127.0.0.1:8765 HOST)"
            )
        self.warning = (
            None
            if self.loopback
            else f"warning: the live view listens on {host}:{port}, beyond this machine: whoever has its URL with the "
            "token can watch the run and press Abort (nobody can start a trial or change a voltage from it)"
        )
        self.token = token or secrets.token_urlsafe(18)
        self.files = {name: page_text(name).encode("utf-8") for name, _ctype in PAGE_FILES.values()}
        self.refused: dict[int, int] = {}
        self.errors = 0
        self.aborts = 0
        cls = _Server6 if ":" in host else _Server
        try:
            self.httpd = cls((host, port), _Handler, self)
        except OSError as exc:
            hint = (
                f"the port is in use (another live view?): give another, e.g. --live {host}:{port + 1}"
                if port and exc.errno in (98, 48)
                else "give another address"
            )
            raise LiveError(f"--live {host}:{port}: cannot listen there ({exc.strerror or exc}); {hint}") from None
        self.host = host
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.25}, name="host-ilc live view", daemon=True
        )
        self._thread.start()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/?token={self.token}"

    def close(self, drain_s: float = 1.0) -> None:
        """End the streams (letting each send what is queued, for at most ``drain_s``) and stop serving."""
        self.hub.close()
        deadline = time.monotonic() + drain_s
        while self.hub.clients and time.monotonic() < deadline:
            time.sleep(0.02)
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
