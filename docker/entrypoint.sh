#!/bin/sh
# The image's root file system is mounted read-only, and numba refuses a cache directory
# it cannot write to (it would compile every kernel again, tens of seconds). Copy the
# cache compiled at build time into the container's writable /tmp, then run the service.
set -eu
if [ -n "${NUMBA_CACHE_SEED:-}" ] && [ -d "$NUMBA_CACHE_SEED" ] && [ -n "${NUMBA_CACHE_DIR:-}" ] \
   && [ "$NUMBA_CACHE_DIR" != "$NUMBA_CACHE_SEED" ]; then
  mkdir -p "$NUMBA_CACHE_DIR"
  cp -R -p "$NUMBA_CACHE_SEED/." "$NUMBA_CACHE_DIR/"
fi
exec "$@"
