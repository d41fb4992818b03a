"""Settings derived from other settings: the gRPC bounds."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.core.config import Settings


def test_the_grpc_bounds_follow_the_thread_pool_and_max_sites() -> None:
    s = Settings()
    assert s.grpc_stream_limit() == s.grpc_threads // 2 == 16
    assert s.grpc_concurrent_rpc_limit() == 4 * s.grpc_threads
    # 100,000 sites of 128 bytes and 1 MiB: about 14 MB, not the old flat 64 MiB.
    assert s.grpc_receive_limit() == 100_000 * 128 + 1024 * 1024
    assert Settings(max_sites=1_000_000).grpc_receive_limit() > 128_000_000
    assert Settings(grpc_max_message_bytes=8 << 20).grpc_receive_limit() == 8 << 20
    assert Settings(grpc_threads=3).grpc_stream_limit() == 1


@pytest.mark.parametrize("over", [{"grpc_threads": 8, "grpc_max_streams": 8},
                                  {"grpc_threads": 1}])
def test_streams_must_leave_threads_for_unary_calls(over: dict) -> None:
    with pytest.raises(ValidationError, match="grpc_"):
        Settings(**over)
