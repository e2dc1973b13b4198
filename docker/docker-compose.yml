# hydroarm deployment: the server with its port, the SQLite store on a named volume, a health
# check on /api/health and a restart policy. Settings come from the environment (or a .env file
# next to this file):
#   HYDROARM_PORT              host and container port (default 8080)
#   HYDROARM_REALTIME_FACTOR   target real-time factor of the rig (default 1; 0 = as fast as possible)
#   HYDROARM_API_TOKEN         token that state-changing requests need (empty: none)
# Bring it up from the repository root:  docker-compose -f docker/docker-compose.yml up -d --build
version: "3.8"
services:
  hydroarm:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: hydroarm:latest
    ports:
      - "${HYDROARM_PORT:-8080}:${HYDROARM_PORT:-8080}"
    environment:
      HYDROARM_PORT: "${HYDROARM_PORT:-8080}"
      HYDROARM_REALTIME_FACTOR: "${HYDROARM_REALTIME_FACTOR:-1}"
      HYDROARM_API_TOKEN: "${HYDROARM_API_TOKEN:-}"
      HYDROARM_DB: /data/hydroarm.db
    volumes:
      - hydroarm-data:/data
    healthcheck:
      test: ["CMD-SHELL", "curl -fsS http://127.0.0.1:$${HYDROARM_PORT}/api/health || exit 1"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 10s
    restart: unless-stopped
    # The rig thread asks for SCHED_FIFO (lower jitter); without this it runs at normal priority.
    cap_add:
      - SYS_NICE
    stop_signal: SIGTERM
    stop_grace_period: 30s
volumes:
  hydroarm-data:
