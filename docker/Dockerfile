# maglev-twin service image: one live twin (REST API, viser dashboard, zenoh telemetry), or any
# other maglev-twin command (`router`, `log`, `ls`).
#   docker build -f docker/Dockerfile -t maglev-twin .            (build context: the repo root)
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 -p 127.0.0.1:7447:7447 \
#       -e MAGLEV_TWIN_TOKEN=change-me -e MAGLEV_TWIN_RIG=lamstf maglev-twin
# Configured by environment variables only (server/envflags.py: every flag of serve is
# MAGLEV_TWIN_<FLAG>), so `docker run -e` / compose `environment:` override the defaults below;
# arguments after the image name replace the CMD (e.g. `maglev-twin log ...`, `maglev-twin ls`).
# Bound to 0.0.0.0 inside the container, serve requires a bearer token for REST writes and for
# the dashboard: MAGLEV_TWIN_TOKEN sets it, else a random one is generated and printed at start.
#
# Build arguments (all optional; the build works with the classic builder, no BuildKit needed):
#   BASE_IMAGE  a Debian-like image with python3 (>= 3.11) and its venv module. Default the official
#               python:3.11-slim; without a registry, `make docker-test` builds a stand-in from
#               Debian's packages (docker/base.py) and passes it here.
#   EXTRAS      pip extras to add, e.g. "batch" for `reproduce` and `sweep` (matplotlib, Dask).
# Behind a network that intercepts TLS, put its CA certificate(s) in docker/ca/*.pem (ignored by
# git). Only the build stage sees them: pip trusts them there, and the final image copies nothing
# but the installed environment, so no layer of it holds the certificates.
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS build
ARG EXTRAS=""
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
COPY docker/ca/ /tmp/ca/
RUN python3 -m venv /opt/venv \
    && if ls /tmp/ca/*.pem >/dev/null 2>&1; then \
         cat "$(/opt/venv/bin/python -c 'import pip._vendor.certifi as c; print(c.where())')" /tmp/ca/*.pem > /tmp/ca/bundle.crt; \
       fi
WORKDIR /src
COPY pyproject.toml README.md ./
COPY twin twin
COPY server server
COPY web web
RUN if [ -f /tmp/ca/bundle.crt ]; then export PIP_CERT=/tmp/ca/bundle.crt; fi \
    && /opt/venv/bin/pip install ".${EXTRAS:+[$EXTRAS]}"

FROM ${BASE_IMAGE}
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH

# A non-root runtime user; /data is where `maglev-twin log` writes (a named volume mounted there
# starts with this directory's owner), /cache/numba holds the compiled kernels.
RUN useradd --create-home --uid 10001 --user-group twin \
    && mkdir -p /data /cache/numba \
    && chown twin:twin /data /cache/numba
COPY --from=build /opt/venv /opt/venv

# numba compiles each rig's kernels on first use and caches them here, keyed by the source file
# (in /opt/venv's site-packages). Warmed at build time, as the runtime user (the cache must be
# readable and its index current for that user), for all three rigs: every mode's step, and the
# design analysis serve answers commands with (LAMSTF's complex-step Jacobian is a kernel of its
# own). `make docker-test` checks that serve then compiles nothing, and prints the start to
# healthy with this cache and with an empty one.
ENV NUMBA_CACHE_DIR=/cache/numba
USER twin
WORKDIR /home/twin
RUN python -c "from twin import make_rig; from twin.analysis import design_stability; from twin.commands import default_settings; \
[(rig.warm_up(), design_stability(rig, default_settings(rig))) for rig in map(make_rig, ('balls', 'lamstf', 'angstrom'))]"

# Defaults for serve, overridable with -e: every interface inside the container (publish the
# ports on 127.0.0.1 on the host unless the twin is meant to be reachable from the network).
ENV MAGLEV_TWIN_HOST=0.0.0.0 \
    MAGLEV_TWIN_DASHBOARD_HOST=0.0.0.0 \
    MAGLEV_TWIN_API_PORT=8000 \
    MAGLEV_TWIN_VISER_PORT=8080 \
    MAGLEV_TWIN_ZENOH_LISTEN=tcp/0.0.0.0:7447

# 8000 REST API, 8080 viser dashboard, 7447 zenoh (tcp).
EXPOSE 8000 8080 7447

# Healthy once the twin's loop runs (/api/health "ready"); slim has no curl. It asks 127.0.0.1 on
# MAGLEV_TWIN_API_PORT, so it needs MAGLEV_TWIN_HOST to include loopback (0.0.0.0 does).
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import json, os, sys, urllib.request; url = 'http://127.0.0.1:%s/api/health' % os.environ.get('MAGLEV_TWIN_API_PORT', '8000'); sys.exit(0 if json.load(urllib.request.urlopen(url, timeout=4)).get('ready') else 1)"]

CMD ["maglev-twin", "serve"]
