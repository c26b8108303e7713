"""The remote side of the Ray executor: one attempt of one job, as a Ray actor on some node.

``JobAttempt`` is created by the service (service/executors/ray_executor.py) as a named,
detached actor with the job's resources. ``start`` receives everything the attempt needs as
bytes (the primitive set's files, and when it resumes the job's last checkpoint and metrics as
the service holds them), writes them into a scratch folder of this node and trains there in a
thread; nothing is read from or written to the service's machine, so the nodes need no shared
filesystem, only primo installed. ``poll`` hands back, as the service asks, the latest
iteration's figures and every file of the run folder that changed since the service last took
it (each checkpoint as soon as it is written, with the metrics and curve), and at the end the
outcome with the gating artifact. The service writes those files into its data dir; so the
checkpoint a lost attempt resumes from is always one that left its node.

Imports neither torch nor the trainer at the top: the service process imports this module to
name the actor class, and only the actor's process trains.
"""
from __future__ import annotations

import shutil
import tempfile
import threading
import traceback
from pathlib import Path

from imitation.learning import run_folder as names
from imitation.learning.run_folder import RunFolder

from ..errors import job_failure
from . import training

# The run folder's files that travel to the service while the job runs, and at its end. The
# gating artifact's files are relative to the run folder (gating/...), like DOWNLOADS' paths.
RUN_FILES = (names.CHECKPOINT, names.METRICS, names.LEARNING_CURVE)
ARTIFACT_FILES = tuple(f"{names.GATING}/{n}" for n in (names.GATING_WEIGHTS, names.GATING_MANIFEST,
                                                       names.GATING_PRIMITIVES))


class JobAttempt:
    """Attempt ``attempt`` of job ``job_id``: ``request`` as stored, trained on ``backend``'s
    physics with its learner on ``device`` and ``threads`` torch threads."""

    def __init__(self, job_id: str, attempt: int, request: dict, backend: str, device: str, threads: int):
        self.job_id, self.attempt, self.request = job_id, attempt, request
        self.backend, self.device, self.threads = backend, device, threads
        # An earlier attempt's scratch folder on this node is an attempt that ended without
        # cleaning up (killed, or lost while its node lived on): this one replaces it.
        for left in Path(tempfile.gettempdir()).glob(f"primo-{job_id}-*"):
            shutil.rmtree(left, ignore_errors=True)
        self.scratch = Path(tempfile.mkdtemp(prefix=f"primo-{job_id}-{attempt}-"))
        self.run = RunFolder(self.scratch / "run")
        self._lock = threading.Lock()
        self._state = "starting"  # starting -> training -> succeeded | failed
        self._figures: dict | None = None
        self._files: dict[str, tuple[int, bytes]] = {}  # name -> (version, content)
        self._seen: dict[str, tuple[int, int]] = {}  # name -> (mtime_ns, size) when last read
        self._version = 0
        self._outcome: dict | None = None

    def start(self, set_name: str, set_files: dict[str, bytes], run_files: dict[str, bytes]) -> str:
        """Write the set (as a folder named ``set_name``) and the files to resume from, start
        training; returns this node's Ray id."""
        folder = self.scratch / "set" / set_name
        try:
            folder.mkdir(parents=True)
            for name, content in set_files.items():
                (folder / name).write_bytes(content)
            self.run.path.mkdir(parents=True)
            for name, content in run_files.items():
                (self.run.path / name).write_bytes(content)
        except OSError as e:  # this node's disk: the job fails saying so
            with self._lock:
                self._outcome = {"status": "failed", "error": list(job_failure(e, type(None)))}
                self._state = "failed"
            return self.node()
        with self._lock:
            self._state = "training"
        threading.Thread(target=self._train, args=(folder,), name=f"primo-{self.job_id}", daemon=True).start()
        return self.node()

    def node(self) -> str:
        """The Ray id of the node this attempt runs on."""
        import ray
        return ray.get_runtime_context().get_node_id()

    def poll(self, taken: dict[str, int]) -> dict:
        """state, the last iteration's figures, and the files whose version is newer than
        ``taken`` says the service has ({name: version}); once finished, the outcome too."""
        with self._lock:
            files = {n: (v, content) for n, (v, content) in self._files.items() if v > taken.get(n, 0)}
            return {"state": self._state, "figures": self._figures, "files": files, "outcome": self._outcome}

    def _ship(self, names_: tuple[str, ...]) -> None:
        """Read those of ``names_`` that changed since last read; they go with the next poll, all
        in one (a checkpoint never travels without the metrics written with it)."""
        changed = {}
        for name in names_:
            path = self.run.path / name
            try:
                st = path.stat()
            except FileNotFoundError:
                continue
            if self._seen.get(name) != (st.st_mtime_ns, st.st_size):
                changed[name] = path.read_bytes()
                self._seen[name] = (st.st_mtime_ns, st.st_size)
        with self._lock:
            for name, content in changed.items():
                self._version += 1
                self._files[name] = (self._version, content)

    def _on_iteration(self, row: dict) -> bool:
        # Called before this iteration's checkpoint is written: what changed on disk is the last
        # iteration's checkpoint (written after the metrics it is consistent with).
        self._ship(RUN_FILES)
        # With the iteration and budget: the service makes its progress events of these.
        figures = {**training.iteration_figures(row), "iteration": row.get("iteration"), "budget": row.get("budget")}
        with self._lock:
            self._figures = figures
        return False  # a cancel kills the actor; nothing to stop cooperatively

    def _train(self, folder: Path) -> None:
        import torch

        from imitation.learning import transfer as trainer
        torch.set_num_threads(self.threads)
        try:
            result = training.train(trainer, self.request, folder, self.run.path, self._on_iteration, self.backend,
                                    self.device)
            self._ship(RUN_FILES + ARTIFACT_FILES)
            outcome = {"status": "succeeded", "result": training.final_figures(result)}
        except Exception as e:  # the outcome is the job's: the service records it
            code, message = job_failure(e, trainer.FieldError)
            if code == "internal_error":
                traceback.print_exc()
            self._ship(RUN_FILES)
            outcome = {"status": "failed", "error": [code, message]}
        with self._lock:
            self._outcome, self._state = outcome, outcome["status"]

    def close(self) -> None:
        """Remove the scratch folder and end this actor's process (a training thread with it)."""
        import ray
        shutil.rmtree(self.scratch, ignore_errors=True)
        ray.actor.exit_actor()
