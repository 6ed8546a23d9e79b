# syntax=docker/dockerfile:1
# The gateway in a container: feeder-gateway (API, dashboard, planner, history) as user feeder.
# Not built or run by the project's tests (no Docker there): see docs/deploy.md, "Docker".
# Build from the repository's root, so that the whole source tree is the context:
#   docker build -f deploy/Dockerfile -t shrimp-feeder .
#   docker run -d --name feeder-gateway -p 8080:8080 -v feeder-data:/var/lib/feeder \
#       -v /srv/feeder/farm.json:/etc/feeder/farm.json:ro shrimp-feeder
# deploy/Dockerfile.dockerignore keeps build folders and node_modules out of the context.

# ---- 1. the dashboard (web/dist). Vite needs Node >= 20.19; Debian 12's nodejs is 18.
FROM node:22-bookworm-slim AS web
WORKDIR /src/web
COPY web/package.json web/package-lock.json ./
RUN npm ci --no-audit --no-fund --ignore-scripts
COPY web/ ./
RUN npm run build

# ---- 2. the programs, with the project's own list of Debian packages
FROM debian:bookworm AS build
WORKDIR /src
# install-deps.sh alone first: this layer is rebuilt only when the package list changes.
# It installs the whole development list (cross compiler, fuzzers, ...); only part is used here.
COPY deploy/install-deps.sh deploy/install-deps.sh
RUN deploy/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
COPY --from=web /src/web/dist web/dist
# no tests, no Cortex-M3 firmware: the image runs the gateway's programs only
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DFEEDER_TESTS=OFF -DFEEDER_CROSS=OFF \
 && cmake --build /build --target feeder-gateway feeder-bridge feederctl \
 && DESTDIR=/stage cmake --install /build --prefix /usr --component feeder --strip

# ---- 3. the runtime: the shared libraries the programs link, sqlite3 for feeder-backup, curl for the health check
FROM debian:bookworm-slim
ARG FEEDER_UID=990
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      libspdlog1.10 libfmt9 libdate-tz3 tzdata libddsc0debian libsqlite3-0 libsodium23 libmodbus5 \
      sqlite3 curl ca-certificates \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /stage/ /
# the same user as sysusers.d/feeder.conf makes on a host, with a fixed uid so that a bind-mounted
# data folder can be given to it (chown 990:990 /srv/feeder/data)
RUN groupadd --system --gid "$FEEDER_UID" feeder \
 && useradd --system --uid "$FEEDER_UID" --gid feeder --home-dir /var/lib/feeder --no-create-home \
      --shell /usr/sbin/nologin feeder \
 && install -d -o feeder -g feeder -m 0750 /var/lib/feeder
# DDS on the container's loopback: a bridge container joins this one's network namespace
# (docker run --network container:feeder-gateway ...), see docs/deploy.md
ENV CYCLONEDDS_URI=file:///etc/feeder/cyclonedds.xml
USER feeder
WORKDIR /var/lib/feeder
EXPOSE 8080
VOLUME /var/lib/feeder
# /healthz answers 200 (ok) or 503 (degraded, e.g. no bridge yet); anything else, or nothing, is unhealthy
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
  CMD code=$(curl -s -o /dev/null -w '%{http_code}' http://127.0.0.1:8080/healthz); [ "$code" = 200 ] || [ "$code" = 503 ]
ENTRYPOINT ["/usr/bin/feeder-gateway", "--config", "/etc/feeder/farm.json", "--data", "/var/lib/feeder", \
            "--web", "/usr/share/feeder/web"]
CMD ["--listen", "0.0.0.0:8080"]
