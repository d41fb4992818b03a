"""Gzip for large gRPC answers, as REST's GZipMiddleware does (docs/decisions.md §33).

Results, mission files, best tours and job lists run to megabytes of repeated field tags,
ids and coordinates, which gzip shrinks several times; a small answer is sent as it is,
since compressing it costs more CPU than the bytes it saves. ``DTTGF_GZIP_MIN_BYTES``
(the REST threshold) is the size from which a message is compressed; 0 turns it off.

The server asks gRPC for a compression *level* (low), not an algorithm: the core then
picks one the client announced in ``grpc-accept-encoding`` (gzip, else deflate) and sends
a client that accepts neither its answer uncompressed. (An algorithm set per call with
``set_compression`` is sent whatever the client accepts, and a client without it fails
the call with INTERNAL; the servicer cannot see the header to choose.) The interceptor
then marks each answer below the threshold as not to be compressed.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import grpc

# GRPC_COMPRESS_LEVEL_LOW: gzip where the client accepts it (grpc.Compression has the
# algorithms only, not the levels).
_LEVEL_LOW = 1


def compress_options(min_bytes: int) -> list[tuple[str, int]]:
    """The server's channel options for ``min_bytes`` (none when it is 0)."""
    return [("grpc.default_compression_level", _LEVEL_LOW)] if min_bytes else []


def compress_interceptors(min_bytes: int) -> list[grpc.ServerInterceptor]:
    """The interceptor that keeps answers under ``min_bytes`` uncompressed (none when
    compression is off)."""
    return [SmallUncompressed(min_bytes)] if min_bytes else []


class SmallUncompressed(grpc.ServerInterceptor):
    """Every message of a unary or server-streaming answer smaller than ``min_bytes``
    serialized is sent uncompressed (``disable_next_message_compression``); larger ones
    are compressed at the server's level. Other handlers (reflection's stream) keep the
    level.

    The size is the length of the bytes the handler's serializer produced, not
    ``ByteSize()``: with upb that call serializes the message again (5.4 ms against
    5.5 ms for a 100,000-site result), which would double the serialization of every
    large answer. grpcio runs a call's behavior, then serializes what it returned (or each
    message a stream yields) and reads the no-compress flag, in one pool thread, so the
    behavior leaves its context in a thread-local for the serializer to flag."""

    def __init__(self, min_bytes: int) -> None:
        self.min_bytes = min_bytes
        self._local = threading.local()

    def intercept_service(self, continuation: Callable[[grpc.HandlerCallDetails],
                                                       grpc.RpcMethodHandler | None],
                          handler_call_details: grpc.HandlerCallDetails
                          ) -> grpc.RpcMethodHandler | None:
        h = continuation(handler_call_details)
        if h is None or h.response_serializer is None:
            return h
        if h.unary_unary is not None:
            return grpc.unary_unary_rpc_method_handler(
                self._unary(h.unary_unary), request_deserializer=h.request_deserializer,
                response_serializer=self._serializer(h.response_serializer))
        if h.unary_stream is not None and not getattr(h.unary_stream,
                                                       "experimental_non_blocking", False):
            return grpc.unary_stream_rpc_method_handler(
                self._stream(h.unary_stream), request_deserializer=h.request_deserializer,
                response_serializer=self._serializer(h.response_serializer))
        return h

    def _serializer(self, inner: Callable[[Any], bytes]) -> Callable[[Any], bytes]:
        def serialize(msg: Any) -> bytes:
            data = inner(msg)
            context = getattr(self._local, "context", None)
            # Used once: a stream sets it again before each message, and no call's
            # context outlives it in a pool thread.
            self._local.context = None
            if context is not None and len(data) < self.min_bytes:
                context.disable_next_message_compression()
            return data

        return serialize

    def _unary(self, inner: Callable[[Any, grpc.ServicerContext], Any]
               ) -> Callable[[Any, grpc.ServicerContext], Any]:
        def behavior(request: Any, context: grpc.ServicerContext) -> Any:
            # Set first: whatever call this thread ran last, the serializer now flags
            # this one's.
            self._local.context = context
            return inner(request, context)

        return behavior

    def _stream(self, inner: Callable[[Any, grpc.ServicerContext], Iterator[Any]]
                ) -> Callable[[Any, grpc.ServicerContext], Iterator[Any]]:
        def behavior(request: Any, context: grpc.ServicerContext) -> Iterator[Any]:
            stream = inner(request, context)
            try:
                for msg in stream:
                    # Again before each message: between two, this thread runs nothing
                    # else, but a generator may be resumed in another thread.
                    self._local.context = context
                    yield msg
            finally:
                # Closed with this one (a client gone, the server stopping), at once.
                close = getattr(stream, "close", None)
                if close is not None:
                    close()

        return behavior
