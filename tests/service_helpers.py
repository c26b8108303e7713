"""What the service tests share: the bundled humanoid primitive set and a real `primo serve` subprocess."""
from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import httpx
from conftest import REPO

# Tiny transfer runs: 8 environments x 32 steps = 256 environment steps per iteration.
TINY = {"num_envs": 8, "steps_per_env": 32, "minibatch": 128, "epochs": 1}


def set_archive(folder: Path, prefix: str = "") -> bytes:
    """A primitive set folder as a tar.gz upload."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name in ("manifest.json", "primitives.safetensors"):
            tar.add(folder / name, arcname=prefix + name)
    return buf.getvalue()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`primo serve` on a loopback port (a free one unless given) over ``data_dir``, as a subprocess."""

    def __init__(self, data_dir: Path, workers: int = 1, env: dict | None = None, port: int | None = None,
                 args: tuple[str, ...] = ()):
        self.data_dir, self.workers, self.port, self.args = data_dir, workers, port or free_port(), tuple(args)
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, **(env or {})}
        self.proc: subprocess.Popen | None = None
        self.log = data_dir / "server.log"

    def start(self, timeout: float = 60.0) -> Server:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "primo", "serve", "--port", str(self.port), "--data-dir", str(self.data_dir),
                 "--workers", str(self.workers), "--log-level", "warning", *self.args],
                cwd=REPO, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"primo serve exited with {self.proc.returncode}:\n{self.log.read_text()}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"primo serve did not answer in {timeout} s:\n{self.log.read_text()}")

    def kill(self) -> None:
        """kill -9: no shutdown of any kind."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.kill()
