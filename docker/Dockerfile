# syntax=docker/dockerfile:1.7
# One image for the API, the gRPC server and the workers.
#   docker build -f docker/Dockerfile --build-arg TORCH_VARIANT=cpu  -t dttgf:cpu .
#   docker build -f docker/Dockerfile --build-arg TORCH_VARIANT=cuda -t dttgf:cuda .
ARG PYTHON_VERSION=3.11

FROM python:${PYTHON_VERSION}-slim AS build
ARG TORCH_VARIANT=cpu
ARG TORCH_VERSION=2.13.0
ARG TORCH_CUDA_INDEX=https://download.pytorch.org/whl/cu128
ARG TORCH_CPU_INDEX=https://download.pytorch.org/whl/cpu
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/opt/numba-cache
RUN python -m venv /opt/venv
WORKDIR /src
# torch first, from the index of the chosen variant; the project's torch==2.13.0
# pin is then already satisfied (2.13.0+cpu / 2.13.0+cu128 both match it).
RUN case "$TORCH_VARIANT" in \
      cpu)  pip install "torch==${TORCH_VERSION}" --index-url "$TORCH_CPU_INDEX" ;; \
      cuda) pip install "torch==${TORCH_VERSION}" --index-url "$TORCH_CUDA_INDEX" ;; \
      *)    echo "TORCH_VARIANT must be cpu or cuda" >&2; exit 1 ;; \
    esac
COPY pyproject.toml README.md ./
COPY dttgf_core ./dttgf_core
COPY app ./app
COPY workers ./workers
COPY proto ./proto
# The API, gRPC server and workers share the image, and workers run the learned
# solvers. "./" rather than "." so hadolint reads a path, not an unpinned package.
RUN pip install "./[service,learned]"
# Compile every numba kernel now, so a worker's first start loads them from
# the cache instead of compiling for tens of seconds.
RUN mkdir -p "$NUMBA_CACHE_DIR" && python -m workers.warm_cache

FROM python:${PYTHON_VERSION}-slim AS runtime
ENV PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/opt/numba-cache \
    PYTHONUNBUFFERED=1 \
    DTTGF_API_HOST=0.0.0.0 \
    DTTGF_GRPC_HOST=0.0.0.0
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin dttgf
COPY --from=build /opt/venv /opt/venv
COPY --from=build --chown=dttgf:dttgf /opt/numba-cache /opt/numba-cache
USER 10001:10001
WORKDIR /home/dttgf
EXPOSE 8000 50051
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-m", "app.healthcheck", "api"]
CMD ["uvicorn", "app.main:app", "--host", "0.0.0.0", "--port", "8000"]
