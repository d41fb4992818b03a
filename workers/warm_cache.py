"""``python -m workers.warm_cache``: compile every numba kernel into NUMBA_CACHE_DIR.

Run at image build time so that workers load compiled kernels on start.
"""

from __future__ import annotations

import sys

from app.core.config import get_settings
from workers.runtime import configure_threads, preload


def main() -> int:
    configure_threads(get_settings())
    print(f"numba kernels compiled and cached in {preload(get_settings().torch_device):.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
