# compose.yaml's stack with every service on the host's network, on loopback only: for a machine
# where containers may not talk over a bridge (`make docker-test` runs the stack so, with dockerd
# started with --bridge=none), or a host with no other use for these ports. From the repo root:
#   docker compose -f docker/compose.host.yaml up -d
#   ROUTER_PORT=7500 BALLS_API_PORT=9001 ... docker compose -f docker/compose.host.yaml up -d
# With zenoh's user/password and access control, as for compose.yaml:
#   docker compose -f docker/compose.host.yaml -f docker/compose.auth.yaml up -d
# Each service listens on 127.0.0.1 at the port its variable names (defaults: compose.yaml's
# published ports), and the twins and the logger reach the router at tcp/127.0.0.1:ROUTER_PORT.
# A file of its own, not an override of compose.yaml: an override can add ports but not remove
# them, and docker-compose 1.x refuses published ports on the host's network. The services are
# compose.yaml's otherwise (tests/test_deploy.py compares them).

x-twin: &twin
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: maglev-twin:latest
  restart: unless-stopped
  network_mode: host
  depends_on:
    router:
      condition: service_healthy

x-twin-env: &twin-env
  MAGLEV_TWIN_HOST: 127.0.0.1
  MAGLEV_TWIN_DASHBOARD_HOST: 127.0.0.1
  MAGLEV_TWIN_ZENOH_CONNECT: tcp/127.0.0.1:${ROUTER_PORT:-7447}
  MAGLEV_TWIN_ZENOH_LISTEN: ""
  MAGLEV_TWIN_TOKEN: ${MAGLEV_TWIN_TOKEN:-}

services:
  router:
    <<: *twin
    depends_on: []
    command: ["maglev-twin", "router"]
    environment:
      MAGLEV_TWIN_LISTEN: tcp/127.0.0.1:${ROUTER_PORT:-7447}
    healthcheck:
      test: ["CMD", "python", "-c", "import os, socket; port = os.environ['MAGLEV_TWIN_LISTEN'].split(',')[0].rsplit(':', 1)[1]; socket.create_connection(('127.0.0.1', int(port)), 2)"]
      interval: 2s
      timeout: 2s
      retries: 15

  twin-balls:
    <<: *twin
    environment:
      <<: *twin-env
      MAGLEV_TWIN_RIG: balls
      MAGLEV_TWIN_TWIN_ID: balls
      MAGLEV_TWIN_API_PORT: ${BALLS_API_PORT:-8001}
      MAGLEV_TWIN_VISER_PORT: ${BALLS_VISER_PORT:-8081}
      MAGLEV_TWIN_API_URL: http://127.0.0.1:${BALLS_API_PORT:-8001}/api
      MAGLEV_TWIN_DASHBOARD_URL: http://127.0.0.1:${BALLS_VISER_PORT:-8081}/

  twin-lamstf:
    <<: *twin
    environment:
      <<: *twin-env
      MAGLEV_TWIN_RIG: lamstf
      MAGLEV_TWIN_TWIN_ID: lamstf
      MAGLEV_TWIN_API_PORT: ${LAMSTF_API_PORT:-8002}
      MAGLEV_TWIN_VISER_PORT: ${LAMSTF_VISER_PORT:-8082}
      MAGLEV_TWIN_API_URL: http://127.0.0.1:${LAMSTF_API_PORT:-8002}/api
      MAGLEV_TWIN_DASHBOARD_URL: http://127.0.0.1:${LAMSTF_VISER_PORT:-8082}/

  twin-angstrom:
    <<: *twin
    environment:
      <<: *twin-env
      MAGLEV_TWIN_RIG: angstrom
      MAGLEV_TWIN_TWIN_ID: angstrom
      MAGLEV_TWIN_API_PORT: ${ANGSTROM_API_PORT:-8003}
      MAGLEV_TWIN_VISER_PORT: ${ANGSTROM_VISER_PORT:-8083}
      MAGLEV_TWIN_API_URL: http://127.0.0.1:${ANGSTROM_API_PORT:-8003}/api
      MAGLEV_TWIN_DASHBOARD_URL: http://127.0.0.1:${ANGSTROM_VISER_PORT:-8083}/

  logger:
    <<: *twin
    command: ["maglev-twin", "log"]
    healthcheck:
      disable: true  # the image's check asks serve's /api/health
    environment:
      MAGLEV_TWIN_CONNECT: tcp/127.0.0.1:${ROUTER_PORT:-7447}
      MAGLEV_TWIN_OUT: /data/maglev.mcap
      MAGLEV_TWIN_RESUME: "1"
    volumes:
      - recordings:/data

volumes:
  recordings:
