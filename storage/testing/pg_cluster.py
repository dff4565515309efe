"""A throwaway PostgreSQL cluster started from the installed server binaries.

Used by the storage tests and by ``bench/store.py``; the product never imports it. PostgreSQL
refuses to run as root, so under root (CI, dev containers) the server runs as the
``postgres`` system user via ``runuser``. It listens on 127.0.0.1 on a free port with a
private socket directory, trusts local connections, and is deleted on stop.
"""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path
from types import TracebackType

import psycopg

DEFAULT_BIN_DIR = Path(os.environ.get("SPAR_PG_BIN", "/usr/lib/postgresql/15/bin"))
SYSTEM_USER = "postgres"


class PostgresClusterError(RuntimeError):
    """The throwaway cluster could not be created or started."""


class PostgresCluster:
    """initdb + pg_ctl in a temporary directory; ``url(db)`` gives SQLAlchemy URLs."""

    def __init__(self, bin_dir: Path = DEFAULT_BIN_DIR, *, durable: bool = False) -> None:
        self.bin_dir = Path(bin_dir)
        # Tests do not need fsync; the benchmark measures durable commits and asks for it.
        self.durable = durable
        self.port = 0
        self.base: Path | None = None

    def __enter__(self) -> PostgresCluster:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def start(self) -> None:
        """Create and start the cluster; raises ``PostgresClusterError`` with the server log."""
        initdb = self.bin_dir / "initdb"
        if not initdb.exists():
            raise PostgresClusterError(
                f"PostgreSQL server binaries not found in {self.bin_dir}: run `make system-deps`"
                " (or set SPAR_PG_BIN)"
            )
        self.base = Path(tempfile.mkdtemp(prefix="spar-pg-"))
        if os.geteuid() == 0:
            entry = pwd.getpwnam(SYSTEM_USER)
            os.chown(self.base, entry.pw_uid, entry.pw_gid)
        data = self.base / "data"
        self.port = _free_port()
        self._run(
            [
                str(initdb),
                "-D",
                str(data),
                "-U",
                "postgres",
                "-A",
                "trust",
                "-E",
                "UTF8",
                "--locale=C",
                "--no-sync",
            ]
        )
        options = (
            f"-p {self.port} -k {self.base} -c listen_addresses=127.0.0.1"
            f" -c fsync={'on' if self.durable else 'off'}"
            f" -c synchronous_commit={'on' if self.durable else 'off'}"
            " -c full_page_writes=off -c max_connections=50"
        )
        self._run(
            [
                str(self.bin_dir / "pg_ctl"),
                "-D",
                str(data),
                "-o",
                options,
                "-w",
                "-t",
                "60",
                "-l",
                str(self.base / "server.log"),
                "start",
            ]
        )

    def stop(self) -> None:
        """Stop the server and delete its files."""
        if self.base is None:
            return
        data = self.base / "data"
        if (data / "postmaster.pid").exists():
            self._run(
                [str(self.bin_dir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"],
                check=False,
            )
        shutil.rmtree(self.base, ignore_errors=True)
        self.base = None

    def url(self, database: str = "postgres") -> str:
        """SQLAlchemy URL of one database in this cluster (psycopg 3 driver)."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str, *, template: str | None = None) -> str:
        """CREATE DATABASE (optionally copied from a template); returns its URL."""
        suffix = f' TEMPLATE "{template}"' if template else ""
        self._admin_sql(f'CREATE DATABASE "{name}"{suffix}')
        return self.url(name)

    def drop_database(self, name: str) -> None:
        """DROP DATABASE, disconnecting anyone still on it."""
        self._admin_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    def _admin_sql(self, sql: str) -> None:
        dsn = f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres"
        with psycopg.connect(dsn, autocommit=True) as conn:
            conn.execute(sql.encode())

    def _run(self, argv: list[str], *, check: bool = True) -> None:
        if os.geteuid() == 0:
            argv = ["runuser", "-u", SYSTEM_USER, "--", *argv]
        proc = subprocess.run(argv, capture_output=True, text=True, cwd=self.base)
        if check and proc.returncode != 0:
            log = ""
            if self.base is not None and (self.base / "server.log").exists():
                log = (self.base / "server.log").read_text()[-2000:]
            raise PostgresClusterError(
                f"{' '.join(argv)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}\n{log}"
            )


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
