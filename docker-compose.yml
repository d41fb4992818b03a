# dttgf on one GPU host:
#   cp .env.example .env && docker compose up -d --build && docker compose up -d --scale worker=4
# For the CUDA image with GPU workers add the override:
#   docker compose -f docker-compose.yml -f docker/compose.gpu.yml up -d --build
name: dttgf

x-dttgf-env: &dttgf-env
  DTTGF_REDIS_URL: redis://redis:6379/0
  DTTGF_API_PORT: "8000"
  DTTGF_GRPC_PORT: "50051"
  DTTGF_WORKERS_PER_HOST: ${DTTGF_WORKERS_PER_HOST:?how many workers share a host, for thread caps}
  DTTGF_MAX_SITES: ${DTTGF_MAX_SITES:-100000}
  DTTGF_RESULT_TTL_S: ${DTTGF_RESULT_TTL_S:-604800}
  DTTGF_CACHE_TTL_S: ${DTTGF_CACHE_TTL_S:-604800}
  DTTGF_CACHE_MAX_MEMORY_BYTES: ${DTTGF_CACHE_MAX_MEMORY_BYTES:-536870912}
  DTTGF_DEFAULT_TIME_LIMIT_S: ${DTTGF_DEFAULT_TIME_LIMIT_S:-10}

x-dttgf-image: &dttgf-image
  image: dttgf:${DTTGF_TORCH_VARIANT:?cpu or cuda}
  build:
    context: .
    dockerfile: docker/Dockerfile
    args:
      TORCH_VARIANT: ${DTTGF_TORCH_VARIANT:?cpu or cuda}

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api:
    <<: *dttgf-image
    command: ["uvicorn", "app.main:app", "--host", "0.0.0.0", "--port", "8000"]
    environment: *dttgf-env
    ports:
      - "${DTTGF_API_PUBLISH:-8000}:8000"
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
      - "${DTTGF_GRPC_PUBLISH:-50051}:50051"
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
