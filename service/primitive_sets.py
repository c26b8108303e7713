"""The primitive sets a service offers: the bundled ones, registered at every start under their
names, and uploaded ones.

An upload is one archive (zip, or tar, optionally gzip-compressed) holding ``manifest.json`` and
``primitives.safetensors`` (and optionally ``pretrain_gating.safetensors``), at its top or in one
folder. It is checked by ``check_primitives`` as training will read it, then stored under
``DATA/primitive_sets/ID/`` with a content-derived id (``CHARACTER-HASH``): uploading the same set
twice gives the same id.
"""
from __future__ import annotations

import hashlib
import io
import logging
import os
import secrets
import shutil
import sqlite3
import tarfile
import zipfile
from collections.abc import Callable
from pathlib import Path, PurePosixPath

from imitation.envs import tasks
from imitation.learning.primitive_set import MANIFEST, PRETRAIN_GATING, WEIGHTS, bundled_sets, check_primitives
from primo.files import atomic_write_bytes

from .store import JobStore

ALLOWED = (MANIFEST, WEIGHTS, PRETRAIN_GATING)
# Expanded size, checked before anything is read: a small compressed upload may unpack to much more.
MAX_UNPACKED = 256 * 2 ** 20
log = logging.getLogger("primo.service")


class UploadError(ValueError):
    """An upload that is not a valid primitive set; ``field`` is what to fix."""

    def __init__(self, message: str, field: str = "archive"):
        super().__init__(message)
        self.field = field


def register_bundled(store: JobStore) -> list[str]:
    """Register (or refresh) every bundled set that loads; returns their ids. A broken bundled
    set is logged and skipped rather than keeping the service from starting."""
    ids = []
    for name, folder in bundled_sets().items():
        try:
            _, manifest = check_primitives(folder)
        except ValueError as e:
            log.warning("bundled primitive set %s skipped: %s", name, e)
            continue
        store.put_primitive_set(name, folder, True, manifest)
        ids.append(name)
    return ids


def read_archive(body: bytes) -> dict[str, bytes]:
    """The allowed members of a zip or tar archive by file name."""
    entries: list[tuple[str, int, Callable[[], bytes]]] = []
    if body[:4] == b"PK\x03\x04":
        try:
            archive = zipfile.ZipFile(io.BytesIO(body))
        except zipfile.BadZipFile as e:
            raise UploadError(f"not a readable zip archive ({e})") from None
        entries = [(i.filename, i.file_size, lambda i=i: archive.read(i)) for i in archive.infolist() if not i.is_dir()]
    else:
        try:
            archive = tarfile.open(fileobj=io.BytesIO(body), mode="r:*")
            members = archive.getmembers()
        except (tarfile.TarError, EOFError, OSError) as e:
            raise UploadError(f"not a zip or tar archive ({e})") from None
        for m in members:
            if m.isdir():
                continue
            if not m.isfile():
                raise UploadError(f"archive member {m.name}: only regular files are accepted (no links)")
            entries.append((m.name, m.size, lambda m=m: archive.extractfile(m).read()))
    if sum(size for _, size, _ in entries) > MAX_UNPACKED:
        raise UploadError(f"the archive unpacks to more than {MAX_UNPACKED // 2 ** 20} MiB")
    files: dict[str, bytes] = {}
    for name, _, read in entries:
        path = PurePosixPath(name)
        if path.name not in ALLOWED or len(path.parts) > 2 or ".." in path.parts:
            raise UploadError(f"archive member {name}: only {', '.join(ALLOWED)} are accepted, at the top or in "
                              "one folder")
        if path.name in files:
            raise UploadError(f"archive member {name}: {path.name} appears twice")
        files[path.name] = read()
    for required in (MANIFEST, WEIGHTS):
        if required not in files:
            raise UploadError(f"the archive has no {required}")
    return files


def store_upload(store: JobStore, root: Path, body: bytes) -> tuple[sqlite3.Row, bool]:
    """Validate and store an uploaded set in ``root`` (a folder per set); (its registry row, whether
    it is new)."""
    files = read_archive(body)
    digest = hashlib.sha256()
    for name in ALLOWED:
        digest.update(name.encode() + b"\0" + files.get(name, b"") + b"\0")
    incoming = root / f".incoming-{secrets.token_hex(8)}"
    incoming.mkdir(parents=True)
    try:
        for name, data in files.items():
            atomic_write_bytes(incoming / name, data)
        try:
            _, manifest = check_primitives(incoming)
        except ValueError as e:
            # The checks name our temporary folder; the uploader knows the file by its name only.
            raise UploadError(str(e).replace(f"{incoming}/", "").replace(str(incoming), "archive")) from None
        if manifest["character"] not in tasks.characters():  # it becomes part of a folder name
            raise UploadError(f"manifest.json: unknown character {manifest['character']!r}; known: "
                              f"{', '.join(tasks.characters())}", "manifest.character")
        set_id = f"{manifest['character']}-{digest.hexdigest()[:12]}"
        final = root / set_id
        for _ in range(2):
            try:
                os.rename(incoming, final)  # a folder rename is atomic: a set is there whole or not at all
            except OSError:
                if not (final / MANIFEST).is_file():
                    raise
                # The same content is there already (uploaded before, or just now by another request).
            try:
                return store.put_primitive_set(set_id, final, False, manifest)
            except FileNotFoundError:
                continue  # that folder was deleted meanwhile (with its set): ours goes in its place
        raise UploadError(f"primitive set {set_id} was being deleted while it was uploaded; upload it again")
    finally:
        shutil.rmtree(incoming, ignore_errors=True)
