"""Container health checks: ``python -m app.healthcheck api|grpc|worker``.

- api: GET /healthz on the local API port answers 200.
- grpc: grpc.health.v1 Check("") on the local gRPC port answers SERVING.
- worker: a worker of this host (container) has a live heartbeat in Redis: the
  process is up, has loaded its kernels and reaches Redis (Redis answering alone is not
  enough: a wedged or crash-looping worker must make its container unhealthy).
"""

from __future__ import annotations

import socket
import sys
import urllib.request

from app.core.config import get_settings


def check(kind: str) -> bool:
    s = get_settings()
    if kind == "api":
        with urllib.request.urlopen(f"http://127.0.0.1:{s.api_port}/healthz", timeout=3) as r:
            return r.status == 200
    if kind == "grpc":
        import grpc
        from grpc_health.v1 import health_pb2, health_pb2_grpc

        with grpc.insecure_channel(f"127.0.0.1:{s.grpc_port}") as ch:
            resp = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(service=""),
                                                        timeout=3)
            return resp.status == health_pb2.HealthCheckResponse.SERVING
    if kind == "worker":
        from app.service.store import connect, workers_alive

        # worker_name() starts with the host name: in a container, this container's.
        prefix = f"{socket.gethostname()}-"
        return any(name.startswith(prefix) for name in workers_alive(connect(s)))
    raise SystemExit(f"unknown check {kind!r}; use api, grpc or worker")


def main() -> int:
    kind = sys.argv[1] if len(sys.argv) > 1 else "api"
    try:
        return 0 if check(kind) else 1
    except Exception as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
