# syntax=docker/dockerfile:1
#
# mapof-service on a companion computer, as a container. Multi-arch: linux/amd64 and
# linux/arm64 (a 64-bit Raspberry Pi OS; mavsdk 4 ships no 32-bit ARM wheel):
#
#   docker buildx build --platform linux/amd64,linux/arm64 -t mapof-service .
#
# Run it with the flight controller's serial port, host networking (Zenoh peers on the radio
# link, MAVLink over UDP if used) and the config mounted read-only; see docs/deployment.md:
#
#   docker run -d --name mapof-service --init --restart on-failure \
#     --network host --device /dev/ttyAMA0 \
#     -v /etc/mapof-service:/etc/mapof-service:ro \
#     -v mapof-data:/var/lib/mapof-service \
#     mapof-service
#
# The HEALTHCHECK runs `mapof-service health`: healthy only while the service's control loop
# keeps refreshing its health file.

FROM python:3.11-slim-bookworm AS base
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1

# Build stage: install the package from this source tree into a venv (the same script the
# tests run, so the install steps are checked without a container engine).
FROM base AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY mapof_service/ mapof_service/
COPY peers/ peers/
COPY scripts/docker-install.sh scripts/
RUN PIP_NO_CACHE_DIR=1 sh scripts/docker-install.sh /src /opt/mapof-service/venv

# Runtime stage: the venv only, run as an unprivileged user in group dialout (serial port).
FROM base AS runtime
LABEL org.opencontainers.image.title="mapof-service" \
      org.opencontainers.image.description="MAPOF collision avoidance for ArduPilot drones (MAVSDK + Zenoh)" \
      org.opencontainers.image.licenses="MIT"
RUN useradd --system --uid 10001 --gid dialout --home-dir /var/lib/mapof-service \
        --no-create-home --shell /usr/sbin/nologin mapof \
    && test "$(id -g mapof)" -eq 20 \
    && install -d -o mapof -g dialout -m 0755 /var/lib/mapof-service \
    && install -d -o root -g dialout -m 0750 /etc/mapof-service
COPY --from=build /opt/mapof-service/venv /opt/mapof-service/venv
# The health file is rewritten twice a second: keep it on /dev/shm, the one tmpfs every
# container has (the image's own layers are disk).
ENV PATH=/opt/mapof-service/venv/bin:$PATH \
    PYTHONFAULTHANDLER=1 \
    MAPOF_HEALTH_FILE=/dev/shm/mapof-service/health.json
# Numeric ids (mapof:dialout) so the runtime needs no passwd lookup.
USER 10001:20
WORKDIR /var/lib/mapof-service
# The service waits for the autopilot's position estimate (~40 s on ArduCopter) before its
# loop runs; the start period covers that.
HEALTHCHECK --interval=10s --timeout=5s --start-period=120s --retries=3 \
    CMD ["mapof-service", "health"]
ENTRYPOINT ["mapof-service"]
CMD ["run", "--config", "/etc/mapof-service/uav.yaml"]
