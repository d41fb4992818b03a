"""The gRPC server's guard: bounded long calls and undecodable requests as INVALID_ARGUMENT.

The sync gRPC server runs every call on one thread pool (``grpc_threads``). A server
stream (``WatchJob``, reflection) holds its thread until the client goes away, and so
does the synchronous ``Plan`` until its job ends: enough of them and no thread is left
for ``GetJob``, ``ListSolvers`` or the health check. :class:`Guard`, a server
interceptor, admits at most ``max_long`` such calls at a time, and at most
``max_per_peer`` from one client address; a call over either cap is answered at once
with RESOURCE_EXHAUSTED, a message naming the cap and a ``retry-after`` (seconds)
trailing-metadata hint. Unary calls are never counted, so they and health always keep
``grpc_threads - max_long`` threads. Calls that hold no thread (grpc-health's
non-blocking ``Watch``) pass untouched.

grpcio answers INTERNAL ("Exception deserializing request!") when a request message
cannot be parsed, before any servicer code runs. The guard wraps each unary request's
deserializer so that a parse failure becomes a marker instead, which the wrapped
behaviour answers with INVALID_ARGUMENT naming the message type (docs/decisions.md §20).
"""

from __future__ import annotations

import logging
import threading
import urllib.parse
from collections.abc import Callable, Iterator
from typing import Any

import grpc

from app.service.metrics import limit_hit

log = logging.getLogger("dttgf.grpc")

# The hint in the trailing metadata of a refused call: try again after this many seconds.
RETRY_AFTER_S = 5
# Unary methods that hold their thread for as long as a job runs.
LONG_UNARY = frozenset({"/dttgf.v1.RoutePlanner/Plan"})


def peer_host(peer: str) -> str:
    """``context.peer()`` without the client's port: ``ipv4:127.0.0.1:51234`` ->
    ``ipv4:127.0.0.1``, ``ipv6:[::1]:51234`` -> ``ipv6:[::1]``; other forms as they are."""
    kind, sep, addr = peer.partition(":")
    if sep and kind in ("ipv4", "ipv6"):
        addr = urllib.parse.unquote(addr)
        host, colon, port = addr.rpartition(":")
        if colon and port.isdigit():
            addr = host
    return f"{kind}{sep}{addr}"


class Slots:
    """Counts of the long calls in progress, server-wide and by client address."""

    def __init__(self, total: int, per_peer: int) -> None:
        self.total = total
        self.per_peer = per_peer
        self._lock = threading.Lock()
        self._open = 0
        self._by_peer: dict[str, int] = {}

    def acquire(self, peer: str) -> str | None:
        """Take a slot for ``peer``; returns None, or why none was given."""
        with self._lock:
            held = self._by_peer.get(peer, 0)
            if held >= self.per_peer:
                return (f"this client ({peer}) already has {held} open streams or "
                        f"synchronous plans, the most one client may hold "
                        f"(grpc_max_streams_per_peer = {self.per_peer})")
            if self._open >= self.total:
                return (f"the server has {self._open} open streams or synchronous plans, "
                        f"its maximum (grpc_max_streams = {self.total})")
            self._open += 1
            self._by_peer[peer] = held + 1
            return None

    def release(self, peer: str) -> None:
        with self._lock:
            self._open -= 1
            left = self._by_peer.get(peer, 0) - 1
            if left > 0:
                self._by_peer[peer] = left
            else:
                self._by_peer.pop(peer, None)

    def open_calls(self) -> int:
        with self._lock:
            return self._open


class _Undecodable:
    """What a guarded deserializer returns for bytes that are not its message."""

    def __init__(self, what: str, reason: str) -> None:
        self.what = what
        self.reason = reason


def _tolerant(deserializer: Callable[[bytes], Any] | None,
              method: str) -> Callable[[bytes], Any] | None:
    if deserializer is None:
        return None
    owner = getattr(deserializer, "__self__", None)
    what = getattr(getattr(owner, "DESCRIPTOR", None), "full_name", None) or "request"

    def parse(data: bytes) -> Any:
        try:
            return deserializer(data)
        except Exception as exc:  # protobuf's DecodeError, or anything a parser raises
            return _Undecodable(what, str(exc) or type(exc).__name__)

    return parse


def _refuse_undecodable(request: Any, context: grpc.ServicerContext) -> None:
    if isinstance(request, _Undecodable):
        context.abort(grpc.StatusCode.INVALID_ARGUMENT,
                      f"request: not a valid {request.what} message ({request.reason})")


class _Held:
    """One slot of one call, released exactly once (when the call ends, however)."""

    def __init__(self, slots: Slots, peer: str) -> None:
        self.slots = slots
        self.peer = peer
        self._lock = threading.Lock()
        self._done = False

    def release(self) -> None:
        with self._lock:
            if self._done:
                return
            self._done = True
        self.slots.release(self.peer)


class Guard(grpc.ServerInterceptor):
    """Bounded long calls and decodable requests for every method of the server."""

    def __init__(self, max_long: int, max_per_peer: int) -> None:
        self.slots = Slots(max_long, max_per_peer)
        self._cache: dict[str, grpc.RpcMethodHandler] = {}
        self._cache_lock = threading.Lock()

    def intercept_service(self, continuation: Callable[[grpc.HandlerCallDetails],
                                                       grpc.RpcMethodHandler | None],
                          handler_call_details: grpc.HandlerCallDetails
                          ) -> grpc.RpcMethodHandler | None:
        method = handler_call_details.method
        with self._cache_lock:
            if method in self._cache:
                return self._cache[method]
        wrapped = self._wrap(continuation(handler_call_details), method)
        if wrapped is not None:  # only the server's own methods: a finite set
            with self._cache_lock:
                self._cache[method] = wrapped
        return wrapped

    # ------------------------------------------------------------------ slots
    def _hold(self, context: grpc.ServicerContext) -> _Held:
        peer = peer_host(context.peer())
        why = self.slots.acquire(peer)
        if why is not None:
            log.info("refused a long call: %s", why)
            limit_hit("grpc_streams_per_peer" if "per_peer" in why else "grpc_streams")
            context.set_trailing_metadata((("retry-after", str(RETRY_AFTER_S)),))
            context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED,
                          f"{why}; retry after {RETRY_AFTER_S} s, or poll GetJob instead "
                          "of watching")
        held = _Held(self.slots, peer)
        if not context.add_callback(held.release):
            held.release()  # the call has ended already
        return held

    def _wrap(self, h: grpc.RpcMethodHandler | None,
              method: str) -> grpc.RpcMethodHandler | None:
        if h is None:
            return None
        if h.unary_unary is not None:
            return self._unary_unary(h, method)
        if h.unary_stream is not None:
            if getattr(h.unary_stream, "experimental_non_blocking", False):
                return h  # holds no thread while it streams
            return self._unary_stream(h, method)
        if h.stream_stream is not None:
            return self._stream_stream(h)
        return h  # client streams end when the client's requests do

    def _unary_unary(self, h: grpc.RpcMethodHandler, method: str) -> grpc.RpcMethodHandler:
        inner = h.unary_unary
        long = method in LONG_UNARY

        def behavior(request: Any, context: grpc.ServicerContext) -> Any:
            _refuse_undecodable(request, context)
            if not long:
                return inner(request, context)
            held = self._hold(context)
            try:
                return inner(request, context)
            finally:
                held.release()

        return grpc.unary_unary_rpc_method_handler(
            behavior, request_deserializer=_tolerant(h.request_deserializer, method),
            response_serializer=h.response_serializer)

    def _unary_stream(self, h: grpc.RpcMethodHandler, method: str) -> grpc.RpcMethodHandler:
        inner = h.unary_stream

        def behavior(request: Any, context: grpc.ServicerContext) -> Iterator[Any]:
            _refuse_undecodable(request, context)
            held = self._hold(context)
            try:
                yield from inner(request, context)
            finally:
                held.release()

        return grpc.unary_stream_rpc_method_handler(
            behavior, request_deserializer=_tolerant(h.request_deserializer, method),
            response_serializer=h.response_serializer)

    def _stream_stream(self, h: grpc.RpcMethodHandler) -> grpc.RpcMethodHandler:
        inner = h.stream_stream

        def behavior(requests: Iterator[Any], context: grpc.ServicerContext) -> Iterator[Any]:
            held = self._hold(context)
            try:
                yield from inner(requests, context)
            finally:
                held.release()

        return grpc.stream_stream_rpc_method_handler(
            behavior, request_deserializer=h.request_deserializer,
            response_serializer=h.response_serializer)
