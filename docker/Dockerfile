# hydroarm-server image. Build from the repository root:
#   docker build -f docker/Dockerfile -t hydroarm .
# Stage 1 installs with the README's script, builds, and runs the tests (all but the
# "privileged" full-disk test, which mounts a tmpfs: a docker build may not mount).
FROM debian:12 AS build
WORKDIR /src
COPY scripts/install-deps.sh scripts/
RUN bash scripts/install-deps.sh --test
COPY . .
# Chromium in a build container: /dev/shm is 64 MB there, too small for its shared memory.
ENV HYDROARM_CHROMIUM_EXTRA_ARGS=--disable-dev-shm-usage
RUN rm -rf build web/node_modules tests/browser/node_modules \
 && bash scripts/build.sh --test \
 && cd build && ctest --output-on-failure -j"$(nproc)" -LE privileged

# Stage 2: the server, the web files and the shipped experiments; no compiler, no Node.js.
FROM debian:12-slim AS runtime
COPY scripts/install-deps.sh /tmp/install-deps.sh
RUN bash /tmp/install-deps.sh --runtime && rm /tmp/install-deps.sh \
 && useradd --system --create-home --home-dir /app --shell /usr/sbin/nologin hydroarm \
 && mkdir -p /data && chown hydroarm:hydroarm /data
WORKDIR /app
COPY --from=build /src/build/server/hydroarm-server /usr/local/bin/hydroarm-server
COPY --from=build /src/web/index.html /app/web/index.html
COPY --from=build /src/web/css /app/web/css
COPY --from=build /src/web/js /app/web/js
COPY --from=build /src/web/node_modules/uplot/dist /app/web/node_modules/uplot/dist
COPY --from=build /src/experiments /app/experiments
USER hydroarm
# Settings (docker-compose.yml sets them): bind all interfaces inside the container.
ENV HYDROARM_HOST=0.0.0.0 HYDROARM_PORT=8080 HYDROARM_DB=/data/hydroarm.db HYDROARM_REALTIME_FACTOR=1
VOLUME /data
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD curl -fsS "http://127.0.0.1:${HYDROARM_PORT}/api/health" || exit 1
ENTRYPOINT ["hydroarm-server", "--web-root", "/app/web", "--experiment", "/app/experiments/swing_diarc_ls.json"]
