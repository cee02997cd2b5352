# A zenoh router, three twins (one per rig) joined to it as zenoh clients, and a logger recording
# every twin's telemetry to MCAP on a named volume. From the repo root:
#   docker compose -f docker/compose.yaml up --build
#   MAGLEV_TWIN_TOKEN=my-secret docker compose -f docker/compose.yaml up --build   (one token for all)
# With user/password and access control on zenoh (docker/zenoh/):
#   docker compose -f docker/compose.yaml -f docker/compose.auth.yaml up --build
# Every port is published on 127.0.0.1 only:
#   balls     API http://127.0.0.1:8001/api  dashboard http://127.0.0.1:8081/
#   lamstf    API http://127.0.0.1:8002/api  dashboard http://127.0.0.1:8082/
#   angstrom  API http://127.0.0.1:8003/api  dashboard http://127.0.0.1:8083/
#   zenoh router tcp/127.0.0.1:7447 (e.g. `maglev-twin ls --connect tcp/127.0.0.1:7447`)
# The twins are configured by MAGLEV_TWIN_* variables (the flags of `maglev-twin serve`, see
# server/envflags.py); their REST writes and dashboards need the token: MAGLEV_TWIN_TOKEN, or
# without it each twin makes a random one and prints it (`docker compose logs twin-balls`).

x-twin: &twin
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: maglev-twin:latest
  restart: unless-stopped
  depends_on:
    router:
      condition: service_healthy

x-twin-env: &twin-env
  MAGLEV_TWIN_ZENOH_CONNECT: tcp/router:7447
  # Empty: no listener of its own (the image's default listens on tcp/0.0.0.0:7447), so the twin
  # joins the router as a zenoh client, a star around the router.
  MAGLEV_TWIN_ZENOH_LISTEN: ""
  MAGLEV_TWIN_TOKEN: ${MAGLEV_TWIN_TOKEN:-}

services:
  router:
    # The twins' own image running `maglev-twin router` (zenoh's router, in-process): one image to
    # build, no registry to pull from, and the same zenoh release as the twins and the logger (the
    # eclipse-zenoh package's). The official router works too, with the same endpoints:
    #   image: eclipse/zenoh:<the eclipse-zenoh version>
    #   command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    <<: *twin
    depends_on: []
    command: ["maglev-twin", "router"]
    environment:
      MAGLEV_TWIN_LISTEN: tcp/0.0.0.0:7447
    healthcheck:  # listening (the image's own check asks serve's /api/health)
      test: ["CMD", "python", "-c", "import os, socket; port = os.environ['MAGLEV_TWIN_LISTEN'].split(',')[0].rsplit(':', 1)[1]; socket.create_connection(('127.0.0.1', int(port)), 2)"]
      interval: 2s
      timeout: 2s
      retries: 15
    ports:
      - "127.0.0.1:7447:7447"

  twin-balls:
    <<: *twin
    environment:
      <<: *twin-env
      MAGLEV_TWIN_RIG: balls
      MAGLEV_TWIN_TWIN_ID: balls
      MAGLEV_TWIN_API_URL: http://127.0.0.1:8001/api
      MAGLEV_TWIN_DASHBOARD_URL: http://127.0.0.1:8081/
    ports:
      - "127.0.0.1:8001:8000"
      - "127.0.0.1:8081:8080"

  twin-lamstf:
    <<: *twin
    environment:
      <<: *twin-env
      MAGLEV_TWIN_RIG: lamstf
      MAGLEV_TWIN_TWIN_ID: lamstf
      MAGLEV_TWIN_API_URL: http://127.0.0.1:8002/api
      MAGLEV_TWIN_DASHBOARD_URL: http://127.0.0.1:8082/
    ports:
      - "127.0.0.1:8002:8000"
      - "127.0.0.1:8082:8080"

  twin-angstrom:
    <<: *twin
    environment:
      <<: *twin-env
      MAGLEV_TWIN_RIG: angstrom
      MAGLEV_TWIN_TWIN_ID: angstrom
      MAGLEV_TWIN_API_URL: http://127.0.0.1:8003/api
      MAGLEV_TWIN_DASHBOARD_URL: http://127.0.0.1:8083/
    ports:
      - "127.0.0.1:8003:8000"
      - "127.0.0.1:8083:8080"

  logger:
    # The twins' image, running `maglev-twin log` instead of serve: every twin's state and events
    # to /data/maglev.mcap; after a restart it continues in the next run.<k>.mcap (--resume).
    # Read it with `docker compose cp logger:/data .` (Foxglove, PlotJuggler).
    image: maglev-twin:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
    restart: unless-stopped
    depends_on:
      router:
        condition: service_healthy
    command: ["maglev-twin", "log"]
    healthcheck:
      disable: true  # the image's check asks serve's /api/health
    environment:
      MAGLEV_TWIN_CONNECT: tcp/router:7447
      MAGLEV_TWIN_OUT: /data/maglev.mcap
      MAGLEV_TWIN_RESUME: "1"
    volumes:
      - recordings:/data

volumes:
  recordings:
