"""A throwaway PostgreSQL server for the tests: ``initdb`` in a temp folder, loopback only, trust auth.

The run store must work on PostgreSQL with the same code as on SQLite, so the tests run the service against a
real server rather than a mock. It is started once per test session (a cluster takes about a second to
create) and each test gets its own database on it. Nothing is reachable from outside: it listens on
127.0.0.1 only, on a free port, with its Unix socket in its own temp folder.

The server binaries are not optional: CI installs them (``.ci/run``), so a missing server is an error that
says what to install, never a skipped test.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import subprocess
import tempfile
import threading
from pathlib import Path
from types import TracebackType

import psycopg
from psycopg import sql

SEARCHED_BIN_DIRS = "/usr/lib/postgresql/*/bin"
"""Where Debian's ``postgresql`` package puts initdb, pg_ctl and postgres (they are not on PATH there)."""
SERVER_USER = "postgres"
"""The system user the server runs as when the tests run as root (initdb and postgres refuse root)."""
SUPERUSER = "postgres"
"""The database superuser initdb creates; trust auth, so no password."""
START_ATTEMPTS = 3


class PostgresUnavailableError(RuntimeError):
    """The PostgreSQL server binaries are missing, or the server did not start."""


def find_bin_dir() -> Path:
    """The folder of ``initdb``/``pg_ctl``: from PATH if it is there, else the newest Debian install."""
    on_path = shutil.which("initdb")
    if on_path is not None and shutil.which("pg_ctl") is not None:
        return Path(on_path).resolve().parent

    def version(bin_dir: Path) -> tuple[int, ...]:
        return tuple(int(part) for part in re.findall(r"\d+", bin_dir.parent.name))

    installed = sorted(
        (p.parent for p in Path("/").glob(SEARCHED_BIN_DIRS.lstrip("/") + "/initdb")),
        key=version,
    )
    if not installed:
        raise PostgresUnavailableError(
            "PostgreSQL server binaries (initdb, pg_ctl) not found on PATH or in "
            f"{SEARCHED_BIN_DIRS}: install them (Debian/Ubuntu: apt-get install -y postgresql); "
            "the run-store tests need a real server and are never skipped"
        )
    return installed[-1]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (the server binds it a moment later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class PostgresServer:
    """One PostgreSQL cluster in a temp folder; ``start()``, ``create_database()``, ``url()``, ``stop()``.

    Tuned for tests, not for keeping data: ``fsync``, ``synchronous_commit`` and ``full_page_writes`` are off
    (a crash loses the cluster, which is deleted at ``stop()`` anyway).
    """

    def __init__(self, *, bin_dir: Path | None = None, max_connections: int = 200) -> None:
        self.bin_dir = bin_dir or find_bin_dir()
        self.max_connections = max_connections
        self.port = 0
        self.root: Path | None = None
        self._run_as: list[str] = []
        self._lock = threading.Lock()
        self._databases = 0

    @property
    def data_dir(self) -> Path:
        return self._root / "data"

    @property
    def log_file(self) -> Path:
        return self._root / "server.log"

    @property
    def _root(self) -> Path:
        if self.root is None:
            raise PostgresUnavailableError("the server was not started")
        return self.root

    def start(self) -> PostgresServer:
        """initdb a fresh cluster and start it (``pg_ctl start -w`` returns once it accepts connections)."""
        try:
            self._init_and_start()
        except BaseException:
            self.stop()  # nothing left behind: the cluster folder, or a server that started after all
            raise
        return self

    def _init_and_start(self) -> None:
        # Under /tmp rather than pytest's basetemp: the basetemp folders are private to the user running
        # pytest (mode 0700), and the server may run as another user.
        self.root = Path(tempfile.mkdtemp(prefix="rewardlab-pg-"))
        if os.geteuid() == 0:
            self._run_as = ["runuser", "-u", SERVER_USER, "--"]
            shutil.chown(self.root, user=SERVER_USER)
        self._run(
            "initdb",
            "--pgdata",
            str(self.data_dir),
            "--username",
            SUPERUSER,
            "--auth",
            "trust",
            "--encoding",
            "UTF8",
            "--no-locale",  # C collation: text sorts by code point, as in SQLite, on any machine
            "--no-sync",
        )
        with (self.data_dir / "postgresql.conf").open("a") as conf:
            conf.write(
                "\n# rewardlab tests: loopback only, fast, nothing worth keeping\n"
                "listen_addresses = '127.0.0.1'\n"
                f"unix_socket_directories = '{self._root}'\n"
                f"max_connections = {self.max_connections}\n"
                "fsync = off\n"
                "synchronous_commit = off\n"
                "full_page_writes = off\n"
            )
        (self.data_dir / "pg_hba.conf").write_text(
            "# TYPE  DATABASE  USER  ADDRESS       METHOD\n"
            "local   all       all                 trust\n"
            "host    all       all   127.0.0.1/32  trust\n"
        )
        attempts_left = START_ATTEMPTS
        while True:
            # The free port may be taken between the probe and the server's bind: then try another.
            self.port = free_port()
            with (self.data_dir / "postgresql.conf").open("a") as conf:
                conf.write(f"port = {self.port}\n")  # the last setting in the file wins
            try:
                self._run(
                    "pg_ctl",
                    "start",
                    "--wait",
                    "--pgdata",
                    str(self.data_dir),
                    "--log",
                    str(self.log_file),
                )
                return
            except PostgresUnavailableError:
                attempts_left -= 1
                if not attempts_left:
                    raise

    def stop(self) -> None:
        """Stop the server (fast: roll back open transactions, disconnect clients) and delete the cluster."""
        if self.root is None:
            return
        try:
            if (self.data_dir / "postmaster.pid").exists():
                self._run(
                    "pg_ctl", "stop", "--wait", "--mode", "fast", "--pgdata", str(self.data_dir)
                )
        finally:
            shutil.rmtree(self.root, ignore_errors=True)
            self.root = None

    def url(self, dbname: str) -> str:
        """The SQLAlchemy URL of database ``dbname`` on this server (psycopg 3 over TCP on loopback)."""
        return f"postgresql+psycopg://{SUPERUSER}@127.0.0.1:{self.port}/{dbname}"

    def unique_name(self, label: str = "test") -> str:
        """A database name not used yet on this server: ``label`` (made an identifier, shortened) and a number."""
        with self._lock:
            self._databases += 1
            number = self._databases
        cleaned = re.sub(r"[^a-z0-9_]+", "_", label.lower()).strip("_") or "test"
        return f"{cleaned[:48]}_{number}"

    def create_database(self, name: str | None = None) -> str:
        """Create an empty database (``name``, or a new unique one); returns its SQLAlchemy URL."""
        name = name or self.unique_name()
        with self._admin_connection() as connection:
            connection.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
        return self.url(name)

    def drop_database(self, name: str) -> None:
        """Drop a database, disconnecting whoever is still connected to it (``WITH (FORCE)``)."""
        with self._admin_connection() as connection:
            connection.execute(
                sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name))
            )

    def _admin_connection(self) -> psycopg.Connection[tuple[object, ...]]:
        # CREATE/DROP DATABASE cannot run inside a transaction block: autocommit.
        return psycopg.connect(
            host="127.0.0.1", port=self.port, user=SUPERUSER, dbname="postgres", autocommit=True
        )

    def _run(self, program: str, *args: str) -> None:
        command = [*self._run_as, str(self.bin_dir / program), *args]
        result = subprocess.run(
            command, cwd=self._root, capture_output=True, text=True, timeout=120, check=False
        )
        if result.returncode != 0:
            log = ""
            with contextlib.suppress(OSError):
                log = self.log_file.read_text()[-4000:]
            raise PostgresUnavailableError(
                f"{' '.join(command)} exited with {result.returncode}:\n{result.stdout}{result.stderr}"
                + (f"\nserver log:\n{log}" if log else "")
            )

    def __enter__(self) -> PostgresServer:
        return self.start()

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _traceback: TracebackType | None,
    ) -> None:
        self.stop()
