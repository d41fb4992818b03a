"""The recent-jobs list (GET /v1/jobs, gRPC ListJobs): cursors and pages over the jobs
index (:func:`app.service.store.jobs_key`, a sorted set scored by ``created_at``).

A page is read newest first from the index, then one pipelined HMGET of the few fields a
summary needs per job (never a job's whole hash: a result can be megabytes). Members whose
job hash has expired are skipped and removed from the index as they are met. The cursor is
the last listed job's (score, id), so a page starts right after it whatever was submitted
since: new jobs come before the first page, never inside the pages a client walks
(docs/decisions.md §17).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import re
from typing import Any

import redis

from app.service.schemas import JobList, JobSummary
from app.service.store import as_text, job_key
from dttgf_core.errors import InvalidInputError

# The fields of a job hash that a summary reads.
SUMMARY_FIELDS = ("status", "n", "kind", "params", "created_at", "finished_at", "length_m")
_JOB_ID = re.compile(r"[0-9a-f]{32}")
_BAD_CURSOR = "malformed cursor: pass the next_cursor of the previous page, or none"


def encode_cursor(score: float, job_id: str) -> str:
    """An opaque cursor: the page goes on after the job ``job_id`` created at ``score``."""
    return base64.urlsafe_b64encode(f"{score!r}:{job_id}".encode()).decode().rstrip("=")


def decode_cursor(cursor: str) -> tuple[float, str]:
    """(score, job id) of a cursor; InvalidInputError naming ``cursor`` when malformed."""
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        score_text, job_id = raw.split(":", 1)
        score = float(score_text)
    except (binascii.Error, UnicodeDecodeError, ValueError):
        raise InvalidInputError("cursor", _BAD_CURSOR) from None
    if not math.isfinite(score) or not _JOB_ID.fullmatch(job_id):
        raise InvalidInputError("cursor", _BAD_CURSOR)
    return score, job_id


def _summary(job_id: str, vals: list[Any]) -> JobSummary | None:
    """A summary from the HMGET values (None: the hash is gone or incomplete)."""
    h = dict(zip(SUMMARY_FIELDS, (None if v is None else as_text(v) for v in vals),
                 strict=True))
    if h["status"] is None or h["params"] is None or h["created_at"] is None:
        return None
    params = json.loads(h["params"])
    vehicles = params.get("vehicles")
    return JobSummary(
        job_id=job_id, status=h["status"], n_sites=int(h["n"] or 0),
        kind="geo" if h["kind"] == "geo" else "planar", solver=params.get("solver", ""),
        decoder=params.get("decoder", ""), objective=params.get("objective", "min_total"),
        n_vehicles=sum(int(v.get("count", 1)) for v in vehicles) if vehicles else None,
        created_at=float(h["created_at"]),
        finished_at=_float(h["finished_at"]), length_m=_float(h["length_m"]))


def _float(v: str | None) -> float | None:
    return float(v) if v not in (None, "", "None") else None


def list_jobs(r: redis.Redis, index: str, limit: int, cursor: str | None) -> JobList:
    """Up to ``limit`` summaries, newest first, after ``cursor`` (None: from the newest)."""
    if not 1 <= limit <= 100:
        raise InvalidInputError("limit", f"must be in 1..100, got {limit}")
    after = decode_cursor(cursor) if cursor else None
    out: list[tuple[float, JobSummary]] = []
    batch = limit + 1
    while len(out) <= limit:
        members = _after(r, index, after, batch)
        if not members:
            break
        p = r.pipeline(transaction=False)
        for m, _ in members:
            p.hmget(job_key(m), SUMMARY_FIELDS)
        gone: list[str] = []
        for (m, score), vals in zip(members, p.execute(), strict=True):
            s = _summary(m, vals)
            if s is None:
                gone.append(m)
            elif len(out) <= limit:
                out.append((score, s))
        if gone:
            r.zrem(index, *gone)  # expired jobs leave the index as they are met
        after = members[-1][1], members[-1][0]
        if len(members) < batch:
            break
    more = len(out) > limit
    out = out[:limit]
    nxt = encode_cursor(out[-1][0], out[-1][1].job_id) if more and out else None
    return JobList(jobs=[s for _, s in out], next_cursor=nxt)


def _after(r: redis.Redis, index: str, after: tuple[float, str] | None,
           count: int) -> list[tuple[str, float]]:
    """Up to ``count`` (job id, score) of the index after ``after`` = (score, id), newest
    first. Equal scores are ordered by id, descending, as ZREVRANGEBYSCORE orders them."""
    if after is None:
        rows: Any = r.zrevrangebyscore(index, "+inf", "-inf", start=0, num=count,
                                       withscores=True)
        return [(as_text(m), float(s)) for m, s in rows]
    score, last = after
    # Ties with the cursor's job (the same created_at): the ids below it.
    tied: Any = r.zrevrangebyscore(index, repr(score), repr(score))
    out = [(m, score) for m in map(as_text, tied) if m < last][:count]
    if len(out) < count:
        rows = r.zrevrangebyscore(index, f"({score!r}", "-inf", start=0,
                                  num=count - len(out), withscores=True)
        out += [(as_text(m), float(s)) for m, s in rows]
    return out
