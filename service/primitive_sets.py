"""The primitive sets a service offers: the bundled ones, registered at every start under their
names, and uploaded ones.

An upload is one archive (zip, or tar, optionally gzip-compressed) holding ``manifest.json`` and
``primitives.safetensors`` (and optionally ``pretrain_gating.safetensors``), at its top or in one
folder. Before anything is registered, every byte is read and checked: the archive's own
checksums (each zip member's CRC-32 and size; a gzip stream read to its end, where zlib checks its
trailer's CRC-32 and length), the manifest's field types, primitives.safetensors against the
SHA-256 the manifest states, and the set by ``check_primitives`` as training will read it.
A failure is an UploadError naming the file (a 422). The set is then stored under
``DATA/primitive_sets/ID/`` with a content-derived id (``CHARACTER-HASH``): uploading the same set
twice gives the same id.
"""
from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import secrets
import shutil
import sqlite3
import struct
import tarfile
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import Annotated, Literal

import pydantic

from imitation.envs import tasks
from imitation.learning.primitive_set import MANIFEST, MODELS, PRETRAIN_GATING, WEIGHTS, bundled_sets, check_primitives
from primo.files import atomic_write_bytes

from .store import JobStore

ALLOWED = (MANIFEST, WEIGHTS, PRETRAIN_GATING)
# Expanded size, checked before anything is read: a small compressed upload may unpack to much more.
MAX_UNPACKED = 256 * 2 ** 20
MAX_MEMBERS = 16
MAX_MANIFEST = 2 ** 20
GZIP_MAGIC = b"\x1f\x8b"
ZIP_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
# What decoding a damaged archive raises besides the archive modules' own errors (a corrupt
# deflate stream, a bad CRC-32, sizes or offsets that do not add up).
DECODE_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, RuntimeError, NotImplementedError,
                 struct.error, IndexError, KeyError)
Count = Annotated[int, pydantic.Field(strict=True, ge=1, le=100_000)]


class ManifestFields(pydantic.BaseModel):
    """The manifest fields the service and the trainer read, with their types (strict: true is
    not 1); other fields (clips, final_metrics, ...) are the set's own and kept as given."""

    model_config = pydantic.ConfigDict(extra="allow")
    format_version: int = pydantic.Field(strict=True)
    character: str = pydantic.Field(strict=True, max_length=64)
    k: int | None = pydantic.Field(None, strict=True, ge=1, le=64)   # MCP and MOE; null for latent, finetune
    policy: Literal[MODELS] | None = None   # the model (primitive_set.MODELS); absent: MCP
    policy_options: dict | None = None
    state_size: Count
    goal_size: Count | None = None
    action_size: Count
    tensors: list[pydantic.StrictStr] = pydantic.Field(default_factory=list, max_length=10_000)
    sha256: str = pydantic.Field(strict=True, pattern=r"^[0-9a-f]{64}$")
    pretrain_gating: pydantic.StrictStr | None = None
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


def _member_error(name: str, e: BaseException) -> UploadError:
    return UploadError(f"archive member {name} is damaged ({type(e).__name__}: {e})", PurePosixPath(name).name)


def _zip_entries(body: bytes) -> list[tuple[str, int, Callable[[], bytes]]]:
    """(name, declared size, reader) of a zip's files; reading one checks its CRC-32 and size."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(body))
        infos = [i for i in archive.infolist() if not i.is_dir()]
    except (*DECODE_ERRORS, zipfile.LargeZipFile) as e:
        raise UploadError(f"not a readable zip archive ({e})") from None
    for i in infos:
        if i.flag_bits & 0x1:
            raise UploadError(f"archive member {i.filename} is encrypted; upload an unencrypted archive",
                              PurePosixPath(i.filename).name)
        if i.compress_type not in ZIP_METHODS:
            raise UploadError(f"archive member {i.filename}: unsupported compression method {i.compress_type} "
                              "(stored or deflated only)", PurePosixPath(i.filename).name)

    def read(info: zipfile.ZipInfo) -> bytes:
        try:
            data = archive.read(info)  # the whole member: zipfile checks its CRC-32 at the end
        except DECODE_ERRORS as e:
            raise _member_error(info.filename, e) from None
        if len(data) != info.file_size:
            raise UploadError(f"archive member {info.filename}: declared {info.file_size} bytes, holds {len(data)}",
                              PurePosixPath(info.filename).name)
        return data

    return [(i.filename, i.file_size, lambda i=i: read(i)) for i in infos]


def _gunzip(body: bytes) -> bytes:
    """The whole gzip stream (members one after another) decompressed, up to MAX_UNPACKED bytes;
    zlib checks each member's trailer (CRC-32 and length), and a stream cut short is refused."""
    out, size, rest = [], 0, body
    while rest:
        if rest[:2] != GZIP_MAGIC:
            raise UploadError(f"{len(rest)} bytes of something other than gzip after the gzip stream")
        stream, pending = zlib.decompressobj(16 + zlib.MAX_WBITS), rest
        while not stream.eof:
            try:
                chunk = stream.decompress(pending, 2 ** 20)
            except zlib.error as e:
                raise UploadError(f"the gzip stream is damaged ({e}: a corrupt block, or a CRC-32 or length "
                                  "that does not match its trailer)") from None
            size += len(chunk)
            if size > MAX_UNPACKED:
                raise UploadError(f"the archive unpacks to more than {MAX_UNPACKED // 2 ** 20} MiB")
            out.append(chunk)
            pending = stream.unconsumed_tail
            if not pending and not chunk and not stream.eof:
                raise UploadError("the gzip stream is truncated (it ends before its trailer)")
        rest = stream.unused_data
    return b"".join(out)


def _tar_entries(body: bytes) -> list[tuple[str, int, Callable[[], bytes]]]:
    """(name, size, reader) of a tar's files; ``body`` is the tar itself (already unzipped)."""
    try:
        archive = tarfile.open(fileobj=io.BytesIO(body), mode="r:")
        members = []
        while (m := archive.next()) is not None:
            members.append(m)
            if len(members) > MAX_MEMBERS:
                raise UploadError(f"the archive has more than {MAX_MEMBERS} members")
    except (tarfile.TarError, *DECODE_ERRORS) as e:
        raise UploadError(f"not a zip, tar or tar.gz archive ({e})") from None
    entries = []
    for m in members:
        if m.isdir():
            continue
        if not m.isfile():
            raise UploadError(f"archive member {m.name}: only regular files are accepted (no links)")

        def read(m=m) -> bytes:
            try:
                data = archive.extractfile(m).read()
            except (tarfile.TarError, *DECODE_ERRORS) as e:
                raise _member_error(m.name, e) from None
            if len(data) != m.size:
                raise UploadError(f"archive member {m.name}: declared {m.size} bytes, holds {len(data)} (truncated)",
                                  PurePosixPath(m.name).name)
            return data

        entries.append((m.name, m.size, read))
    return entries


def read_archive(body: bytes) -> dict[str, bytes]:
    """The allowed members of a zip, tar or tar.gz archive by file name, every byte read and
    checked against the archive's own checksums (a zip member's CRC-32, the gzip trailer)."""
    if body[:4] == b"PK\x03\x04":
        entries = _zip_entries(body)
    elif body[:2] == GZIP_MAGIC:
        entries = _tar_entries(_gunzip(body))
    elif body[:3] == b"BZh" or body[:6] == b"\xfd7zXZ\x00":
        raise UploadError("unsupported compression (bzip2 or xz): upload a zip, tar or tar.gz archive")
    else:
        entries = _tar_entries(body)
    if len(entries) > MAX_MEMBERS:
        raise UploadError(f"the archive has more than {MAX_MEMBERS} members")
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


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def parse_manifest(data: bytes) -> dict:
    """An uploaded manifest.json as a dict whose fields the service reads have the right types
    (ManifestFields); an UploadError naming the field otherwise."""
    if len(data) > MAX_MANIFEST:
        raise UploadError(f"{MANIFEST} is over {MAX_MANIFEST // 2 ** 10} KiB", MANIFEST)
    try:
        manifest = json.loads(data.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise UploadError(f"{MANIFEST}: not valid JSON ({type(e).__name__}: {str(e)[:200]})", MANIFEST) from None
    if not isinstance(manifest, dict):
        raise UploadError(f"{MANIFEST}: must be a JSON object", MANIFEST)
    try:
        ManifestFields.model_validate(manifest)
    except pydantic.ValidationError as e:
        first = e.errors()[0]
        name = ".".join(str(p) for p in first["loc"])
        raise UploadError(f"{MANIFEST}: {name}: {first['msg']}", f"manifest.{name}") from None
    return manifest


def verify_hashes(files: dict[str, bytes], manifest: dict) -> None:
    """Every file whose SHA-256 the manifest states must match it (422 naming the file). A
    manifest states ``sha256``, the hash of primitives.safetensors (``export_primitives`` writes
    it), and it is required: a set without it cannot be told from a damaged one. The manifest
    states no hash of pretrain_gating.safetensors (nor of itself); that file is checked by the
    archive's own checksums and by parsing as safetensors, and is never used for training."""
    stated = {WEIGHTS: manifest["sha256"]}
    for name, want in stated.items():
        got = hashlib.sha256(files[name]).hexdigest()
        if got != want:
            raise UploadError(f"{name}: SHA-256 {got} does not match the manifest's {want}: the file is damaged "
                              "or is not the one the manifest describes", name)
    if PRETRAIN_GATING in files:
        from safetensors import SafetensorError
        from safetensors.numpy import load  # parsed without torch: the API process never imports it
        try:
            load(files[PRETRAIN_GATING])
        except (SafetensorError, ValueError, RuntimeError) as e:
            raise UploadError(f"{PRETRAIN_GATING}: not a readable safetensors file ({e})", PRETRAIN_GATING) from None


def store_upload(store: JobStore, root: Path, body: bytes) -> tuple[sqlite3.Row, bool]:
    """Validate and store an uploaded set in ``root`` (a folder per set); (its registry row, whether
    it is new)."""
    files = read_archive(body)
    verify_hashes(files, parse_manifest(files[MANIFEST]))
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
