# maglev-twin service image: one live twin (REST API, viser dashboard, zenoh telemetry).
#   docker build -f docker/Dockerfile -t maglev-twin .            (build context: the repo root)
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 -p 127.0.0.1:7447:7447 \
#       -e MAGLEV_TWIN_TOKEN=change-me -e MAGLEV_TWIN_RIG=lamstf maglev-twin
# Configured by environment variables only (server/envflags.py: every flag of serve is
# MAGLEV_TWIN_<FLAG>), so `docker run -e` / compose `environment:` override the defaults below;
# arguments after the image name replace the CMD (e.g. `maglev-twin log ...`, `maglev-twin ls`).
# Bound to 0.0.0.0 inside the container, serve requires a bearer token for REST writes and for
# the dashboard: MAGLEV_TWIN_TOKEN sets it, else a random one is generated and printed at start.
# The image has not been built on the development machine (no Docker engine there);
# tests/test_deploy.py runs its install and start steps in a fresh venv instead.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# A non-root runtime user; /data is where `maglev-twin log` writes (a named volume mounted there
# starts with this directory's owner), /cache/numba holds the compiled kernels.
RUN useradd --create-home --uid 10001 --user-group twin \
    && mkdir -p /data /cache/numba \
    && chown twin:twin /data /cache/numba

WORKDIR /app
COPY pyproject.toml README.md ./
COPY twin twin
COPY server server
COPY web web
RUN pip install --no-cache-dir .

# numba compiles each rig's kernels on first use and caches them here. Warmed at build time,
# as the runtime user (the cache must be readable and its index current for that user), for
# all three rigs. Start-up of `maglev-twin serve` to /api/health ready, measured on the
# development machine (2 cores): cold cache 11-18 s per rig (balls 17.8 s, lamstf 10.5 s,
# angstrom 11.6 s), warm cache 2.0-2.5 s (balls 2.0 s, lamstf 2.1 s, angstrom 2.5 s).
ENV NUMBA_CACHE_DIR=/cache/numba
USER twin
# -P: import the installed package, not /app's copy of the sources (the current directory would
# come first on sys.path): numba's cache is keyed by the source file's path, so kernels warmed
# from /app/twin would be compiled again at run time from site-packages.
RUN python -P -c "from twin import Simulator, make_rig; [Simulator(make_rig(r)).run(10) for r in ('balls', 'lamstf', 'angstrom')]"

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
