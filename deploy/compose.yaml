# Two service replicas on one PostgreSQL database (issue: past one process). Validate with
#   docker compose -f deploy/compose.yaml config
# Run from the repository root:
#   cp deploy/cluster.env.example deploy/cluster.env   # put real keys in; keep it 0600
#   docker compose -f deploy/compose.yaml up -d --build
# Each replica serves the whole API; each floor is driven by one replica at a time (a lease in the
# database), and the other takes the floor FLOOR_LEASE_S after its owner dies. Put both behind one load
# balancer (any request to any replica); the dashboard works through either.
name: wheelchair-nav

services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: wheelchair_nav
      POSTGRES_DB: wheelchair_nav
      POSTGRES_PASSWORD_FILE: /run/secrets/db_password
    secrets: [db_password]
    volumes:
      - db-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U wheelchair_nav -d wheelchair_nav"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  service-a: &service
    # The node name in lease holders and trip owners (NODE_NAME defaults to the host name): one per replica.
    hostname: service-a
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: wheelchair-nav:latest
    env_file: cluster.env
    environment:
      # The password is in cluster.env's WHEELCHAIR_NAV_DATABASE_URL (same secret as db_password).
      WHEELCHAIR_NAV_HOST: 0.0.0.0
      WHEELCHAIR_NAV_PORT: "8000"
      WHEELCHAIR_NAV_FLOOR_LEASE_S: "3"
    depends_on:
      db:
        condition: service_healthy
    ports:
      - "8001:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 30s
    # SIGTERM hands the floors over: unstarted trips go to the other replica, moving chairs stop.
    stop_signal: SIGTERM
    stop_grace_period: 20s
    restart: unless-stopped

  service-b:
    <<: *service
    hostname: service-b
    ports:
      - "8002:8000"

secrets:
  db_password:
    file: db_password.txt

volumes:
  db-data:
