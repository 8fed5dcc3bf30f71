# Two Sieve replicas behind HAProxy, sharing one PostgreSQL job store; every service runs the
# one image the Dockerfile builds, in a different role (scripts/docker_entrypoint.sh).
#   docker build -t sieve .
#   SIEVE_DB_PASSWORD=$(openssl rand -hex 16) docker compose -f deploy/compose.yaml up
#   curl -s localhost:8080/v1/evaluations -H 'Content-Type: application/json' \
#        -d '{"suite": "mw8", "episodes": 10}'
# Both replicas run the job's work units; GET it from either (through the proxy) for progress.
# Videos are written by the replica that ran the episode, under its own volume, and served by
# that replica only: share one volume between the replicas (a network file system across
# machines) to serve every video from every replica.
services:
  db:
    image: sieve
    command: ["postgres"]
    environment:
      POSTGRES_PASSWORD: ${SIEVE_DB_PASSWORD:?set SIEVE_DB_PASSWORD}
    volumes: ["db:/var/lib/sieve"]
    healthcheck:
      test: ["CMD", "/usr/lib/postgresql/15/bin/pg_isready", "-h", "127.0.0.1", "-U", "sieve"]
      interval: 2s
  replica1: &replica
    image: sieve
    command: ["replica"]
    environment:
      SIEVE_JOB_STORE: postgresql://sieve:${SIEVE_DB_PASSWORD}@db:5432/sieve
      SIEVE_REPLICA: replica1
    volumes: ["data1:/var/lib/sieve"]
    depends_on:
      db: {condition: service_healthy}
  replica2:
    <<: *replica
    environment:
      SIEVE_JOB_STORE: postgresql://sieve:${SIEVE_DB_PASSWORD}@db:5432/sieve
      SIEVE_REPLICA: replica2
    volumes: ["data2:/var/lib/sieve"]
  proxy:
    image: sieve
    command: ["proxy"]
    environment:
      PROXY_BIND: 0.0.0.0:8080
      REPLICA_1: replica1:8080
      REPLICA_2: replica2:8080
    ports: ["8080:8080"]
    depends_on: [replica1, replica2]
volumes:
  db:
  data1:
  data2:
