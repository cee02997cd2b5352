# maglev-twin service image (deployment is issue 6 in DESIGN.md's build order; this image has
# not been built here: the development machine has no Docker engine).
#   docker build -f docker/Dockerfile -t maglev-twin .
#   docker run -p 8000:8000 -p 8080:8080 -p 7447:7447 -e MAGLEV_TWIN_TOKEN=change-me maglev-twin
# Bound to 0.0.0.0 inside the container, so REST write endpoints require the bearer token; the
# dashboard has no authentication and is exposed only because --dashboard-host asks for it.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY twin twin
COPY server server
COPY web web
RUN pip install --no-cache-dir . \
    && python -c "from twin import Simulator, make_rig; Simulator(make_rig('balls')).run(1)"  # warm numba's cache
EXPOSE 8000 8080 7447
CMD ["maglev-twin", "serve", "--host", "0.0.0.0", "--dashboard-host", "0.0.0.0", "--zenoh-listen", "tcp/0.0.0.0:7447"]
