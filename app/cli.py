"""The ``dttgf`` command: the library's ``solve``/``bench`` plus ``serve`` and ``worker``."""

from __future__ import annotations

import argparse
import sys

from dttgf_core import cli as core_cli


def _extend(sub: argparse._SubParsersAction) -> None:
    from app.core.config import get_settings

    s = get_settings()
    p = sub.add_parser("serve", help="run Redis (embedded if unset), the API and workers")
    p.add_argument("--host", default=s.api_host)
    p.add_argument("--port", type=int, default=s.api_port)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--grpc-port", type=int, default=s.grpc_port)
    p.set_defaults(func=lambda a: __import__("app.serve", fromlist=["serve"]).serve(
        a.host, a.port, a.workers, a.grpc_port))
    w = sub.add_parser("worker", help="run one queue worker (same as python -m workers)",
                       add_help=False)
    w.add_argument("rest", nargs=argparse.REMAINDER)
    w.set_defaults(func=lambda a: __import__("workers.worker", fromlist=["main"]).main(a.rest))


def main(argv: list[str] | None = None) -> int:
    return core_cli.main(argv, extend=_extend)


if __name__ == "__main__":
    sys.exit(main())
