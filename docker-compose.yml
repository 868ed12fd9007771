# The production topology of the scaled-out service (docs/SCALE_OUT.md):
#   lb (nginx) -> api x N (stateless; python -m app.cli serve, job_runner=celery)
#   worker x M (celery -A app.jobs.celery_app worker: onboarding)
#   postgres (the one database), redis (Celery broker + result backend),
#   blobs: one volume shared by every api and worker (CAD sources, template sets).
# One image serves both roles (Dockerfile). Every setting is app/settings.py's, as ZEROPOSE_*.
# Not run by CI (no Docker engine there); tests/integration runs the same topology as processes.
#
#   POSTGRES_PASSWORD=... docker compose up -d --build --scale api=2 --scale worker=2
#   docker compose run --rm api python -m app.cli keys create --roles admin --name ops

x-zeropose-env: &zeropose-env
  ZEROPOSE_DATABASE_URL: postgresql+psycopg://zeropose:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@postgres:5432/zeropose
  ZEROPOSE_REDIS_URL: redis://redis:6379/0
  ZEROPOSE_JOB_RUNNER: celery
  ZEROPOSE_CELERY_QUEUE: zeropose-onboarding
  ZEROPOSE_DATA_DIR: /data
  ZEROPOSE_BLOB_DIR: /data/blobs
  ZEROPOSE_JOB_LEASE_S: "120"            # a running job without a heartbeat this long is taken back
  ZEROPOSE_JOB_SWEEP_INTERVAL_S: "30"    # every api replica sweeps for orphaned / unsent jobs
  ZEROPOSE_JOB_REDISPATCH_S: "600"
  ZEROPOSE_JOB_MAX_ATTEMPTS: "3"
  ZEROPOSE_JOB_RETRY_BACKOFF_S: "5"      # celery: 5 s, 10 s, 20 s, ... (capped at 600 s)
  ZEROPOSE_CELERY_VISIBILITY_TIMEOUT_S: "3600"
  ZEROPOSE_ORPHAN_BLOB_GRACE_S: "3600"   # > the longest upload / onboarding: replicas start while others write
  ZEROPOSE_LOG_JSON: "true"

x-zeropose-image: &zeropose-image
  image: zeropose:latest
  build:
    context: .
    args:
      EXTRAS: scale

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: zeropose
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
      POSTGRES_DB: zeropose
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U zeropose -d zeropose"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  redis:
    image: redis:7
    # AOF: task messages of queued jobs survive a Redis restart (the API sweepers would resend
    # them anyway, from the DB, after job_redispatch_s).
    command: ["redis-server", "--appendonly", "yes", "--save", ""]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  # Schema first, once (every api also migrates at start, under a PostgreSQL advisory lock).
  migrate:
    <<: *zeropose-image
    command: ["python", "-m", "app.cli", "migrate"]
    environment:
      <<: *zeropose-env
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    <<: *zeropose-image
    command: ["python", "-m", "app.cli", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      <<: *zeropose-env
      ZEROPOSE_POOL_SIZE: "1"              # warm estimators per replica: scale with replicas / CPUs
      ZEROPOSE_REGISTRATION_WORKERS: "0"   # candidate-pose processes per replica (cores to spare: 2-8)
      ZEROPOSE_QUEUE_SIZE: "4"
    volumes:
      - blobs:/data/blobs
    expose:
      - "8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 30
    deploy:
      replicas: 2
    stop_grace_period: 30s
    restart: unless-stopped

  worker:
    <<: *zeropose-image
    # One job at a time per container (prefetch 1, acks late); scale with --scale worker=M.
    command: ["celery", "-A", "app.jobs.celery_app", "worker", "--concurrency", "1", "--loglevel", "INFO",
              "-Q", "zeropose-onboarding", "--without-gossip", "--without-mingle"]
    environment:
      <<: *zeropose-env
    volumes:
      - blobs:/data/blobs
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    deploy:
      replicas: 2
    # SIGTERM starts a warm shutdown: the running onboarding job finishes first. If the grace
    # period runs out (SIGKILL), the job is taken back after job_lease_s and runs elsewhere.
    stop_grace_period: 5m
    restart: unless-stopped

  lb:
    image: nginx:1.27
    ports:
      - "8000:8000"
    configs:
      - source: nginx
        target: /etc/nginx/conf.d/default.conf
    depends_on:
      - api
    restart: unless-stopped

configs:
  nginx:
    content: |
      upstream zeropose_api {
        server api:8000;            # Docker DNS: every api replica
        keepalive 16;
      }
      server {
        listen 8000;
        client_max_body_size 110m;  # ZEROPOSE_MAX_UPLOAD_MB + form overhead
        location / {
          proxy_pass http://zeropose_api;
          proxy_http_version 1.1;
          proxy_set_header Connection "";
          proxy_set_header X-Request-ID $$request_id;
          proxy_read_timeout 120s;
        }
      }

volumes:
  pgdata:
  redisdata:
  # One host: a named volume. Several hosts: the same folder on shared storage, e.g. NFS:
  #   blobs:
  #     driver: local
  #     driver_opts: {type: nfs, o: "addr=nfs.example.internal,rw,nfsvers=4.1", device: ":/export/zeropose-blobs"}
  blobs:
