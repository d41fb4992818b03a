# One image for the API, the gRPC server and the workers.
#   docker build -f docker/Dockerfile --build-arg TORCH_VARIANT=cpu  -t dttgf:cpu .
#   docker build -f docker/Dockerfile --build-arg TORCH_VARIANT=cuda -t dttgf:cuda .
# No "# syntax=" line: the image uses nothing beyond the built-in frontend, so BuildKit
# fetches no frontend image and the legacy builder (DOCKER_BUILDKIT=0) reads the same file.
# Without a registry, docker/check.sh makes a Debian base image and passes BASE_IMAGE and
# the torch source (TORCH_INDEX_URL, TORCH_FIND_LINKS) as build arguments.
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS build
ARG TORCH_VARIANT=cpu
ARG TORCH_VERSION=2.13.0
# Empty: the PyTorch index of the variant (download.pytorch.org/whl/cpu or /cu128).
ARG TORCH_INDEX_URL=
# Empty: none. Wheel directories or pages (URLs) searched beside the index (pip's
# PIP_FIND_LINKS: an empty one adds none).
ARG TORCH_FIND_LINKS=
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/opt/numba-cache
# python3, not python: Debian's own Python (the local base image) has no "python" command.
RUN python3 -m venv /opt/venv
WORKDIR /src
# torch first, from the variant's index; the project's torch==2.13.0 pin is then already
# satisfied (2.13.0+cpu / 2.13.0+cu128 both match it). The CPU variant names +cpu, so a
# missing CPU wheel fails the build instead of pulling a multi-GB CUDA build.
RUN case "$TORCH_VARIANT" in \
      cpu)  label="+cpu"; index="https://download.pytorch.org/whl/cpu" ;; \
      cuda) label="";     index="https://download.pytorch.org/whl/cu128" ;; \
      *)    echo "TORCH_VARIANT must be cpu or cuda" >&2; exit 1 ;; \
    esac; \
    PIP_FIND_LINKS="$TORCH_FIND_LINKS" \
      pip install "torch==${TORCH_VERSION}${label}" --index-url "${TORCH_INDEX_URL:-$index}"
# The dependencies in a layer of their own, keyed on pyproject.toml alone: a change of the
# code (or README.md, the package's readme) rebuilds from the project install on.
COPY pyproject.toml ./
RUN python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
x = p['optional-dependencies']; print('\n'.join(p['dependencies'] + x['service'] + x['learned']))" \
      > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt
COPY README.md ./
COPY dttgf_core ./dttgf_core
COPY app ./app
COPY workers ./workers
COPY proto ./proto
# The API, gRPC server and workers share the image, and workers run the learned
# solvers. "./" rather than "." so hadolint reads a path, not an unpinned package.
RUN pip install "./[service,learned]"
# Compile every numba kernel now, so a worker's first start loads them from
# the cache instead of compiling for tens of seconds. Not from /src: numba files its
# cache under each kernel's source path, so the kernels must be imported from
# site-packages, where the service imports them at run time (from /src, where
# `python -m` would find the copied sources first, no entry would ever be hit).
WORKDIR /
RUN mkdir -p "$NUMBA_CACHE_DIR" && python -m workers.warm_cache

FROM ${BASE_IMAGE} AS runtime
# The root file system is read-only at run time, and numba only uses a cache directory
# it can write to: docker/entrypoint.sh copies the build's cache (NUMBA_CACHE_SEED) into
# NUMBA_CACHE_DIR on the container's /tmp before the service starts.
ENV PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_SEED=/opt/numba-cache \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    PYTHONUNBUFFERED=1 \
    DTTGF_API_HOST=0.0.0.0 \
    DTTGF_GRPC_HOST=0.0.0.0
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin dttgf
COPY --from=build /opt/venv /opt/venv
COPY --from=build /opt/numba-cache /opt/numba-cache
COPY docker/entrypoint.sh /usr/local/bin/dttgf-entrypoint
USER 10001:10001
WORKDIR /home/dttgf
EXPOSE 8000 50051
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-m", "app.healthcheck", "api"]
ENTRYPOINT ["/usr/local/bin/dttgf-entrypoint"]
CMD ["uvicorn", "app.main:app", "--host", "0.0.0.0", "--port", "8000"]
