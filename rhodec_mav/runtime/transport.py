"""Publish/subscribe, query and liveliness for the runtime: over zenoh, or in memory for tests.

:class:`Transport` is the small interface the agent and the ground station use:

* ``put(key, payload)``; ``subscribe(keyexpr, callback(key, payload))``;
* ``queryable(keyexpr, handler(key, payload) -> reply payload | None)`` and
  ``query(selector, payload, timeout) -> [(key, reply payload)]``;
* ``declare_token(key)`` (liveliness), ``subscribe_liveliness(keyexpr, callback(key, alive))``
  (with the tokens already alive reported first) and ``alive(keyexpr, timeout) -> [key]``;
* ``close()`` — idempotent; :class:`Transport` is a context manager and every process uses it
  as one, so sessions are always closed (an open zenoh session with a callback subscriber
  hangs interpreter exit).

Callbacks run on the transport's threads; receivers only queue what they get.

:class:`ZenohTransport` opens an embedded zenoh session. By default: peer mode, listening on
the given endpoints, connecting to the given endpoints, multicast scouting off (so nothing is
discovered that was not named). A zenoh JSON5 configuration file (TLS, user/password
authentication, access control, client mode with a router, ...) can be given instead; the
explicit endpoints are then added on top of it only if given.

:class:`MemoryBus` / :class:`MemoryTransport` deliver synchronously in-process with the same
key-expression matching (``*`` one chunk, ``**`` any number of chunks).
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

log = logging.getLogger(__name__)

Callback = Callable[[str, bytes], None]
LivelinessCallback = Callable[[str, bool], None]
QueryHandler = Callable[[str, bytes], bytes | None]


class TransportError(RuntimeError):
    """The transport cannot be opened or used (bad endpoint, bad config file)."""


class Handle(Protocol):
    def undeclare(self) -> None: ...


def undeclare_all(handles: list[Handle]) -> None:
    """Undeclare ``handles`` in reverse order of declaration and empty the list; a handle that
    fails (its session already gone) does not stop the others."""
    for h in reversed(handles):
        try:
            h.undeclare()
        except Exception:  # noqa: BLE001
            pass
    handles.clear()


class Transport:
    """Base class (see module docstring); subclasses implement the operations."""

    def put(self, key: str, payload: bytes) -> None:
        raise NotImplementedError

    def subscribe(self, keyexpr: str, callback: Callback) -> Handle:
        raise NotImplementedError

    def queryable(self, keyexpr: str, handler: QueryHandler) -> Handle:
        raise NotImplementedError

    def query(self, selector: str, payload: bytes = b"", timeout: float = 1.0
              ) -> list[tuple[str, bytes]]:
        raise NotImplementedError

    def declare_token(self, key: str) -> Handle:
        raise NotImplementedError

    def subscribe_liveliness(self, keyexpr: str, callback: LivelinessCallback) -> Handle:
        raise NotImplementedError

    def alive(self, keyexpr: str, timeout: float = 1.0) -> list[str]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _safe(fn: Callable[..., Any], *args: Any) -> Any:  # noqa: ANN401
    """Run a user callback; a callback error must not kill the transport thread."""
    try:
        return fn(*args)
    except Exception:  # noqa: BLE001
        import traceback

        traceback.print_exc()
        return None


# ---- zenoh -----------------------------------------------------------------------------------


def zenoh_config(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | Path | None = None,
    mode: str = "peer",
    multicast_scouting: bool = False,
) -> Any:  # noqa: ANN401 - zenoh.Config
    """The zenoh configuration of a runtime process (module docstring)."""
    import zenoh

    if config_file:
        path = Path(config_file)
        if not path.is_file():
            raise TransportError(f"zenoh config file {path}: no such file")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own ZError
            raise TransportError(f"zenoh config file {path}: {exc}") from None
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps(mode))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    try:
        if listen or not config_file:
            cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect or not config_file:
            cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except Exception as exc:  # noqa: BLE001
        raise TransportError(f"bad zenoh endpoint in {list(listen) + list(connect)}: {exc}"
                             ) from None
    return cfg


def check_endpoint(endpoint: str) -> str:
    """Validate a zenoh locator such as ``tcp/127.0.0.1:7447`` (one-line error otherwise)."""
    proto, sep, rest = endpoint.partition("/")
    if not sep or proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream"):
        raise TransportError(f"zenoh endpoint {endpoint!r} must look like tcp/127.0.0.1:7447")
    if proto != "unixsock-stream":
        host, colon, port = rest.rpartition(":")
        if not colon or not host or not port.split("#")[0].isdigit():
            raise TransportError(f"zenoh endpoint {endpoint!r} must look like tcp/HOST:PORT")
    return endpoint


class ZenohTransport(Transport):
    """A zenoh session (see :func:`zenoh_config` for the arguments)."""

    def __init__(
        self,
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        config_file: str | Path | None = None,
        mode: str = "peer",
        multicast_scouting: bool = False,
    ) -> None:
        import zenoh

        for e in (*listen, *connect):
            check_endpoint(e)
        cfg = zenoh_config(listen, connect, config_file, mode, multicast_scouting)
        try:
            self._session = zenoh.open(cfg)
        except Exception as exc:  # noqa: BLE001
            raise TransportError(f"cannot open zenoh session ({exc})") from None
        self._zenoh = zenoh
        self._lock = threading.Lock()
        self._entities: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._closed = False

    def _keep(self, entity: Any) -> Any:  # noqa: ANN401
        with self._lock:
            self._entities.append(entity)
        return entity

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._session.declare_publisher(key)
                self._publishers[key] = pub
        pub.put(payload)

    def subscribe(self, keyexpr: str, callback: Callback) -> Handle:
        def on_sample(sample: Any) -> None:  # noqa: ANN401
            _safe(callback, str(sample.key_expr), sample.payload.to_bytes())

        return self._keep(self._session.declare_subscriber(keyexpr, on_sample))

    def queryable(self, keyexpr: str, handler: QueryHandler) -> Handle:
        def on_query(query: Any) -> None:  # noqa: ANN401
            payload = query.payload.to_bytes() if query.payload is not None else b""
            key = str(query.key_expr)
            reply = _safe(handler, key, payload)
            if reply is not None:
                try:
                    query.reply(query.key_expr, reply)
                except Exception:  # noqa: BLE001 - the querier may be gone
                    pass

        return self._keep(self._session.declare_queryable(keyexpr, on_query))

    def query(self, selector: str, payload: bytes = b"", timeout: float = 1.0
              ) -> list[tuple[str, bytes]]:
        out: list[tuple[str, bytes]] = []
        replies = self._session.get(selector, payload=payload or None, timeout=timeout)
        for r in replies:
            if r.ok is not None:
                out.append((str(r.ok.key_expr), r.ok.payload.to_bytes()))
        return out

    def declare_token(self, key: str) -> Handle:
        return self._keep(self._session.liveliness().declare_token(key))

    def subscribe_liveliness(self, keyexpr: str, callback: LivelinessCallback) -> Handle:
        put = self._zenoh.SampleKind.PUT

        def on_sample(sample: Any) -> None:  # noqa: ANN401
            _safe(callback, str(sample.key_expr), sample.kind == put)

        return self._keep(
            self._session.liveliness().declare_subscriber(keyexpr, on_sample, history=True))

    def alive(self, keyexpr: str, timeout: float = 1.0) -> list[str]:
        out = []
        for r in self._session.liveliness().get(keyexpr, timeout=timeout):
            if r.ok is not None:
                out.append(str(r.ok.key_expr))
        return sorted(set(out))

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            entities = list(self._entities) + list(self._publishers.values())
            self._entities.clear()
            self._publishers.clear()
        for e in entities:
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        try:
            self._session.close()
        except Exception:  # noqa: BLE001
            pass


# ---- in memory --------------------------------------------------------------------------------


def key_matches(keyexpr: str, key: str) -> bool:
    """Does the concrete ``key`` match ``keyexpr`` (``*`` = one chunk, ``**`` = any chunks)?"""
    pat, parts = keyexpr.split("/"), key.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(pat):
            return j == len(parts)
        if pat[i] == "**":
            return any(match(i + 1, k) for k in range(j, len(parts) + 1))
        if j == len(parts):
            return False
        return (pat[i] == "*" or pat[i] == parts[j]) and match(i + 1, j + 1)

    return match(0, 0)


class _MemHandle:
    def __init__(self, remove: Callable[[], None]) -> None:
        self._remove = remove
        self._done = False

    def undeclare(self) -> None:
        if not self._done:
            self._done = True
            self._remove()


class MemoryBus:
    """The shared medium of :class:`MemoryTransport` s (one per test)."""

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.subs: list[tuple[object, str, Callback]] = []
        self.queryables: list[tuple[object, str, QueryHandler]] = []
        self.tokens: dict[object, list[str]] = {}
        self.live_subs: list[tuple[object, str, LivelinessCallback]] = []
        self.dropped: Callable[[str, bytes], bool] | None = None  # fault hook for tests

    def transport(self) -> MemoryTransport:
        return MemoryTransport(self)


class MemoryTransport(Transport):
    """In-process transport on a :class:`MemoryBus`; delivery is synchronous."""

    def __init__(self, bus: MemoryBus) -> None:
        self.bus = bus
        self._handles: list[_MemHandle] = []
        self._closed = False

    def _handle(self, lst: list[Any], item: Any) -> Handle:  # noqa: ANN401
        with self.bus.lock:
            lst.append(item)

        def remove() -> None:
            with self.bus.lock:
                if item in lst:
                    lst.remove(item)

        h = _MemHandle(remove)
        self._handles.append(h)
        return h

    def put(self, key: str, payload: bytes) -> None:
        if self._closed:
            return
        if self.bus.dropped is not None and self.bus.dropped(key, payload):
            return
        with self.bus.lock:
            subs = [cb for _, kx, cb in self.bus.subs if key_matches(kx, key)]
        for cb in subs:
            _safe(cb, key, bytes(payload))

    def subscribe(self, keyexpr: str, callback: Callback) -> Handle:
        return self._handle(self.bus.subs, (self, keyexpr, callback))

    def queryable(self, keyexpr: str, handler: QueryHandler) -> Handle:
        return self._handle(self.bus.queryables, (self, keyexpr, handler))

    def query(self, selector: str, payload: bytes = b"", timeout: float = 1.0
              ) -> list[tuple[str, bytes]]:
        with self.bus.lock:
            handlers = [h for _, kx, h in self.bus.queryables
                        if key_matches(kx, selector) or key_matches(selector, kx)]
        out = []
        for h in handlers:
            r = _safe(h, selector, bytes(payload))
            if r is not None:
                out.append((selector, bytes(r)))
        return out

    def declare_token(self, key: str) -> Handle:
        marker = object()
        with self.bus.lock:
            self.bus.tokens[marker] = [key]
            subs = [cb for _, kx, cb in self.bus.live_subs if key_matches(kx, key)]
        for cb in subs:
            _safe(cb, key, True)

        def remove() -> None:
            with self.bus.lock:
                self.bus.tokens.pop(marker, None)
                subs2 = [cb for _, kx, cb in self.bus.live_subs if key_matches(kx, key)]
            for cb in subs2:
                _safe(cb, key, False)

        h = _MemHandle(remove)
        self._handles.append(h)
        return h

    def subscribe_liveliness(self, keyexpr: str, callback: LivelinessCallback) -> Handle:
        for key in self.alive(keyexpr):
            _safe(callback, key, True)
        return self._handle(self.bus.live_subs, (self, keyexpr, callback))

    def alive(self, keyexpr: str, timeout: float = 1.0) -> list[str]:
        with self.bus.lock:
            keys = [k for ks in self.bus.tokens.values() for k in ks]
        return sorted({k for k in keys if key_matches(keyexpr, k)})

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for h in reversed(self._handles):
            h.undeclare()
        self._handles.clear()


# ---- fault injection ------------------------------------------------------------------------


class FaultyTransport(Transport):
    """Seeded packet loss and delay on top of another transport (for tests and soak runs).

    Every ``put`` is dropped with probability ``loss``, else delivered after a delay drawn
    uniformly from [0, ``delay``] seconds (so packets may also arrive out of order); every
    reply of a ``query`` is dropped with probability ``loss``. Liveliness is not touched (it is
    the session's own keep-alive). The decisions come from one ``random.Random`` seeded with
    ``(seed, name)``: the keep/drop sequence of a process is reproducible, which packet meets
    which decision depends on the traffic order. Delayed packets still pending at
    :meth:`close` are dropped (counted in ``dropped``); :meth:`close` logs the counts
    (``sent``: puts and query replies that met a decision, ``dropped`` of them, ``delayed``
    puts) at INFO, so a run with injected faults says how many it injected.
    """

    def __init__(self, inner: Transport, *, loss: float = 0.0, delay: float = 0.0,
                 seed: int = 0, name: str = "") -> None:
        import random

        if not 0.0 <= loss < 1.0:
            raise TransportError(f"zenoh loss must be in [0, 1), got {loss}")
        if not delay >= 0.0:
            raise TransportError(f"zenoh delay must be ≥ 0 s, got {delay}")
        self.inner = inner
        self.name = name
        self.loss = float(loss)
        self.delay = float(delay)
        self._rng = random.Random(f"rhodec-zenoh-faults/{seed}/{name}")
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._n = 0
        self._closed = False
        self.sent = 0
        self.dropped = 0
        self.delayed = 0
        self._thread: threading.Thread | None = None
        if self.delay > 0:
            self._thread = threading.Thread(target=self._deliver, name="zenoh-delay",
                                            daemon=True)
            self._thread.start()

    def _draw(self) -> tuple[bool, float]:
        with self._lock:
            lost = self.loss > 0 and self._rng.random() < self.loss
            d = self._rng.random() * self.delay if self.delay > 0 and not lost else 0.0
        return lost, d

    def put(self, key: str, payload: bytes) -> None:
        import heapq
        import time

        lost, d = self._draw()
        with self._lock:
            if self._closed:
                return
            self.sent += 1
            if lost:
                self.dropped += 1
                return
            if d > 0:
                self.delayed += 1
                self._n += 1
                heapq.heappush(self._heap, (time.monotonic() + d, self._n, key, bytes(payload)))
                self._cond.notify()
                return
        self.inner.put(key, payload)

    def _deliver(self) -> None:
        import heapq
        import time

        while True:
            with self._lock:
                while not self._closed and (
                        not self._heap or self._heap[0][0] > time.monotonic()):
                    wait = (self._heap[0][0] - time.monotonic()) if self._heap else 0.5
                    self._cond.wait(max(0.0, min(wait, 0.5)))
                if self._closed:
                    return
                _, _, key, payload = heapq.heappop(self._heap)
            _safe(self.inner.put, key, payload)

    def subscribe(self, keyexpr: str, callback: Callback) -> Handle:
        return self.inner.subscribe(keyexpr, callback)

    def queryable(self, keyexpr: str, handler: QueryHandler) -> Handle:
        return self.inner.queryable(keyexpr, handler)

    def query(self, selector: str, payload: bytes = b"", timeout: float = 1.0
              ) -> list[tuple[str, bytes]]:
        out = []
        for reply in self.inner.query(selector, payload, timeout):
            lost, _ = self._draw()
            with self._lock:
                self.sent += 1
                self.dropped += lost
            if lost:
                continue
            out.append(reply)
        return out

    def declare_token(self, key: str) -> Handle:
        return self.inner.declare_token(key)

    def subscribe_liveliness(self, keyexpr: str, callback: LivelinessCallback) -> Handle:
        return self.inner.subscribe_liveliness(keyexpr, callback)

    def alive(self, keyexpr: str, timeout: float = 1.0) -> list[str]:
        return self.inner.alive(keyexpr, timeout)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self.dropped += len(self._heap)
            self._heap.clear()
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(2.0)
        self.inner.close()
        log.info("injected zenoh faults (%s): %d of %d puts and query replies dropped, %d "
                 "puts delayed (loss %g, delay ≤ %g s)", self.name or "unnamed", self.dropped,
                 self.sent, self.delayed, self.loss, self.delay,
                 extra={"dropped": self.dropped, "sent": self.sent, "delayed": self.delayed})


def with_faults(inner: Transport, loss: float, delay: float, seed: int, name: str
                ) -> Transport:
    """``inner`` itself when there is nothing to inject, else a :class:`FaultyTransport`."""
    if loss <= 0 and delay <= 0:
        return inner
    return FaultyTransport(inner, loss=loss, delay=delay, seed=seed, name=name)


def open_transport(listen: Sequence[str] = (), connect: Sequence[str] = (),
                   config_file: str | Path | None = None) -> Transport:
    """A :class:`ZenohTransport` for a runtime process."""
    return ZenohTransport(listen, connect, config_file)
