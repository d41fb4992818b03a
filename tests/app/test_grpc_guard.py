"""The guard's parts alone: client addresses and the slot counts (the server-level
behaviour is in test_grpc.py)."""

from __future__ import annotations

import pytest

from app.grpc.guard import Slots, peer_host


@pytest.mark.parametrize(("peer", "host"), [
    ("ipv4:127.0.0.1:51234", "ipv4:127.0.0.1"),
    ("ipv6:[::1]:51234", "ipv6:[::1]"),
    ("ipv6:%5B::1%5D:51234", "ipv6:[::1]"),
    ("ipv6:[2001:db8::7]:443", "ipv6:[2001:db8::7]"),
    ("unix:/run/dttgf.sock", "unix:/run/dttgf.sock"),
    ("unix:", "unix:"),
])
def test_a_peer_is_its_address_without_the_port(peer: str, host: str) -> None:
    assert peer_host(peer) == host


def test_slots_cap_each_peer_and_the_total() -> None:
    s = Slots(total=3, per_peer=2)
    assert s.acquire("a") is None and s.acquire("a") is None
    why = s.acquire("a")
    assert why is not None and "grpc_max_streams_per_peer = 2" in why and "(a)" in why
    assert s.acquire("b") is None
    why = s.acquire("c")
    assert why is not None and "grpc_max_streams = 3" in why
    s.release("a")
    assert s.open_calls() == 2
    assert s.acquire("c") is None  # a freed slot is anyone's
    assert s.acquire("a") is not None  # the total is full again
    for peer in ("a", "b", "c"):
        s.release(peer)
    assert s.open_calls() == 0 and s.acquire("a") is None and s.acquire("a") is None
