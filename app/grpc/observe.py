"""gRPC server interceptor: the request id, an access log line and the metrics of every
call (docs/decisions.md §23), as app/api/observe.py does for HTTP.

The request id is the ``x-request-id`` metadata when it is tame, else a new one; it is
sent back as initial metadata and is on every log record of the call. The access line
names the job as REST's does: the request's ``job_id``, else the answer's (a submit's new
job). The status code
is the one the call ended with (``context.code()``, set by ``abort``), OK when the
handler returned, UNKNOWN when it raised anything else. Durations are observed for unary
calls only: a stream lasts as long as its client watches.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Iterator
from typing import Any

import grpc

from app.core.logging import new_request_id, request_id
from app.service.metrics import GRPC_REQUESTS, GRPC_SECONDS
from app.service.store import JOB_ID

access = logging.getLogger("dttgf.access")


def job_of(*msgs: Any) -> str | None:
    """The first well-formed ``job_id`` field among ``msgs`` (a JobRef, a submit's Job),
    for the access line; None when none has one."""
    for msg in msgs:
        job = getattr(msg, "job_id", None)
        if isinstance(job, str) and JOB_ID.fullmatch(job):
            return job
    return None


def _code(context: grpc.ServicerContext, failed: bool) -> str:
    code = context.code()
    if isinstance(code, grpc.StatusCode):
        return str(code.name)
    return "UNKNOWN" if failed else "OK"


class Observe(grpc.ServerInterceptor):
    """Request id, access log and metrics for every method of the server."""

    def __init__(self, access_log: bool = True) -> None:
        self.access_log = access_log

    def intercept_service(self, continuation: Callable[[grpc.HandlerCallDetails],
                                                       grpc.RpcMethodHandler | None],
                          handler_call_details: grpc.HandlerCallDetails
                          ) -> grpc.RpcMethodHandler | None:
        h = continuation(handler_call_details)
        if h is None:
            return None
        method = handler_call_details.method
        client_id = next((str(v) for k, v in handler_call_details.invocation_metadata or ()
                          if k == "x-request-id"), None)
        if h.unary_unary is not None:
            return grpc.unary_unary_rpc_method_handler(
                self._unary(h.unary_unary, method, client_id),
                request_deserializer=h.request_deserializer,
                response_serializer=h.response_serializer)
        if h.unary_stream is not None and not getattr(h.unary_stream,
                                                       "experimental_non_blocking", False):
            return grpc.unary_stream_rpc_method_handler(
                self._stream(h.unary_stream, method, client_id),
                request_deserializer=h.request_deserializer,
                response_serializer=h.response_serializer)
        return h  # reflection and grpc-health's Watch: not ours to count

    def _start(self, context: grpc.ServicerContext, client_id: str | None) -> str:
        rid = new_request_id(client_id)
        context.send_initial_metadata((("x-request-id", rid),))
        return rid

    def _end(self, method: str, context: grpc.ServicerContext, failed: bool, t0: float,
             unary: bool, job: str | None) -> None:
        seconds = time.perf_counter() - t0
        code = _code(context, failed)
        GRPC_REQUESTS.labels(method=method, code=code).inc()
        if unary:
            GRPC_SECONDS.labels(method=method).observe(seconds)
        if self.access_log:
            access.info("gRPC %s %s %.1f ms", method, code, seconds * 1e3, extra={
                "method": "gRPC", "route": method, "status": code,
                "duration_ms": round(seconds * 1e3, 3), "job_id": job})

    def _unary(self, inner: Callable[[Any, grpc.ServicerContext], Any], method: str,
               client_id: str | None) -> Callable[[Any, grpc.ServicerContext], Any]:
        def behavior(request: Any, context: grpc.ServicerContext) -> Any:
            token = request_id.set(self._start(context, client_id))
            t0 = time.perf_counter()
            failed = True
            out = None
            try:
                out = inner(request, context)
                failed = False
                return out
            finally:
                self._end(method, context, failed, t0, unary=True,
                          job=job_of(request, out) if self.access_log else None)
                request_id.reset(token)

        return behavior

    def _stream(self, inner: Callable[[Any, grpc.ServicerContext], Iterator[Any]],
                method: str, client_id: str | None
                ) -> Callable[[Any, grpc.ServicerContext], Iterator[Any]]:
        def behavior(request: Any, context: grpc.ServicerContext) -> Iterator[Any]:
            token = request_id.set(self._start(context, client_id))
            t0 = time.perf_counter()
            failed = True
            try:
                yield from inner(request, context)
                failed = False
            finally:
                self._end(method, context, failed, t0, unary=False,
                          job=job_of(request) if self.access_log else None)
                # grpcio runs a stream in one thread, but a generator closed elsewhere
                # (at server shutdown) may end in another context.
                with contextlib.suppress(ValueError):
                    request_id.reset(token)

        return behavior
