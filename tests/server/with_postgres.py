#!/usr/bin/env python3
"""Runs a command with a throw-away PostgreSQL cluster (pg_fixture.py): SIEVE_TEST_POSTGRES holds
its connection string while the command runs, and the cluster is removed after. Exits with the
command's status.

    python3 with_postgres.py path/to/server_jobs_test --gtest_filter='Stores/Leases.*/postgres'
"""
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pg_fixture import PgCluster  # noqa: E402

if len(sys.argv) < 2:
    sys.exit("usage: with_postgres.py COMMAND [ARGS...]")
with PgCluster() as pg:
    rc = subprocess.run(sys.argv[1:], env={**os.environ, "SIEVE_TEST_POSTGRES": pg.url()}).returncode
sys.exit(rc)
