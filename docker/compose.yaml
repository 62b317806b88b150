# The service, a Dask scheduler and two Dask workers sharing one data volume.
#   docker compose -f docker/compose.yaml up --build
# API and status page: http://localhost:8000   Dask dashboard: http://localhost:8787
# Both are published on the host's loopback only: the dashboard has no login and the
# scheduler runs whatever code it is sent, so neither may be reachable from the studio
# network (8786 is not published at all; only the compose network reaches it). To reach
# the API from other machines, set STC_API_TOKEN and change "127.0.0.1:8000:8000".
# Every container mounts the volume at /data, so the paths the API hands to the workers
# (captures in, meshes and skeletons out) are the same everywhere.
name: stc-capture

x-stc: &stc
  image: stc-capture:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  volumes:
    - stc-data:/data
  restart: unless-stopped

x-worker: &worker
  <<: *stc
  # one task at a time per worker process: a frame's reconstruction uses its cores itself
  command: ["dask", "worker", "tcp://scheduler:8786", "--nthreads", "1", "--nworkers", "1",
            "--memory-limit", "8GiB", "--death-timeout", "120"]
  depends_on:
    - scheduler

services:
  scheduler:
    <<: *stc
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786",
              "--dashboard-address", ":8787"]
    environment:
      # one frame at a time per worker thread (as the embedded cluster does): a worker that
      # dies then takes only the frame it was running with it
      DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION: "1.0"
      DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES: "3"
    ports:
      - "127.0.0.1:8787:8787"

  worker-1:
    <<: *worker

  worker-2:
    <<: *worker

  api:
    <<: *stc
    environment:
      STC_DASK_SCHEDULER: tcp://scheduler:8786
      STC_DATA_DIR: /data
      STC_RIG: ${STC_RIG:-/app/rig_config/sim-50.yaml}
      STC_API_TOKEN: ${STC_API_TOKEN:-}
      # the API binds 0.0.0.0 inside its container, which the host publishes on loopback
      # only (below); without a token it would otherwise refuse to start
      STC_ALLOW_OPEN_BIND: ${STC_ALLOW_OPEN_BIND:-true}
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      - scheduler
      - worker-1
      - worker-2
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 30s
      timeout: 5s
      retries: 3

volumes:
  stc-data: {}
