"""What a service instance is configured with (``primo serve``'s flags and environment)."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

API_KEY_ENV = "PRIMO_API_KEY"
EXECUTOR_ENV, RAY_ADDRESS_ENV = "PRIMO_EXECUTOR", "PRIMO_RAY_ADDRESS"


@dataclass(frozen=True)
class Settings:
    """data_dir: the SQLite store and every job's files. workers: training processes (0 accepts
    jobs without running them). max_queued: queued jobs beyond which a submission gets 429.
    api_key: required on /v1 when set. json_limit / upload_limit: request body limits in bytes
    (413 beyond). idempotency_ttl_s: how long an Idempotency-Key is remembered (Stripe keeps keys
    24 hours too); a later submission with the key makes a new job. max_streams /
    max_streams_per_client: event streams open at once, in total and per client address (429
    beyond). backend / device: the physics backend every job trains on and where its
    learner runs (``imitation.envs.physics``: native or warp; cpu or cuda), the machine's choice,
    not a job's. executor: where jobs run, "local" (``workers`` processes beside the API) or
    "ray" (each job a Ray actor on the cluster at ``ray_address``; None: Ray's "auto",
    $RAY_ADDRESS or the cluster `ray start --head` started on this machine)."""

    data_dir: Path
    workers: int = 1
    max_queued: int = 64
    api_key: str | None = None
    json_limit: int = 2 ** 20
    upload_limit: int = 64 * 2 ** 20
    idempotency_ttl_s: float = 24 * 3600.0
    max_streams: int = 1024
    max_streams_per_client: int = 256
    backend: str = "native"
    device: str = "cpu"
    executor: str = "local"
    ray_address: str | None = None

    @classmethod
    def from_env(cls, data_dir: Path, **kwargs) -> Settings:
        """Settings with the API key taken from ``PRIMO_API_KEY`` (unset or empty: no key), and
        the executor and Ray address from ``PRIMO_EXECUTOR`` and ``PRIMO_RAY_ADDRESS`` unless given."""
        kwargs.setdefault("executor", os.environ.get(EXECUTOR_ENV) or "local")
        kwargs.setdefault("ray_address", os.environ.get(RAY_ADDRESS_ENV) or None)
        return cls(data_dir=Path(data_dir), api_key=os.environ.get(API_KEY_ENV) or None, **kwargs)

    @property
    def db_path(self) -> Path:
        return self.data_dir / "jobs.sqlite3"

    @property
    def sets_dir(self) -> Path:
        """Uploaded primitive sets, one folder each."""
        return self.data_dir / "primitive_sets"

    @property
    def jobs_dir(self) -> Path:
        return self.data_dir / "jobs"
