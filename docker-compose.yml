# dttgf on one GPU host (Compose v2 `docker compose`, or Debian's docker-compose 1.29):
#   cp .env.example .env && docker compose up -d --build && docker compose up -d --scale worker=4
# docker/check.sh builds and runs this file end to end on a machine without a registry.
# For the CUDA image with GPU workers add the override:
#   docker compose -f docker-compose.yml -f docker/compose.gpu.yml up -d --build
x-dttgf-env: &dttgf-env
  # The password goes into a URL: make it URL-safe (openssl rand -hex 24).
  DTTGF_REDIS_URL: redis://:${DTTGF_REDIS_PASSWORD:?a Redis password}@redis:6379/0
  DTTGF_API_PORT: "8000"
  DTTGF_GRPC_PORT: "50051"
  DTTGF_WORKERS_PER_HOST: ${DTTGF_WORKERS_PER_HOST:?how many workers share a host, for thread caps}
  DTTGF_MAX_SITES: ${DTTGF_MAX_SITES:-100000}
  DTTGF_RESULT_TTL_S: ${DTTGF_RESULT_TTL_S:-604800}
  DTTGF_CACHE_TTL_S: ${DTTGF_CACHE_TTL_S:-604800}
  DTTGF_CACHE_MAX_MEMORY_BYTES: ${DTTGF_CACHE_MAX_MEMORY_BYTES:-536870912}
  DTTGF_DEFAULT_TIME_LIMIT_S: ${DTTGF_DEFAULT_TIME_LIMIT_S:-10}

# Every container: no root powers, a read-only root file system (scratch space in /tmp),
# bounded memory, CPU and processes. mem_limit/cpus/pids_limit, not deploy.resources:
# Compose v1 (Debian's docker-compose 1.29) honours only these outside swarm.
x-locked: &locked
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  pids_limit: 512

x-dttgf-image: &dttgf-image
  <<: *locked
  tmpfs: [/tmp]
  image: dttgf:${DTTGF_TORCH_VARIANT:?cpu or cuda}
  build:
    context: .
    dockerfile: docker/Dockerfile
    args:
      TORCH_VARIANT: ${DTTGF_TORCH_VARIANT:?cpu or cuda}
      # Without a registry (docker/check.sh): a local Debian image, and where torch lies.
      BASE_IMAGE: ${DTTGF_BASE_IMAGE:-python:3.11-slim}
      TORCH_INDEX_URL: ${DTTGF_TORCH_INDEX_URL:-}
      TORCH_FIND_LINKS: ${DTTGF_TORCH_FIND_LINKS:-}

services:
  redis:
    <<: *locked
    image: ${DTTGF_REDIS_IMAGE:-redis:7-alpine}
    # Not published: only the dttgf containers reach it. noeviction: a full Redis refuses
    # writes (the API answers 503) rather than drop jobs; the caches stop writing first
    # (DTTGF_CACHE_MAX_MEMORY_BYTES, below maxmemory).
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec",
              "--requirepass", "${DTTGF_REDIS_PASSWORD:?a Redis password}",
              "--maxmemory", "${DTTGF_REDIS_MAXMEMORY:-2gb}",
              "--maxmemory-policy", "noeviction"]
    # The official image's entrypoint starts as root, chowns /data and drops to the redis
    # user: that needs these three back (the dttgf images run as uid 10001 and need none;
    # docker/check.sh's local Redis image starts as the redis user and uses none of them).
    cap_add: [CHOWN, SETUID, SETGID]
    environment:
      REDISCLI_AUTH: ${DTTGF_REDIS_PASSWORD:?a Redis password}
    mem_limit: ${DTTGF_REDIS_MEM_LIMIT:-3g}
    cpus: 1.0
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      # The first check runs one interval after the start, and the others wait for it.
      interval: 2s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api:
    <<: *dttgf-image
    command: ["uvicorn", "app.main:app", "--host", "0.0.0.0", "--port", "8000"]
    environment: *dttgf-env
    ports:
      - "${DTTGF_API_BIND:-127.0.0.1}:${DTTGF_API_PUBLISH:-8000}:8000"
    mem_limit: ${DTTGF_API_MEM_LIMIT:-2g}
    cpus: 2.0
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-m", "app.healthcheck", "api"]
      interval: 15s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  grpc:
    <<: *dttgf-image
    command: ["python", "-m", "app.grpc"]
    environment: *dttgf-env
    ports:
      - "${DTTGF_GRPC_BIND:-127.0.0.1}:${DTTGF_GRPC_PUBLISH:-50051}:50051"
    mem_limit: ${DTTGF_API_MEM_LIMIT:-2g}
    cpus: 2.0
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-m", "app.healthcheck", "grpc"]
      interval: 15s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  worker:
    <<: *dttgf-image
    command: ["python", "-m", "workers"]
    environment: *dttgf-env
    # A 100,000-site job peaks under 1 GB (BENCHMARKS.md); a million sites needs more.
    mem_limit: ${DTTGF_WORKER_MEM_LIMIT:-8g}
    cpus: ${DTTGF_WORKER_CPUS:-4.0}
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-m", "app.healthcheck", "worker"]
      interval: 15s
      timeout: 5s
      retries: 3
    restart: unless-stopped

volumes:
  redis-data:
