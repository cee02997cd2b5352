# zenoh with user/password and access control (docker/zenoh/router.json5), over either stack:
#   docker compose -f docker/compose.yaml -f docker/compose.auth.yaml up --build
#   docker compose -f docker/compose.host.yaml -f docker/compose.auth.yaml up --build
# The twins log in as "twin" (may publish under maglev/**), the logger as "viewer" (may only
# watch). Change the passwords before use: docker/zenoh/credentials.txt (the router's
# dictionary, `user:password` a line, no comments) and the same password in twin.json5 /
# viewer.json5; then `docker compose ... up -d --force-recreate`.
services:
  router:
    environment:
      MAGLEV_TWIN_CONFIG: /zenoh/router.json5
    volumes:
      - ./zenoh/router.json5:/zenoh/router.json5:ro
      - ./zenoh/credentials.txt:/zenoh/credentials.txt:ro

  twin-balls: &twin-auth
    environment:
      MAGLEV_TWIN_ZENOH_CONFIG: /zenoh/twin.json5
    volumes:
      - ./zenoh/twin.json5:/zenoh/twin.json5:ro

  twin-lamstf: *twin-auth

  twin-angstrom: *twin-auth

  logger:
    environment:
      MAGLEV_TWIN_ZENOH_CONFIG: /zenoh/viewer.json5
    volumes:
      - ./zenoh/viewer.json5:/zenoh/viewer.json5:ro
