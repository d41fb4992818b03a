"""Generate the gRPC stubs from proto/ with grpcio-tools (pinned to grpcio's version).

    python -m app.grpc.codegen [OUT_DIR]

The stubs are committed under app/grpc/gen/; tests/app/test_grpc_stubs.py
regenerates them into a temporary folder and fails when they differ.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROTO_DIR = ROOT / "proto"
PROTO = PROTO_DIR / "dttgf" / "v1" / "route_planner.proto"
GEN = Path(__file__).resolve().parent / "gen"


def generate(out: Path) -> list[Path]:
    from grpc_tools import protoc

    out.mkdir(parents=True, exist_ok=True)
    rc = protoc.main(["grpc_tools.protoc", f"-I{PROTO_DIR}", f"--python_out={out}",
                      f"--pyi_out={out}", f"--grpc_python_out={out}", str(PROTO)])
    if rc != 0:
        raise RuntimeError(f"protoc failed with {rc}")
    files = sorted((out / "dttgf" / "v1").glob("route_planner_pb2*"))
    # protoc writes absolute-package imports ("from dttgf.v1 import ..."); make them
    # relative so the stubs work from inside app.grpc.gen.
    for f in files:
        text = f.read_text()
        text = text.replace("from dttgf.v1 import route_planner_pb2",
                            "from . import route_planner_pb2")
        f.write_text(text)
    return files


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else GEN
    for f in generate(out):
        print(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
