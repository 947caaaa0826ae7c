"""The Zenoh transport: ``node.transport.base.Transport`` over an Eclipse Zenoh 1.x session.

This is the only module of the project that imports ``zenoh``. Usage::

    settings = ZenohSettings(mode="peer", connect=("tcp/127.0.0.1:7447",))
    with ZenohTransport(settings) as transport:
        transport.subscribe("bftslam/lab/**", on_sample)   # on_sample(key, payload)
        transport.publish("bftslam/lab/clock", b"...")

Threads: every callback (``on_sample``, ``on_query``, ``on_reply``, ``on_done``) runs on a Python
thread owned by zenoh (``zenoh.handlers.Callback`` with its default indirect dispatch). They must
only hand bytes to the runtime's queue: an exception they raise is logged and swallowed so that it
never reaches zenoh. An ``IncomingQuery`` may be kept after ``on_query`` returned and be replied
from any other thread; ``finish()`` drops it, which ends the querier's reply stream.

Zenoh 1.x behaviours this module relies on (checked against eclipse-zenoh 1.10):

- ``Session.get`` with ``Callback(on_reply, drop)``: ``drop`` runs once when the reply stream ends
  (every matching queryable dropped its query, the timeout expired, no queryable matched, or the
  session closed). A timeout is delivered first as an *error* reply (payload ``"Timeout"``); error
  replies are counted in ``stats["reply_errors"]`` and not passed to ``on_reply``.
- The default query consolidation keeps only the latest reply per key; ``request`` asks for
  ``ConsolidationMode.NONE`` so that several replies on one key all arrive.
- A ``Query`` outlives its callback; replying after ``Query.drop()`` raises ``ZError``.
- A client session fails to open when no router is reachable; a peer opens and keeps retrying.
- Config keys: ``mode``, ``listen/endpoints``, ``connect/endpoints``,
  ``scouting/multicast/enabled``; ``Config.get_json`` returns ``"null"`` for unset keys.
- ``zenoh.init_log_from_env_or(level)`` installs zenoh's own (Rust) logger once per process: it
  writes to stdout, filtered by ``RUST_LOG`` (e.g. ``debug``, ``zenoh::net=trace``) when set and
  by ``level`` otherwise; ``NO_COLOR=1`` drops its colour codes. ``open_session`` calls it
  (through ``init_zenoh_logging``) before the process's first session, with ``"error"``.
"""

from __future__ import annotations

import json
import logging
import re
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from node.errors import NodeError
from node.transport.base import QueryHandler, ReplyHandler, SampleHandler

log = logging.getLogger(__name__)

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")
_SOURCE_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+\.?$")


class TransportError(NodeError):
    """A Zenoh session cannot be opened or is used after ``close``; the message is one line."""


class ZenohConfigError(TransportError):
    """A Zenoh configuration file or setting that zenoh refuses; one line naming the file."""


def one_line(exc: BaseException) -> str:
    """Zenoh's error text on one line, without the trailing Rust source location."""
    text = " ".join(str(exc).split())
    return _SOURCE_LOCATION.sub("", text) or type(exc).__name__


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """How to open a session.

    ``mode``: ``"peer"``, ``"client"`` or ``"router"``; ``None`` keeps the mode of
    ``config_file`` (``"peer"`` without one). ``listen`` / ``connect``: endpoints such as
    ``"tcp/127.0.0.1:7447"``; when non-empty they replace the file's. ``multicast_scouting``:
    ``None`` keeps the file's setting and is off otherwise (zenoh's own default is on).
    ``config_file``: a zenoh JSON5 configuration loaded first with ``zenoh.Config.from_file``.
    """

    mode: Mode | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool | None = None
    config_file: str | None = None

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ZenohConfigError(f"zenoh mode must be one of {', '.join(MODES)}: {self.mode!r}")
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(e, str) for e in value):
                raise ZenohConfigError(f"zenoh {name} must be a sequence of endpoint strings")
            object.__setattr__(self, name, tuple(value))

    def to_config(self) -> Any:
        """Build the ``zenoh.Config``; raise ``ZenohConfigError`` with a one-line reason."""
        where = f"{self.config_file}: " if self.config_file else ""
        if self.config_file is not None:
            path = Path(self.config_file)
            if not path.is_file():
                raise ZenohConfigError(f"{path}: zenoh config file not found")
            try:
                config = zenoh.Config.from_file(str(path))
            except zenoh.ZError as exc:
                raise ZenohConfigError(f"{path}: invalid zenoh config: {one_line(exc)}") from None
        else:
            config = zenoh.Config()
        try:
            mode = self.mode or _get(config, "mode") or "peer"
            config.insert_json5("mode", json.dumps(mode))
            if self.listen:
                config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
            if self.connect:
                config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
            scouting = self.multicast_scouting
            if scouting is None:
                scouting = bool(_get(config, "scouting/multicast/enabled") or False)
            config.insert_json5("scouting/multicast/enabled", json.dumps(scouting))
        except zenoh.ZError as exc:
            raise ZenohConfigError(f"{where}invalid zenoh setting: {one_line(exc)}") from None
        return config


_logging_lock = threading.Lock()
_logging_initialised = False


def init_zenoh_logging(default_level: str = "error") -> None:
    """Turn on zenoh's log once per process: ``RUST_LOG`` when set, else ``default_level``.

    Later calls do nothing (the first one wins). Zenoh writes its log lines to stdout.
    """
    global _logging_initialised
    with _logging_lock:
        if _logging_initialised:
            return
        _logging_initialised = True
        zenoh.init_log_from_env_or(default_level)


def _get(config: Any, key: str) -> Any:
    """The value of ``key`` in a ``zenoh.Config`` (``None`` when unset)."""
    return json.loads(config.get_json(key))


def open_session(settings: ZenohSettings) -> Any:
    """``zenoh.open`` with ``settings``; raise ``ZenohConfigError`` / ``TransportError``.

    The first call of a process turns on zenoh's log (``init_zenoh_logging``).
    """
    init_zenoh_logging()
    config = settings.to_config()
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = f" ({settings.config_file})" if settings.config_file else ""
        raise TransportError(f"cannot open zenoh session{where}: {one_line(exc)}") from None


def _guarded(name: str, stats: dict[str, int], lock: threading.Lock) -> Callable[..., Any]:
    """Decorator factory: log and count exceptions of a callback instead of raising into zenoh."""

    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any) -> None:
            try:
                fn(*args)
            except Exception:
                with lock:
                    stats["callback_errors"] += 1
                log.exception("zenoh %s callback raised", name)

        return call

    return wrap


def _is_concrete(key: str) -> bool:
    return "*" not in key and "$" not in key


class ZenohQuery:
    """``IncomingQuery`` over a ``zenoh.Query``: reply from any thread, then ``finish``.

    Replies go to the queried key when it is concrete, else to the queryable's key expression
    (zenoh accepts replies whose key intersects the query's). ``reply`` after ``finish`` (or
    after the session closed) is logged and ignored; ``finish`` is idempotent.
    """

    __slots__ = ("_finished", "_key", "_lock", "_payload", "_query", "_reply_key")

    def __init__(self, query: Any, queryable_key: str) -> None:
        self._query = query
        self._key = str(query.key_expr)
        raw = query.payload
        self._payload = b"" if raw is None else raw.to_bytes()
        self._reply_key = self._key if _is_concrete(self._key) else queryable_key
        self._lock = threading.Lock()
        self._finished = False

    @property
    def key(self) -> str:
        """The queried key expression."""
        return self._key

    @property
    def payload(self) -> bytes:
        """The query's payload (``b""`` when it had none)."""
        return self._payload

    def reply(self, payload: bytes) -> None:
        """Send one reply on the query's key."""
        with self._lock:
            if self._finished:
                log.warning("reply to %s after finish ignored", self._key)
                return
            try:
                self._query.reply(self._reply_key, payload)
            except zenoh.ZError as exc:
                log.warning("reply to %s failed: %s", self._key, one_line(exc))

    def finish(self) -> None:
        """Drop the query: the querier's reply stream ends once every queryable finished."""
        with self._lock:
            if self._finished:
                return
            self._finished = True
            try:
                self._query.drop()
            except zenoh.ZError as exc:
                log.debug("dropping query %s: %s", self._key, one_line(exc))
            self._query = None


class ZenohSubscription:
    """A declared ``zenoh.Subscriber`` of a ``ZenohTransport`` (``base.Subscription``).

    ``undeclare`` returns once zenoh undeclared it: no callback of it starts afterwards (one
    already running on a zenoh thread may still finish). Idempotent; nothing after ``close``.
    """

    __slots__ = ("_entity", "_transport")

    def __init__(self, transport: ZenohTransport, entity: Any) -> None:
        self._transport, self._entity = transport, entity

    def undeclare(self) -> None:
        """Stop this subscriber's deliveries."""
        self._transport._undeclare(self._entity)


class ZenohTransport:
    """``Transport`` over one Zenoh session (opened in ``__init__``, closed by ``close``).

    Publishers are declared once per key and cached. ``stats`` counts ``reply_errors`` (timeouts,
    ``reply_err``) and ``callback_errors`` (exceptions raised by user callbacks). Every method is
    thread-safe; every method but ``close`` raises ``TransportError`` after ``close``.
    """

    def __init__(self, settings: ZenohSettings) -> None:
        self.settings = settings
        self._lock = threading.Lock()
        self._closed = False
        self._publishers: dict[str, Any] = {}
        self._entities: list[Any] = []
        self.stats: dict[str, int] = {"reply_errors": 0, "callback_errors": 0}
        self._session = open_session(settings)

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> Any:
        """The underlying ``zenoh.Session`` (for diagnostics; prefer the Transport methods)."""
        return self._session

    def zid(self) -> str:
        """This session's Zenoh id (hex)."""
        return str(self._session.zid())

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError("zenoh transport is closed")

    def _publisher(self, key: str) -> Any:
        with self._lock:
            self._check_open()
            publisher = self._publishers.get(key)
            if publisher is None:
                try:
                    publisher = self._session.declare_publisher(key)
                except zenoh.ZError as exc:
                    raise TransportError(f"cannot publish on {key}: {one_line(exc)}") from None
                self._publishers[key] = publisher
            return publisher

    def publish(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on the concrete ``key`` through a cached declared publisher."""
        publisher = self._publisher(key)
        try:
            publisher.put(payload)
        except zenoh.ZError as exc:
            raise TransportError(f"publish on {key}: {one_line(exc)}") from None

    def subscribe(self, key_expr: str, on_sample: SampleHandler) -> ZenohSubscription:
        """Call ``on_sample(key, payload)`` on a zenoh thread for every matching publication,
        until the returned subscription is undeclared (the router then stops routing
        ``key_expr`` to this session)."""
        guard = _guarded("subscriber", self.stats, self._lock)

        @guard
        def handler(sample: Any) -> None:
            on_sample(str(sample.key_expr), sample.payload.to_bytes())

        return ZenohSubscription(
            self, self._declare(lambda: self._session.declare_subscriber(key_expr, handler))
        )

    def serve(self, key_expr: str, on_query: QueryHandler) -> None:
        """Declare a queryable; ``on_query`` gets a ``ZenohQuery`` to reply and ``finish``."""
        guard = _guarded("queryable", self.stats, self._lock)

        @guard
        def handler(query: Any) -> None:
            on_query(ZenohQuery(query, key_expr))

        self._declare(lambda: self._session.declare_queryable(key_expr, handler))

    def _declare(self, declare: Callable[[], Any]) -> Any:
        with self._lock:
            self._check_open()
            try:
                entity = declare()
            except zenoh.ZError as exc:
                raise TransportError(f"zenoh declaration failed: {one_line(exc)}") from None
            self._entities.append(entity)
            return entity

    def _undeclare(self, entity: Any) -> None:
        """Undeclare one entity of ours (nothing after ``close``, which undeclared it)."""
        with self._lock:
            if self._closed or entity not in self._entities:
                return
            self._entities.remove(entity)
        try:
            entity.undeclare()
        except zenoh.ZError as exc:
            log.debug("undeclare: %s", one_line(exc))

    def request(
        self,
        key: str,
        payload: bytes,
        on_reply: ReplyHandler,
        on_done: Callable[[], None] | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        """Query ``key`` (``session.get``, no consolidation); returns at once.

        ``on_reply(key, payload)`` runs per successful reply; ``on_done()`` runs exactly once when
        the reply stream ends (all replies in, ``timeout_s`` expired, or the session closed).
        """
        self._check_open()
        guard = _guarded("reply", self.stats, self._lock)
        done_once = threading.Lock()
        done = [False]

        @guard
        def reply_handler(reply: Any) -> None:
            sample = reply.ok
            if sample is None:
                with self._lock:
                    self.stats["reply_errors"] += 1
                return
            on_reply(str(sample.key_expr), sample.payload.to_bytes())

        @guard
        def drop_handler() -> None:
            with done_once:
                if done[0]:
                    return
                done[0] = True
            if on_done is not None:
                on_done()

        try:
            self._session.get(
                key,
                zenoh.handlers.Callback(reply_handler, drop_handler),
                payload=payload or None,
                timeout=timeout_s,
                consolidation=zenoh.ConsolidationMode.NONE,
            )
        except zenoh.ZError as exc:
            raise TransportError(f"request on {key}: {one_line(exc)}") from None

    def wait_for_subscribers(self, key: str, timeout_s: float) -> bool:
        """Block until a subscriber somewhere matches ``key`` (True) or ``timeout_s`` (False).

        Uses the publisher's matching listener: once True, a publication on ``key`` is routed.
        """
        publisher = self._publisher(key)
        return _wait_matching(publisher, timeout_s)

    def wait_for_queryables(self, key: str, timeout_s: float) -> bool:
        """Block until a queryable somewhere matches ``key`` (True) or ``timeout_s`` (False)."""
        with self._lock:
            self._check_open()
            querier = self._session.declare_querier(key)
        try:
            return _wait_matching(querier, timeout_s)
        finally:
            querier.undeclare()

    def close(self) -> None:
        """Undeclare publishers, subscribers and queryables, then close the session.

        Idempotent. Pending requests get their ``on_done``.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            entities = [*self._publishers.values(), *self._entities]
            self._publishers.clear()
            self._entities.clear()
        for entity in entities:
            try:
                entity.undeclare()
            except zenoh.ZError as exc:
                log.debug("undeclare: %s", one_line(exc))
        self._session.close()


def _wait_matching(entity: Any, timeout_s: float) -> bool:
    """Wait for ``entity.matching_status.matching`` (publisher or querier)."""
    matched = threading.Event()

    def on_status(status: Any) -> None:
        if status.matching:
            matched.set()

    listener = entity.declare_matching_listener(zenoh.handlers.Callback(on_status))
    try:
        if entity.matching_status.matching:
            return True
        return matched.wait(timeout_s)
    finally:
        listener.undeclare()


def run_router(
    listen: Iterable[str],
    stop_event: threading.Event,
    config_file: str | None = None,
    on_ready: Callable[[str], None] | None = None,
) -> None:
    """Run a router-mode session listening on ``listen`` until ``stop_event`` is set.

    ``on_ready(zid)`` runs once the router listens. Multicast scouting stays off unless the
    config file turns it on. Raises ``ZenohConfigError`` / ``TransportError`` when it cannot start.
    """
    settings = ZenohSettings(mode="router", listen=tuple(listen), config_file=config_file)
    session = open_session(settings)
    try:
        if on_ready is not None:
            on_ready(str(session.zid()))
        stop_event.wait()
    finally:
        session.close()
