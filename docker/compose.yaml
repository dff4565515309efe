# The console on PostgreSQL: database, one-shot migration, console server, retrain worker;
# optional vehicles: the MAVLink vehicle simulator (profile "sim") or PX4 SITL ("sitl").
#   cp docker/env.example docker/.env    # then set the passwords in docker/.env
#   docker compose -f docker/compose.yaml --env-file docker/.env up --build
#   docker compose -f docker/compose.yaml --env-file docker/.env --profile sim up
# Credentials come only from docker/.env (git-ignored); this file names no secret.
# One port is published, the console's, on the host's loopback only: the 3-D map is
# served through it at /map/ behind the login (viser's own port stays inside the container).
x-spar: &spar
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: spar:latest
  env_file: [.env]
  environment:
    SPAR_DATABASE_URL: postgresql://${POSTGRES_USER:?set in docker/.env}:${POSTGRES_PASSWORD:?set in docker/.env}@postgres:5432/${POSTGRES_DB:?set in docker/.env}
    SPAR_DATA_DIR: /data
  volumes:
    - spardata:/data
  restart: unless-stopped

services:
  postgres:
    image: postgres:15
    env_file: [.env]  # POSTGRES_USER, POSTGRES_PASSWORD, POSTGRES_DB
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U \"$$POSTGRES_USER\" -d \"$$POSTGRES_DB\""]
      interval: 2s
      retries: 30
    restart: unless-stopped

  migrate:
    <<: *spar
    command: ["db", "upgrade"]
    restart: "no"
    depends_on:
      postgres:
        condition: service_healthy

  # Scales: `--scale server=2` (up to 4) runs several consoles on the one database; each
  # replica takes the next free host port of the range (8000, 8001, ...), lists every
  # sortie and relays a sortie another replica flies to it (README, "More than one
  # machine"); the replicas reach each other by their container hostnames.
  server:
    <<: *spar
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "127.0.0.1:8000-8003:8000"
      - "127.0.0.1:14540-14543:14540/udp"  # MAVLink from PX4 SITL on the host network
    depends_on:
      migrate:
        condition: service_completed_successfully

  # Scales: `--scale worker=3`; a worker needs only the database (checkpoints are in it).
  worker:
    <<: *spar
    command: ["worker"]
    volumes: []
    depends_on:
      migrate:
        condition: service_completed_successfully

  # The MAVLink vehicle simulator, sending to the server's MAVLink port and streaming its
  # FPV; the server flies it when docker/.env sets SPAR_VEHICLE=mavlink,
  # SPAR_VEHICLE_URL=udpin://0.0.0.0:14540, SPAR_VIDEO=http://vehicle-sim:8554/fpv.mjpg.
  vehicle-sim:
    <<: *spar
    profiles: ["sim"]
    command:
      - vehicle-sim
      - --url
      - udpout:server:14540
      - --preset
      - medium
      - --video-port
      - "8554"
      - --video-host
      - 0.0.0.0
    stdin_open: true  # faults are typed on stdin: docker attach, then e.g. "drop-link 5"
    depends_on:
      server:
        condition: service_started

  # PX4 software-in-the-loop (the official SIH image, no Gazebo). It runs on the host's
  # network and sends its offboard MAVLink to 127.0.0.1:14540, which the server publishes.
  # Pull the image once: it is large.
  px4-sitl:
    image: px4io/px4-sitl:latest
    profiles: ["sitl"]
    network_mode: host
    depends_on:
      server:
        condition: service_started

volumes:
  pgdata:
  spardata:
