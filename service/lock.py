"""One server per data dir: an exclusive lock on ``DATA/server.lock`` held while a server runs.

Two servers over one data dir would each run workers over one queue and each sweep the other's
half-written folders at start; the second one is refused instead. ``flock`` locks belong to the
open file, so the kernel releases the lock of a killed server (``kill -9`` included) at once; the
file itself stays, holding the last holder's pid for the message. The lock is advisory and
local to one machine (a data dir on a network filesystem shared by two machines is not
guarded).
"""
from __future__ import annotations

import fcntl
import os
import socket
from pathlib import Path

LOCK_FILE = "server.lock"


class DataDirBusy(RuntimeError):
    """Another server holds the data dir."""


class DataDirLock:
    """The lock of ``data_dir``: ``acquire`` (DataDirBusy when held), ``release``."""

    def __init__(self, data_dir: str | Path):
        self.data_dir = Path(data_dir)
        self.path = self.data_dir / LOCK_FILE
        self._file = None

    def acquire(self) -> DataDirLock:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        f = open(self.path, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "pid unknown"
            f.close()
            raise DataDirBusy(f"{self.data_dir} is in use by another primo serve ({holder}); stop it or give "
                              "this one another --data-dir") from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
        f.flush()
        self._file = f
        return self

    def release(self) -> None:
        if self._file is not None:
            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None
