"""A throw-away PostgreSQL cluster for tests: initdb and pg_ctl in a temporary folder, on a
free port of 127.0.0.1, password authentication (scram-sha-256), no system service assumed.
PostgreSQL refuses to run as root, so under root the cluster runs as the `postgres` user that
Debian's package creates (or `nobody`).

    with PgCluster() as pg:
        pg.url()           # postgresql://sieve:<password>@127.0.0.1:<port>/postgres
        pg.sql("SELECT 1") # psql -At, the output's text
"""
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile


def _bin_dir():
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"),
                   key=lambda p: int(p.split("/")[4]) if p.split("/")[4].isdigit() else 0)
    if found:
        return os.path.dirname(found[-1])
    initdb = shutil.which("initdb")
    if initdb:
        return os.path.dirname(initdb)
    raise SystemExit("FAIL: no PostgreSQL server binaries (initdb); install postgresql-15 "
                     "(bash scripts/install_deps.sh)")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PgCluster:
    def __init__(self, password="pw-Secret-7b1e"):
        self.password = password
        self.bin = _bin_dir()
        self.root = tempfile.mkdtemp(prefix="sieve-pg-")
        self.data = os.path.join(self.root, "data")
        self.port = _free_port()
        self.user = None
        if os.geteuid() == 0:
            for name in ("postgres", "nobody"):
                try:
                    self.user = pwd.getpwnam(name)
                    break
                except KeyError:
                    pass
            if self.user is None:
                raise SystemExit("FAIL: running as root and no postgres or nobody user to run PostgreSQL as")
            os.chown(self.root, self.user.pw_uid, self.user.pw_gid)
        pwfile = os.path.join(self.root, "pw")
        with open(pwfile, "w") as f:
            f.write(password + "\n")
        if self.user:
            os.chown(pwfile, self.user.pw_uid, self.user.pw_gid)
        self._run("initdb", "-D", self.data, "-U", "sieve", "--pwfile", pwfile, "-A", "scram-sha-256",
                  "-E", "UTF8", "--locale", "C", "--no-sync")
        os.remove(pwfile)
        opts = (f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off")
        self._run("pg_ctl", "-D", self.data, "-l", os.path.join(self.root, "log"), "-o", opts, "-w", "-t", "60",
                  "start")

    def _run(self, tool, *args):
        cmd = [os.path.join(self.bin, tool), *args]
        if self.user:
            cmd = ["runuser", "-u", self.user.pw_name, "--", *cmd]
        r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=self.root)
        if r.returncode != 0:
            raise SystemExit(f"FAIL: {tool} exited {r.returncode}:\n{r.stdout}\n{self.log()}")
        return r.stdout

    def log(self):
        try:
            with open(os.path.join(self.root, "log")) as f:
                return f.read()[-4000:]
        except OSError:
            return ""

    def url(self, db="postgres", password=None):
        """The connection string; password="" leaves the password out (libpq then reads
        PGPASSWORD or ~/.pgpass)."""
        pw = self.password if password is None else password
        return f"postgresql://sieve{':' + pw if pw else ''}@127.0.0.1:{self.port}/{db}"

    def sql(self, query, db="postgres"):
        r = subprocess.run([os.path.join(self.bin, "psql"), "-X", "-At", "-v", "ON_ERROR_STOP=1", "-h", "127.0.0.1",
                            "-p", str(self.port), "-U", "sieve", "-d", db, "-c", query],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env={**os.environ, "PGPASSWORD": self.password})
        if r.returncode != 0:
            raise SystemExit(f"FAIL: psql {query!r}: {r.stderr}")
        return r.stdout.strip()

    def stop(self):
        if os.path.isdir(self.data):
            try:
                self._run("pg_ctl", "-D", self.data, "-m", "immediate", "-w", "stop")
            except SystemExit as e:
                print(e)
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
