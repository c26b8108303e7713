"""The job store: SQLite in WAL mode under the data dir, the single source of truth for jobs,
their events, idempotency keys and the registered primitive sets.

Every process (the API and each worker) opens its own connections; a write that reads before it
writes runs in ``BEGIN IMMEDIATE`` so that two processes never interleave. State changes are
UPDATEs guarded by the states they may leave from, so a terminal job (succeeded, failed,
cancelled) never changes; a trigger refuses any other UPDATE of a terminal row as a backstop.
A running job is held by a lease (owner, pid, expiry) that its worker renews; a job whose lease
has expired is claimed again as a new attempt, so no two workers run one job at once.
"""
from __future__ import annotations

import contextlib
import json
import secrets
import sqlite3
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from .models import TERMINAL

SCHEMA = f"""
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    status TEXT NOT NULL,
    request TEXT NOT NULL,
    attempt INTEGER NOT NULL DEFAULT 0,
    lost INTEGER NOT NULL DEFAULT 0,
    samples INTEGER NOT NULL DEFAULT 0,
    reward REAL,
    episode_length REAL,
    samples_per_s REAL,
    eta_s REAL,
    error_code TEXT,
    error_message TEXT,
    result TEXT,
    lease_owner TEXT,
    lease_pid INTEGER,
    lease_expires REAL,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    updated_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status, seq);
CREATE TABLE IF NOT EXISTS events (
    job_id TEXT NOT NULL,
    seq INTEGER NOT NULL,
    type TEXT NOT NULL,
    data TEXT NOT NULL,
    created_at REAL NOT NULL,
    PRIMARY KEY (job_id, seq)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS idempotency (
    key TEXT PRIMARY KEY,
    request_hash TEXT NOT NULL,
    job_id TEXT NOT NULL,
    created_at REAL
);
CREATE TABLE IF NOT EXISTS primitive_sets (
    id TEXT PRIMARY KEY,
    path TEXT NOT NULL,
    bundled INTEGER NOT NULL,
    manifest TEXT NOT NULL,
    created_at REAL NOT NULL
);
CREATE TRIGGER IF NOT EXISTS jobs_terminal_is_final BEFORE UPDATE ON jobs
WHEN OLD.status IN {TERMINAL}
BEGIN
    SELECT RAISE(ABORT, 'job is in a terminal state');
END;
"""


# A job's row as the API shows it: its columns and ``last_event``, the seq of its newest event (a
# lookup in the events' primary key; not a column, since a finished job's row never changes).
JOB_ROW = ("SELECT *, (SELECT COALESCE(MAX(seq), 0) FROM events WHERE events.job_id = jobs.id) AS last_event "
           "FROM jobs")


class QueueFull(Exception):
    """The queue holds max_queued jobs already."""


class IdempotencyConflict(Exception):
    """An Idempotency-Key reused with another request body."""


class NotFound(KeyError):
    pass


class SetInUse(Exception):
    """A primitive set that may not be deleted; the message says why."""


class JobActive(Exception):
    """A change that needs a finished job asked of a queued or running one; ``status`` says which."""

    def __init__(self, status: str):
        super().__init__(status)
        self.status = status


class AlreadyFinished(Exception):
    """A state change asked of a job in a terminal state; ``status`` says which."""

    def __init__(self, status: str):
        super().__init__(status)
        self.status = status


def new_job_id() -> str:
    return "job_" + secrets.token_hex(8)


class JobStore:
    """All reads and writes of the service's SQLite database at ``path``."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    @contextlib.contextmanager
    def connect(self) -> Iterator[sqlite3.Connection]:
        # Autocommit mode: transactions are opened explicitly where a read decides a write.
        conn = sqlite3.connect(self.path, timeout=30, isolation_level=None)
        conn.row_factory = sqlite3.Row
        conn.execute("PRAGMA busy_timeout = 30000")
        try:
            yield conn
        finally:
            conn.close()

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        with self.connect() as conn:
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    def init(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.connect() as conn:
            conn.execute("PRAGMA journal_mode = WAL")
            conn.executescript(SCHEMA)
            # Stores made before keys expired: their keys count from this start.
            if "created_at" not in {r["name"] for r in conn.execute("PRAGMA table_info(idempotency)")}:
                conn.execute("ALTER TABLE idempotency ADD COLUMN created_at REAL")
            conn.execute("UPDATE idempotency SET created_at = ? WHERE created_at IS NULL", (time.time(),))

    # --- events --------------------------------------------------------------------------

    @staticmethod
    def _add_event(conn: sqlite3.Connection, job_id: str, type_: str, data: dict, now: float) -> int:
        """Append an event inside the caller's transaction; its seq is the job's next."""
        seq = conn.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?", (job_id,)).fetchone()[0]
        conn.execute("INSERT INTO events (job_id, seq, type, data, created_at) VALUES (?, ?, ?, ?, ?)",
                     (job_id, seq, type_, json.dumps(data), now))
        return seq

    def events(self, job_id: str, after: int = 0, limit: int = 100,
               types: list[str] | None = None) -> list[sqlite3.Row]:
        """The job's events with seq > ``after`` in order, at most ``limit``; of ``types`` only
        when given (e.g. a long job's history without its thousands of progress events)."""
        where, args = "job_id = ? AND seq > ?", [job_id, after]
        if types:
            where += f" AND type IN ({', '.join('?' * len(types))})"
            args += list(types)
        with self.connect() as conn:
            return conn.execute(f"SELECT * FROM events WHERE {where} ORDER BY seq LIMIT ?", (*args, limit)).fetchall()

    # --- the API's side ------------------------------------------------------------------

    def create_job(self, request: dict, *, idempotency_key: str | None = None, request_hash: str = "",
                   max_queued: int | None = None, key_ttl_s: float | None = None) -> tuple[sqlite3.Row, bool]:
        """Insert a queued job for ``request`` (and its queued event); (row, created). A known
        ``idempotency_key`` returns its job (created False) when ``request_hash`` matches and
        raises IdempotencyConflict otherwise; keys older than ``key_ttl_s`` are forgotten (and
        so is a key whose job was deleted). QueueFull when ``max_queued`` jobs wait already;
        NotFound when the request's ``primitive_set`` is not registered (any more)."""
        with self.transaction() as conn:
            now = time.time()  # under the write lock: times follow the order of the writes
            if key_ttl_s is not None:
                conn.execute("DELETE FROM idempotency WHERE created_at < ?", (now - key_ttl_s,))
            if idempotency_key is not None:
                known = conn.execute("SELECT request_hash, job_id FROM idempotency WHERE key = ?",
                                     (idempotency_key,)).fetchone()
                if known is not None:
                    if known["request_hash"] != request_hash:
                        raise IdempotencyConflict(idempotency_key)
                    return conn.execute(JOB_ROW + " WHERE id = ?", (known["job_id"],)).fetchone(), False
            if "primitive_set" in request and conn.execute("SELECT 1 FROM primitive_sets WHERE id = ?",
                                                           (request["primitive_set"],)).fetchone() is None:
                raise NotFound(request["primitive_set"])  # deleted since the request was validated
            if max_queued is not None:
                queued = conn.execute("SELECT COUNT(*) FROM jobs WHERE status = 'queued'").fetchone()[0]
                if queued >= max_queued:
                    raise QueueFull()
            job_id = new_job_id()
            conn.execute("INSERT INTO jobs (id, status, request, created_at, updated_at) VALUES (?, 'queued', ?, ?, ?)",
                         (job_id, json.dumps(request), now, now))
            self._add_event(conn, job_id, "queued", {}, now)
            row = conn.execute(JOB_ROW + " WHERE id = ?", (job_id,)).fetchone()
            if idempotency_key is not None:
                conn.execute("INSERT INTO idempotency (key, request_hash, job_id, created_at) VALUES (?, ?, ?, ?)",
                             (idempotency_key, request_hash, job_id, now))
            return row, True

    def delete_job(self, job_id: str) -> None:
        """Remove a finished job's row, events and idempotency keys (its files are the caller's).
        Raises NotFound, or JobActive for a job that has not finished."""
        with self.transaction() as conn:
            row = conn.execute("SELECT status FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                raise NotFound(job_id)
            if row["status"] not in TERMINAL:
                raise JobActive(row["status"])
            conn.execute("DELETE FROM events WHERE job_id = ?", (job_id,))
            conn.execute("DELETE FROM idempotency WHERE job_id = ?", (job_id,))
            conn.execute("DELETE FROM jobs WHERE id = ?", (job_id,))

    def retry_after_s(self, default: float) -> float:
        """Seconds until a queue slot is likely to free: the soonest ETA of a running job
        (``default`` when none has one yet)."""
        with self.connect() as conn:
            eta = conn.execute("SELECT MIN(eta_s) FROM jobs WHERE status IN ('running', 'cancelling') "
                               "AND eta_s IS NOT NULL").fetchone()[0]
        return default if eta is None else float(eta)

    def get_job(self, job_id: str) -> sqlite3.Row | None:
        with self.connect() as conn:
            return conn.execute(JOB_ROW + " WHERE id = ?", (job_id,)).fetchone()

    def list_jobs(self, status: str | None = None, cursor: int | None = None, limit: int = 50,
                  newest_first: bool = False) -> list[sqlite3.Row]:
        """Jobs in submission order (``newest_first``: the reverse) past ``cursor`` (the seq of the
        previous page's last job; None: from the start), optionally of one status."""
        where, args = [], []
        if cursor is not None:
            where.append("seq < ?" if newest_first else "seq > ?")
            args.append(cursor)
        if status is not None:
            where.append("status = ?")
            args.append(status)
        clause = f" WHERE {' AND '.join(where)}" if where else ""
        with self.connect() as conn:
            return conn.execute(JOB_ROW + f"{clause} ORDER BY seq {'DESC' if newest_first else 'ASC'} LIMIT ?",
                                (*args, limit)).fetchall()

    def count(self, status: str) -> int:
        with self.connect() as conn:
            return conn.execute("SELECT COUNT(*) FROM jobs WHERE status = ?", (status,)).fetchone()[0]

    def request_cancel(self, job_id: str) -> sqlite3.Row:
        """A queued job becomes cancelled; a running one cancelling (its worker stops it). Raises
        NotFound, or AlreadyFinished for a terminal job."""
        with self.transaction() as conn:
            now = time.time()
            row = conn.execute("SELECT status FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                raise NotFound(job_id)
            if row["status"] in TERMINAL:
                raise AlreadyFinished(row["status"])
            if row["status"] == "queued":
                conn.execute("UPDATE jobs SET status = 'cancelled', finished_at = ?, updated_at = ?, "
                             "lease_owner = NULL WHERE id = ? AND status = 'queued'", (now, now, job_id))
                self._add_event(conn, job_id, "cancelled", {"samples": self._samples(conn, job_id)}, now)
            elif row["status"] == "running":
                conn.execute("UPDATE jobs SET status = 'cancelling', updated_at = ? "
                             "WHERE id = ? AND status = 'running'", (now, job_id))
                self._add_event(conn, job_id, "cancelling", {}, now)
            return conn.execute(JOB_ROW + " WHERE id = ?", (job_id,)).fetchone()

    @staticmethod
    def _samples(conn: sqlite3.Connection, job_id: str) -> int:
        return conn.execute("SELECT samples FROM jobs WHERE id = ?", (job_id,)).fetchone()[0]

    # --- the workers' side ---------------------------------------------------------------

    def claim(self, owner: str, pid: int, lease_s: float, max_lost: int,
              fits: Callable[[sqlite3.Row], bool] | None = None) -> sqlite3.Row | None:
        """Atomically take the next job to run: first one whose worker was lost (its lease
        expired; it resumes as a new attempt), else the oldest queued one. Returns the job row,
        now running (or cancelling) under ``owner``'s lease, or None when there is none. A lost
        job that was being cancelled is cancelled instead; one lost more than ``max_lost`` times
        fails. ``fits(row)``: only jobs it accepts are taken (the Ray executor's free resources),
        in the same order; the others wait."""
        while True:
            with self.transaction() as conn:
                now = time.time()
                query = ("SELECT * FROM jobs WHERE status = 'queued' OR (status IN ('running', 'cancelling') "
                         "AND lease_expires < ?) ORDER BY status = 'queued', seq")
                if fits is None:
                    row = conn.execute(query + " LIMIT 1", (now,)).fetchone()
                else:
                    row = next((r for r in conn.execute(query, (now,)) if fits(r)), None)
                if row is None:
                    return None
                job_id, resumed = row["id"], row["status"] != "queued"
                if resumed and (row["status"] == "cancelling" or row["lost"] + 1 > max_lost):
                    cancelled = row["status"] == "cancelling"
                    conn.execute(
                        "UPDATE jobs SET status = ?, error_code = ?, error_message = ?, lease_owner = NULL, "
                        "finished_at = ?, updated_at = ? WHERE id = ? AND status IN ('running', 'cancelling')",
                        ("cancelled" if cancelled else "failed", None if cancelled else "worker_lost",
                         None if cancelled else f"the job's worker was lost {row['lost'] + 1} times "
                                                 "(server killed or worker crashed); not retried again",
                         now, now, job_id))
                    self._add_event(conn, job_id, "cancelled" if cancelled else "failed",
                                    {"samples": row["samples"]} if cancelled else
                                    {"code": "worker_lost", "samples": row["samples"]}, now)
                    continue
                claimed = conn.execute(
                    "UPDATE jobs SET status = 'running', attempt = attempt + 1, lost = lost + ?, "
                    "lease_owner = ?, lease_pid = ?, lease_expires = ?, started_at = COALESCE(started_at, ?), "
                    "updated_at = ? WHERE id = ? AND (status = 'queued' OR (status = 'running' AND lease_expires < ?)) "
                    "RETURNING *", (int(resumed), owner, pid, now + lease_s, now, now, job_id, now)).fetchone()
                # samples: the environment steps recorded so far; the attempt resumes from the
                # job's last checkpoint, which may be an iteration or so behind them.
                self._add_event(conn, job_id, "started", {"attempt": claimed["attempt"], "samples": claimed["samples"]},
                                now)
                return claimed

    def renew(self, job_id: str, owner: str, lease_s: float) -> bool:
        """Extend ``owner``'s lease; False when the job is no longer its own."""
        now = time.time()
        with self.connect() as conn:
            cur = conn.execute("UPDATE jobs SET lease_expires = ? WHERE id = ? AND lease_owner = ? "
                               "AND status IN ('running', 'cancelling')", (now + lease_s, job_id, owner))
            return cur.rowcount == 1

    def progress(self, job_id: str, owner: str, lease_s: float, fields: dict, event: dict | None) -> str | None:
        """Record an iteration's figures (and a progress event when ``event`` is given), renewing
        the lease; returns the job's status (running or cancelling), or None when ``owner`` no
        longer holds it."""
        with self.transaction() as conn:
            now = time.time()
            row = conn.execute(
                "UPDATE jobs SET samples = ?, reward = ?, episode_length = ?, samples_per_s = ?, eta_s = ?, "
                "lease_expires = ?, updated_at = ? WHERE id = ? AND lease_owner = ? "
                "AND status IN ('running', 'cancelling') RETURNING status",
                (int(fields["samples"]), fields.get("reward"), fields.get("episode_length"),
                 fields.get("samples_per_s"), fields.get("eta_s"), now + lease_s, now, job_id, owner)).fetchone()
            if row is None:
                return None
            if event is not None:
                self._add_event(conn, job_id, "progress", event, now)
            return row["status"]

    def note(self, job_id: str, owner: str, type_: str, data: dict) -> bool:
        """Add an event of ``owner``'s running job (a retry); False when the job is not its own."""
        with self.transaction() as conn:
            held = conn.execute("SELECT 1 FROM jobs WHERE id = ? AND lease_owner = ? AND status IN ('running', "
                                "'cancelling')", (job_id, owner)).fetchone()
            if held is not None:
                self._add_event(conn, job_id, type_, data, time.time())
            return held is not None

    def finish(self, job_id: str, owner: str, status: str, data: dict, *, error: tuple[str, str] | None = None,
               result: dict | None = None) -> bool:
        """Move ``owner``'s job to terminal ``status`` with its event (``data``); ``result`` (the
        final samples, reward, episode_length) replaces the last iteration's figures. False
        (nothing changed) when the job is not running under that owner."""
        if status not in TERMINAL:
            raise ValueError(f"{status!r} is not a terminal state")
        final = result or {}
        with self.transaction() as conn:
            now = time.time()
            cur = conn.execute(
                "UPDATE jobs SET status = ?, error_code = ?, error_message = ?, result = ?, lease_owner = NULL, "
                "samples = COALESCE(?, samples), reward = COALESCE(?, reward), "
                "episode_length = COALESCE(?, episode_length), eta_s = CASE WHEN ? = 'succeeded' THEN 0 END, "
                "finished_at = ?, updated_at = ? "
                "WHERE id = ? AND lease_owner = ? AND status IN ('running', 'cancelling')",
                (status, error[0] if error else None, error[1] if error else None,
                 json.dumps(result) if result is not None else None, final.get("samples"), final.get("reward"),
                 final.get("episode_length"), status, now, now, job_id, owner))
            if cur.rowcount != 1:
                return False
            self._add_event(conn, job_id, status, data, now)
            return True

    def requeue(self, job_id: str, owner: str, reason: str) -> bool:
        """Give ``owner``'s running job back to the queue (the server is shutting down): the next
        worker resumes it from its checkpoint as a new attempt."""
        with self.transaction() as conn:
            now = time.time()
            cur = conn.execute("UPDATE jobs SET status = 'queued', lease_owner = NULL, eta_s = NULL, updated_at = ? "
                               "WHERE id = ? AND lease_owner = ? AND status = 'running'", (now, job_id, owner))
            if cur.rowcount != 1:
                return False
            self._add_event(conn, job_id, "requeued", {"reason": reason, "samples": self._samples(conn, job_id)}, now)
            return True

    def adopt(self, job_id: str, attempt: int, owner: str, pid: int, lease_s: float) -> bool:
        """Take over attempt ``attempt`` of a running job, still running elsewhere (a Ray actor
        that outlived the server that started it), under ``owner``'s lease; False when the job is
        not running that attempt."""
        with self.connect() as conn:
            cur = conn.execute("UPDATE jobs SET lease_owner = ?, lease_pid = ?, lease_expires = ? WHERE id = ? "
                               "AND attempt = ? AND status IN ('running', 'cancelling')",
                               (owner, pid, time.time() + lease_s, job_id, attempt))
            return cur.rowcount == 1

    def release(self, job_id: str) -> bool:
        """Expire a running job's lease now (its attempt was lost: a Ray node died, its actor is
        gone), so that the next claim resumes it as a new attempt from its last checkpoint."""
        with self.connect() as conn:
            cur = conn.execute("UPDATE jobs SET lease_expires = -1 WHERE id = ? AND status IN ('running', "
                               "'cancelling')", (job_id,))
            return cur.rowcount == 1

    def active(self) -> list[sqlite3.Row]:
        """The running and cancelling jobs, in submission order."""
        with self.connect() as conn:
            return conn.execute("SELECT * FROM jobs WHERE status IN ('running', 'cancelling') ORDER BY seq").fetchall()

    def expire_leases(self, is_alive: Callable[[int], bool]) -> int:
        """Expire the leases of running jobs whose worker process is gone (a server killed, a
        worker crashed), so they are claimed again at once; returns how many."""
        with self.transaction() as conn:
            rows = conn.execute("SELECT id, lease_pid FROM jobs WHERE status IN ('running', 'cancelling') "
                                "AND lease_expires >= 0").fetchall()
            dead = [r["id"] for r in rows if r["lease_pid"] is None or not is_alive(r["lease_pid"])]
            conn.executemany("UPDATE jobs SET lease_expires = -1 WHERE id = ? AND status IN ('running', 'cancelling')",
                             [(d,) for d in dead])
            return len(dead)

    # --- primitive sets ------------------------------------------------------------------

    def put_primitive_set(self, set_id: str, path: Path, bundled: bool, manifest: dict) -> tuple[sqlite3.Row, bool]:
        """Register a set (a bundled one's folder is refreshed at every start); (row, created).
        FileNotFoundError when ``path`` is gone by the time the write lock is held (a deletion of
        the same set committed in between)."""
        with self.transaction() as conn:
            if not Path(path).is_dir():
                raise FileNotFoundError(path)
            now = time.time()
            known = conn.execute("SELECT * FROM primitive_sets WHERE id = ?", (set_id,)).fetchone()
            if known is not None and not bundled:
                return known, False
            row = conn.execute(
                "INSERT INTO primitive_sets (id, path, bundled, manifest, created_at) VALUES (?, ?, ?, ?, ?) "
                "ON CONFLICT (id) DO UPDATE SET path = excluded.path, bundled = excluded.bundled, "
                "manifest = excluded.manifest RETURNING *",
                (set_id, str(path), int(bundled), json.dumps(manifest), now)).fetchone()
            return row, known is None

    def delete_primitive_set(self, set_id: str, detach: Callable[[Path], Any]) -> Any:
        """Unregister an uploaded set. ``detach(folder)`` moves its folder away under the write
        lock, so that no upload of the same content registers a folder about to vanish; returns
        what detach returned. Raises NotFound, SetInUse for a bundled set or one that a queued or
        running job trains over."""
        with self.transaction() as conn:
            row = conn.execute("SELECT * FROM primitive_sets WHERE id = ?", (set_id,)).fetchone()
            if row is None:
                raise NotFound(set_id)
            if row["bundled"]:
                raise SetInUse("it is bundled with primo (registered again at every start)")
            active = [r["id"] for r in conn.execute(
                "SELECT id FROM jobs WHERE status IN ('queued', 'running', 'cancelling') "
                "AND json_extract(request, '$.primitive_set') = ? ORDER BY seq", (set_id,))]
            if active:
                raise SetInUse(f"unfinished jobs train over it: {', '.join(active)}")
            conn.execute("DELETE FROM primitive_sets WHERE id = ?", (set_id,))
            return detach(Path(row["path"]))

    def get_primitive_set(self, set_id: str) -> sqlite3.Row | None:
        with self.connect() as conn:
            return conn.execute("SELECT * FROM primitive_sets WHERE id = ?", (set_id,)).fetchone()

    def list_primitive_sets(self) -> list[sqlite3.Row]:
        with self.connect() as conn:
            return conn.execute("SELECT * FROM primitive_sets ORDER BY bundled DESC, id").fetchall()


def decode(row: sqlite3.Row | None, column: str) -> Any:
    """A JSON column of ``row`` as Python (None when NULL)."""
    value = row[column] if row is not None else None
    return json.loads(value) if value is not None else None

