#!/bin/bash
# The Sieve image's entry point: one image, four roles (deploy/compose.yaml uses three).
#   serve ARGS...   sieve serve ARGS (the default command; any other sieve subcommand works too)
#   replica ARGS... sieve serve on 0.0.0.0:8080 with --data-dir /var/lib/sieve, the shared job
#                   store $SIEVE_JOB_STORE (postgresql://...) and the name $SIEVE_REPLICA
#                   (default: the container's host name)
#   postgres        a PostgreSQL 15 server on 0.0.0.0:5432 with its data in /var/lib/sieve/pg
#                   (made on first start: user sieve, database sieve, password
#                   $POSTGRES_PASSWORD, scram-sha-256 for every host)
#   proxy           HAProxy with deploy/haproxy.cfg ($HAPROXY_CONFIG overrides), in the foreground
set -euo pipefail
SIEVE=/opt/sieve/build/sieve
PGBIN=/usr/lib/postgresql/15/bin
role=${1:-serve}
case "$role" in
  replica)
    shift
    : "${SIEVE_JOB_STORE:?replica: set SIEVE_JOB_STORE to the shared job store (a postgresql:// connection string)}"
    # sieve serve reads $SIEVE_JOB_STORE itself: the password stays off the command line (ps).
    exec "$SIEVE" serve --host 0.0.0.0 --port 8080 --data-dir /var/lib/sieve \
      --replica "${SIEVE_REPLICA:-$(hostname)}" "$@"
    ;;
  postgres)
    : "${POSTGRES_PASSWORD:?postgres: set POSTGRES_PASSWORD}"
    data=/var/lib/sieve/pg
    if [ ! -s "$data/PG_VERSION" ]; then
      pw=$(mktemp)
      printf '%s\n' "$POSTGRES_PASSWORD" > "$pw"
      "$PGBIN/initdb" -D "$data" -U sieve --pwfile "$pw" -A scram-sha-256 -E UTF8 --locale C
      rm -f "$pw"
      echo "host all all 0.0.0.0/0 scram-sha-256" >> "$data/pg_hba.conf"
      echo "host all all ::/0 scram-sha-256" >> "$data/pg_hba.conf"
      "$PGBIN/postgres" --single -D "$data" postgres <<< "CREATE DATABASE sieve;" > /dev/null
    fi
    exec "$PGBIN/postgres" -D "$data" -c listen_addresses='*' -p 5432 -k /tmp
    ;;
  proxy)
    exec haproxy -W -db -f "${HAPROXY_CONFIG:-/opt/sieve/deploy/haproxy.cfg}"
    ;;
  *)
    exec "$SIEVE" "$@"
    ;;
esac
