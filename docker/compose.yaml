# PostgreSQL-backed store plus a one-shot migration. Later services (console server,
# retrain worker, PX4 SITL) attach to the same database and data volume.
#   docker compose -f docker/compose.yaml up
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: spar
      POSTGRES_PASSWORD: spar
      POSTGRES_DB: spar
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U spar -d spar"]
      interval: 2s
      retries: 30

  migrate:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      SPAR_DATABASE_URL: postgresql://spar:spar@postgres:5432/spar
    command: ["db", "upgrade"]
    depends_on:
      postgres:
        condition: service_healthy
    volumes:
      - spardata:/data

volumes:
  pgdata:
  spardata:
