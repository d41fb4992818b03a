"""The committed gRPC stubs are what grpcio-tools generates from proto/ today,
and the servicer implements every RPC that proto declares."""

from __future__ import annotations

from pathlib import Path

import grpc

from app.grpc import codegen
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import RoutePlannerServicer


def test_stubs_are_fresh(tmp_path: Path) -> None:
    fresh = codegen.generate(tmp_path)
    assert {f.name for f in fresh} == {"route_planner_pb2.py", "route_planner_pb2.pyi",
                                       "route_planner_pb2_grpc.py"}
    for f in fresh:
        committed = codegen.GEN / "dttgf" / "v1" / f.name
        assert committed.read_text() == f.read_text(), (
            f"{committed} is stale: run python -m app.grpc.codegen")


def test_tools_and_runtime_are_one_release() -> None:
    from importlib.metadata import version

    assert version("grpcio-tools") == version("grpcio") == grpc.__version__


def test_servicer_implements_every_rpc_of_the_proto() -> None:
    rpcs = [m.name for m in pb.DESCRIPTOR.services_by_name["RoutePlanner"].methods]
    assert rpcs, "the proto declares no RPC"
    # The generated base class answers UNIMPLEMENTED; every RPC must be overridden.
    missing = [name for name in rpcs
               if getattr(RoutePlannerServicer, name) is getattr(pb_grpc.RoutePlannerServicer,
                                                                 name)]
    assert not missing, f"RoutePlannerServicer does not implement {missing}"
