"""The committed gRPC stubs are what grpcio-tools generates from proto/ today."""

from __future__ import annotations

from pathlib import Path

import grpc
import grpc_tools

from app.grpc import codegen


def test_stubs_are_fresh(tmp_path: Path) -> None:
    fresh = codegen.generate(tmp_path)
    assert fresh
    for f in fresh:
        committed = codegen.GEN / "dttgf" / "v1" / f.name
        assert committed.read_text() == f.read_text(), (
            f"{committed} is stale: run python -m app.grpc.codegen")


def test_tools_and_runtime_are_one_release() -> None:
    from importlib.metadata import version

    assert version("grpcio-tools") == version("grpcio") == grpc.__version__
    assert grpc_tools is not None
