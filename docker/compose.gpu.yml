# GPU override for the CUDA image: every worker reserves an NVIDIA GPU.
#   DTTGF_TORCH_VARIANT=cuda docker compose -f docker-compose.yml -f docker/compose.gpu.yml up -d
services:
  worker:
    environment:
      DTTGF_TORCH_DEVICE: cuda
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
