"""``dttgf keys add|list|revoke``: API keys in the service's Redis (docs/decisions.md §22).

The same Settings as the service: ``DTTGF_REDIS_URL``, or, when it is unset, the embedded
Redis of a running ``dttgf serve`` on the same data directory (serve writes its URL to
``<data dir>/redis.url``). Limits left out take the service's ``DTTGF_KEY_*`` defaults
at each request.
"""

from __future__ import annotations

import argparse
import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from dttgf_core.errors import DTTGFError

if TYPE_CHECKING:
    from app.core.config import Settings
    from app.service.access import KeyRecord

URL_FILE = "redis.url"


def add_keys_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser],
                    help_: str) -> argparse.ArgumentParser:
    p = sub.add_parser("keys", help=help_, description=help_)
    p.add_argument("--data-dir", type=Path, default=None,
                   help="the data directory of the dttgf serve whose embedded Redis holds "
                   "the keys (when DTTGF_REDIS_URL is unset); default as dttgf serve's")
    ks = p.add_subparsers(dest="keys_command", required=True, metavar="{add,list,revoke}")
    add = ks.add_parser("add", help="add a key NAME and print it (alone, on the last line)")
    add.add_argument("name")
    add.add_argument("--rate", default=None,
                     help="requests the key may make, e.g. '20/second' or '600 per minute' "
                     "(default: DTTGF_KEY_RATE)")
    add.add_argument("--max-jobs", type=int, default=None,
                     help="its jobs queued or running at once (default: DTTGF_KEY_MAX_JOBS)")
    add.add_argument("--max-sites", type=int, default=None,
                     help="sites per job (default: DTTGF_KEY_MAX_SITES, else DTTGF_MAX_SITES)")
    add.add_argument("--max-work", type=float, default=None,
                     help="its queued work, in site-seconds (sites x time_limit_s summed over "
                     "its queued jobs; default: DTTGF_KEY_MAX_WORK)")
    ks.add_parser("list", help="every key's name, state and limits (never the keys)")
    rev = ks.add_parser("revoke", help="revoke the key NAME (its jobs stay)")
    rev.add_argument("name")
    return p


def redis_url(settings: Settings, data_dir: Path | None) -> str:
    """``DTTGF_REDIS_URL``, else the URL a ``dttgf serve`` on ``data_dir`` wrote."""
    if settings.redis_url:
        return settings.redis_url
    from app.serve import default_data_dir

    path = (data_dir or default_data_dir()) / URL_FILE
    try:
        return path.read_text().strip()
    except FileNotFoundError:
        raise DTTGFError(f"DTTGF_REDIS_URL is not set and {path} does not exist: set it, or "
                         "run this beside the dttgf serve (--data-dir) that holds the keys"
                         ) from None


def run_keys(a: argparse.Namespace) -> int:
    # Imported here, not at the top: building the parser must not load the settings
    # (dttgf solve starts fast).
    import redis

    from app.core.config import get_settings
    from app.service.access import KeyLimits, KeyRegistry
    from app.service.store import connect

    base = get_settings()
    settings = base.model_copy(update={"redis_url": redis_url(base, a.data_dir)})
    reg = KeyRegistry(connect(settings))
    try:
        if a.keys_command == "add":
            limits = KeyLimits(rate=a.rate, max_jobs=a.max_jobs, max_sites=a.max_sites,
                               max_work=a.max_work)
            key = reg.add(a.name, limits)
            rec = next(r for r in reg.list() if r.name == a.name)
            print(f"added API key {a.name!r} ({_limits(rec, settings)}); it is shown only "
                  "now: keep it, and send it as 'Authorization: Bearer <key>'")
            print(key)
        elif a.keys_command == "list":
            records = reg.list()
            if not records:
                print("no API keys: the service is open to every client")
            for rec in records:
                state = ("revoked " + _when(rec.revoked_at)) if rec.revoked_at else "live"
                print(f"{rec.name}\t{state}\tadded {_when(rec.created_at)}\t"
                      f"{_limits(rec, settings)}")
        else:
            reg.revoke(a.name)
            print(f"revoked API key {a.name!r}; its jobs stay (a new key of that name sees "
                  "them)")
    except redis.RedisError as exc:
        raise DTTGFError(f"cannot reach Redis at {settings.redis_url}: {exc}") from None
    return 0


def _limits(rec: KeyRecord, settings: Settings) -> str:
    """The limits in force for the key, those it has no own value for marked."""
    from app.service.access import caller_for

    c = caller_for(rec, settings)
    own = rec.limits

    def mark(value: object, set_: object) -> str:
        return f"{value}" if set_ is not None else f"{value} (default)"

    return (f"rate {mark(own.rate or settings.key_rate, own.rate)}, "
            f"max_jobs {mark(c.max_jobs, own.max_jobs)}, "
            f"max_sites {mark(c.max_sites, own.max_sites)}, "
            f"max_work {mark(f'{c.max_work:g}', own.max_work)}")


def _when(t: float | None) -> str:
    if t is None:
        return "-"
    return datetime.datetime.fromtimestamp(t, datetime.UTC).strftime("%Y-%m-%d %H:%M:%SZ")
