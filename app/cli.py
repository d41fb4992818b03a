"""The ``dttgf`` command: the library's ``solve``/``bench``/``train`` plus ``serve`` and ``worker``.

This is the console script of every install, so it must work where only the
core library is installed: the service commands' packages (the ``service``
extra) are looked up, not imported, when the parser is built. Where some are
missing, ``serve`` and ``worker`` still appear in ``--help`` and fail with the
``pip install`` line that adds them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from importlib.util import find_spec
from pathlib import Path

from dttgf_core import cli as core_cli
from dttgf_core.errors import DTTGFError

SERVICE_EXTRA = "pip install 'dttgf[service]'"

# Import names of the ``service`` extra's packages that the commands need.
SERVICE_MODULES = ("fastapi", "uvicorn", "pydantic_settings", "redis", "rq", "pyproj", "grpc")

_COMMANDS = {"serve": "run Redis (embedded if unset), the API and workers",
             "worker": "run one queue worker (same as python -m workers)",
             "keys": "add, list or revoke API keys (once one exists, every request needs one)"}


def missing_service_modules() -> list[str]:
    """The import names of :data:`SERVICE_MODULES` that are not installed."""
    return [name for name in SERVICE_MODULES if find_spec(name) is None]


def _unavailable(command: str, missing: list[str]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        raise DTTGFError(f"dttgf {command} needs the service packages "
                         f"({', '.join(missing)} not installed): {SERVICE_EXTRA}")

    return run


def serve_options(a: argparse.Namespace) -> tuple[str, int, int]:
    """``dttgf serve``'s host, port and gRPC port: the given ones, else the settings'.

    Read here, not when the parser is built, so that ``dttgf solve`` does not import
    pydantic-settings and read the environment (BENCHMARKS.md, "Issue 17: CLI first call").
    """
    from app.core.config import get_settings

    s = get_settings()
    return (s.api_host if a.host is None else a.host, s.api_port if a.port is None else a.port,
            s.grpc_port if a.grpc_port is None else a.grpc_port)


def _serve(a: argparse.Namespace) -> int:
    from app.serve import serve

    host, port, grpc_port = serve_options(a)
    return serve(host, port, a.workers, grpc_port, a.data_dir, a.api_workers)


def _worker(a: argparse.Namespace) -> int:
    from workers.worker import main as worker_main

    return int(worker_main(a.rest))


def _keys(a: argparse.Namespace) -> int:
    from app.keys import run_keys

    return run_keys(a)


def _passthrough(sub: argparse._SubParsersAction, name: str, help_: str) -> argparse.ArgumentParser:
    """A command whose arguments, ``--help`` included, all land in ``rest``.

    With no option prefix, argparse reads ``--burst`` as a plain word that
    REMAINDER keeps, instead of an unknown option of the top-level parser.
    """
    p = sub.add_parser(name, help=help_, add_help=False, prefix_chars="\0")
    p.add_argument("rest", nargs=argparse.REMAINDER)
    return p


def _extend(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    missing = missing_service_modules()
    if missing:
        for name, help_ in _COMMANDS.items():
            p = _passthrough(sub, name, f"{help_} (needs {SERVICE_EXTRA})")
            p.set_defaults(func=_unavailable(name, missing))
        return

    p = sub.add_parser("serve", help=_COMMANDS["serve"])
    p.add_argument("--host", help="default: DTTGF_API_HOST")
    p.add_argument("--port", type=int, help="default: DTTGF_API_PORT")
    p.add_argument("--workers", type=int, default=1, help="queue workers")
    p.add_argument("--api-workers", type=int, default=1,
                   help="API processes on the one port (their metrics are summed)")
    p.add_argument("--grpc-port", type=int, help="default: DTTGF_GRPC_PORT")
    p.add_argument("--data-dir", type=Path, default=None,
                   help="where the embedded Redis keeps its append-only file (ignored with "
                   "DTTGF_REDIS_URL); default $DTTGF_STATE_DIR, else "
                   "$XDG_STATE_HOME/dttgf or ~/.local/state/dttgf")
    p.set_defaults(func=_serve)
    _passthrough(sub, "worker", _COMMANDS["worker"]).set_defaults(func=_worker)
    from app.keys import add_keys_parser

    add_keys_parser(sub, _COMMANDS["keys"]).set_defaults(func=_keys)


def main(argv: list[str] | None = None) -> int:
    return core_cli.main(argv, extend=_extend)


if __name__ == "__main__":
    sys.exit(main())
