"""Submit the bundled 2,000-site example to a running service and print the result.

    python -m app.example http://127.0.0.1:8000
"""

from __future__ import annotations

import csv
import json
import sys
import time
import urllib.request
from importlib import resources


def main(base: str = "http://127.0.0.1:8000") -> int:
    with resources.files("dttgf_core").joinpath("data/example_sites.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    body = {"sites": [{"id": f"s{i}", "x": float(r["x"]), "y": float(r["y"])}
                      for i, r in enumerate(rows)], "time_limit_s": 5}
    req = urllib.request.Request(base + "/v1/jobs", data=json.dumps(body).encode(),
                                 headers={"content-type": "application/json"}, method="POST")
    with urllib.request.urlopen(req) as resp:
        job = json.load(resp)
    print(f"submitted {job['job_id']}", file=sys.stderr)
    while True:
        with urllib.request.urlopen(f"{base}/v1/jobs/{job['job_id']}") as resp:
            view = json.load(resp)
        p = view["progress"]
        print(f"  {view['status']:<9} stage={p.get('stage')} fraction={p.get('fraction')} "
              f"best={p.get('best_length_m')}", file=sys.stderr)
        if view["status"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.5)
    with urllib.request.urlopen(f"{base}/v1/jobs/{job['job_id']}/result") as resp:
        res = json.load(resp)
    print(json.dumps({k: res[k] for k in ("length_m", "n_sites", "solver", "decoder",
                                           "timings", "cache")}))
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
