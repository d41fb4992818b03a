"""Queue workers: run the DTTGF pipeline for jobs taken from Redis (RQ)."""
