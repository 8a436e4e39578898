"""Atomic file writes, content hashes and the one manifest format every artifact uses.

Every manifest (datasets, world-model and flow checkpoints, experts, layouts) is a JSON object
written by :func:`write_manifest`: its content plus ``field_sha256`` (a hash per top-level key)
and ``manifest_sha256`` (a hash of all of it). :func:`read_manifest` recomputes both and refuses
any edit, naming the field that changed; the data files a manifest describes are checked with
:func:`verify_data` against the size and sha256 it records.

Temp files are named ``.{name}.{pid}.{random}.tmp`` beside their target; a write first removes
the target's temp files left by dead processes (a ``kill -9`` mid-write), never a live one's.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import tempfile
from pathlib import Path

_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temp file in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)   # make the rename itself durable
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # someone else's live process
        return True
    return True


def remove_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Delete the temp files of ``path`` left by writers that died mid-write (``kill -9``).

    Only names of this module's pattern (``.{name}.{pid}.*.tmp``) whose process is gone are
    removed, so a concurrent live writer of the same target keeps its file. Returns them."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid = tmp.name[len(path.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            try:
                tmp.unlink()
                removed.append(tmp)
            except FileNotFoundError:
                pass
    return removed


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------- self-hashed manifests
MANIFEST_HASH = "manifest_sha256"     # sha256 of the canonical JSON of every other key
FIELD_HASHES = "field_sha256"         # per top-level key: sha256 of its canonical JSON (16 hex)
_RESERVED = (MANIFEST_HASH, FIELD_HASHES)


class ManifestError(ValueError):
    """A manifest is missing, unreadable, of another format or version, or was edited after it
    was written; ``field`` names the offending entry (the field whose value changed)."""

    def __init__(self, path: str | os.PathLike, field: str, message: str):
        self.path = Path(path)
        self.field = field
        self.reason = message
        super().__init__(f"{self.path}: {field}: {message}")


class CheckpointError(ValueError):
    """A checkpoint folder (a world model, a spine-and-cloud flow, a MAPPO policy) is missing a file,
    is corrupt, or does not match its manifest; the message names the field."""


def canonical_json(value: object) -> bytes:
    """The bytes a manifest hash is taken over: sorted keys, no whitespace, UTF-8."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode()


def _digest(value: object) -> str:
    return hashlib.sha256(canonical_json(value)).hexdigest()


def seal_manifest(content: dict) -> dict:
    """``content`` plus its per-field hashes and the hash of the whole (what goes on disk).

    Keys must be strings; the values must survive a JSON round trip unchanged (they are
    normalised through one here, so tuples become lists)."""
    if not isinstance(content, dict):
        raise TypeError(f"manifest content must be a dict, got {type(content).__name__}")
    for key in _RESERVED:
        if key in content:
            raise ValueError(f"manifest key {key!r} is reserved for the manifest's own hash")
    body = json.loads(canonical_json(content))
    fields = {k: _digest(v)[:16] for k, v in body.items()}
    sealed = {**body, FIELD_HASHES: fields}
    sealed[MANIFEST_HASH] = _digest(sealed)
    return sealed


def write_manifest(path: str | os.PathLike, content: dict) -> dict:
    """Seal ``content`` (see :func:`seal_manifest`) and write it to ``path`` as JSON, atomically.

    Returns ``content`` as it reads back (JSON-normalised, without the hash keys)."""
    sealed = seal_manifest(content)
    atomic_write_text(path, json.dumps(sealed, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
    return {k: v for k, v in sealed.items() if k not in _RESERVED}


def verify_manifest(sealed: object, path: str | os.PathLike = "<manifest>") -> dict:
    """The content of a sealed manifest dict; :class:`ManifestError` naming the field that was
    edited, added or removed since it was sealed."""
    if not isinstance(sealed, dict):
        raise ManifestError(path, "manifest", f"expected a JSON object, got {type(sealed).__name__}")
    stored = sealed.get(MANIFEST_HASH)
    fields = sealed.get(FIELD_HASHES)
    if not isinstance(stored, str) or not isinstance(fields, dict):
        raise ManifestError(path, MANIFEST_HASH, "missing: the manifest has no self-hash (written by an "
                            "older version or by hand); rewrite it with icwm_mj.io.write_manifest")
    body = {k: v for k, v in sealed.items() if k not in _RESERVED}
    for key in sorted(set(body) | set(fields)):
        if key not in fields:
            raise ManifestError(path, key, "added after the manifest was written")
        if key not in body:
            raise ManifestError(path, key, "removed after the manifest was written")
        if _digest(body[key])[:16] != fields[key]:
            raise ManifestError(path, key, f"edited after the manifest was written (now {_short(body[key])})")
    if _digest({**body, FIELD_HASHES: fields}) != stored:
        raise ManifestError(path, MANIFEST_HASH, "does not match the manifest's content (edited)")
    return body


def read_manifest(path: str | os.PathLike, *, format: str | None = None,
                  schema_version: int | None = None) -> dict:
    """Load and verify the manifest at ``path``: JSON, self-hash, then ``format`` and
    ``schema_version`` when given. Returns its content (without the hash keys)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ManifestError(path, "manifest", "missing (the artifact was never completely written)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(path, "manifest", f"cannot be read ({exc})") from exc
    try:
        sealed = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ManifestError(path, "manifest", f"not valid JSON ({exc})") from exc
    body = verify_manifest(sealed, path)
    if format is not None and body.get("format") != format:
        raise ManifestError(path, "format", f"expected {format!r}, got {body.get('format')!r}")
    if schema_version is not None and body.get("schema_version") != schema_version:
        raise ManifestError(path, "schema_version",
                            f"file has {body.get('schema_version')!r}, this code reads {schema_version}")
    return body


def verify_data(path: str | os.PathLike, sha256: object, nbytes: object = None, *,
                field: str = "sha256", data: bytes | None = None) -> None:
    """Raise :class:`ManifestError` unless the file at ``path`` (or ``data``, its bytes already
    read) has the manifest's size and sha256."""
    path = Path(path)
    if data is None and not path.exists():
        raise ManifestError(path, "file", "missing (the manifest names it)")
    size = len(data) if data is not None else path.stat().st_size
    if nbytes is not None and size != nbytes:
        raise ManifestError(path, "bytes", f"file is {size} bytes, the manifest says {nbytes} (truncated or replaced)")
    digest = hashlib.sha256(data).hexdigest() if data is not None else sha256_file(path)
    if digest != sha256:
        raise ManifestError(path, field, f"content hash {digest[:16]}... does not match the manifest's "
                            f"{str(sha256)[:16]}... (corrupt or replaced file)")


def read_checkpoint(folder: str | os.PathLike, blob: str, hash_field: str, *, schema_version: int,
                    what: str = "checkpoint") -> tuple[dict, bytes]:
    """A checkpoint folder's verified ``manifest.json`` and the bytes of its ``blob`` file, whose
    hash the manifest keeps under ``hash_field``. Raises :class:`CheckpointError` naming the field
    (``path`` when the folder cannot be read; ``what`` names the kind of checkpoint there)."""
    folder = Path(folder)
    try:
        manifest = read_manifest(folder / "manifest.json", schema_version=schema_version)
        data = (folder / blob).read_bytes()
        verify_data(folder / blob, manifest.get(hash_field), field=hash_field, data=data)
    except ManifestError as err:
        if err.field == "manifest":   # missing or unreadable
            raise CheckpointError(f"path: cannot read {what} at {folder}: {err}") from err
        raise CheckpointError(f"{err.field}: {err}") from err
    except OSError as err:
        raise CheckpointError(f"path: cannot read {what} at {folder}: {err}") from err
    return manifest, data


def _short(value: object) -> str:
    text = json.dumps(value, ensure_ascii=False)
    return text if len(text) <= 60 else text[:57] + "..."
