"""Checkpoints: any pytree of arrays plus JSON metadata, in one self-checking file, written atomically.

File layout: ``b"JAXCOOK-CKPT 1\\n"``, an 8-byte little-endian header length, a JSON header (metadata, the
payload's byte count and sha256), then the flax msgpack payload. Writing goes to a temporary file that is
renamed into place, so an interrupted save never damages the checkpoint already there. Loading checks the
magic, the lengths and the hash (a truncated or corrupt file is named as such), then, given a template, the
tree structure and every leaf's shape and dtype (a checkpoint of another network or layout is named as such),
and any metadata the caller expects (``expect={"layout": "cramped_room"}``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import struct
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

MAGIC = b"JAXCOOK-CKPT 1\n"


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, corrupt, or does not match what the caller needs."""


def _jsonable(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"metadata value {x!r} is not JSON-serialisable")


def save_checkpoint(path: str | Path, tree: Any, metadata: Mapping[str, Any] | None = None) -> Path:
    """Write ``tree`` (a pytree of arrays) and ``metadata`` to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = serialization.msgpack_serialize(serialization.to_state_dict(jax.device_get(tree)))
    header = json.dumps(
        {"metadata": dict(metadata or {}), "payload_bytes": len(payload),
         "sha256": hashlib.sha256(payload).hexdigest()},
        default=_jsonable,
    ).encode()
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(MAGIC + struct.pack("<Q", len(header)) + header + payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def read_metadata(path: str | Path) -> dict:
    return _read(Path(path))[0]["metadata"]


def _read(path: Path) -> tuple[dict, bytes]:
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise CheckpointError(f"{path}: not a jaxcook checkpoint (bad magic)")
    off = len(MAGIC)
    if len(data) < off + 8:
        raise CheckpointError(f"{path}: truncated checkpoint (no header)")
    (hlen,) = struct.unpack("<Q", data[off : off + 8])
    off += 8
    if len(data) < off + hlen:
        raise CheckpointError(f"{path}: truncated checkpoint (header cut short)")
    try:
        header = json.loads(data[off : off + hlen])
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: corrupt checkpoint header ({e})") from None
    payload = data[off + hlen :]
    if len(payload) != header.get("payload_bytes"):
        raise CheckpointError(
            f"{path}: truncated checkpoint ({len(payload)} of {header.get('payload_bytes')} payload bytes)"
        )
    if hashlib.sha256(payload).hexdigest() != header.get("sha256"):
        raise CheckpointError(f"{path}: corrupt checkpoint (payload hash mismatch)")
    return header, payload


def load_checkpoint(path: str | Path, template: Any = None, expect: Mapping[str, Any] | None = None):
    """Read a checkpoint: ``(tree, metadata)``. With ``template`` the tree is restored into its structure,
    and every leaf's shape and dtype must match. ``expect``: metadata keys that must have these values."""
    path = Path(path)
    header, payload = _read(path)
    meta = header["metadata"]
    for key, want in (expect or {}).items():
        got = meta.get(key)
        if not _jsonable_eq(got, want):
            raise CheckpointError(f"{path}: checkpoint is for {key}={got!r}, expected {want!r}")
    state = serialization.msgpack_restore(payload)
    if template is None:
        return state, meta
    try:
        tree = serialization.from_state_dict(template, state)
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: checkpoint structure does not match ({e})") from None
    for (kp, want), got in zip(jax.tree_util.tree_flatten_with_path(template)[0], jax.tree.leaves(tree)):
        # a template leaf is an array or a jax.ShapeDtypeStruct (a template from jax.eval_shape: nothing computed)
        want_shape, got_shape = tuple(getattr(want, "shape", np.shape(want))), np.shape(got)
        want_dtype = np.dtype(want.dtype) if hasattr(want, "dtype") else np.asarray(want).dtype
        if want_shape != got_shape or want_dtype != np.asarray(got).dtype:
            raise CheckpointError(
                f"{path}: leaf {jax.tree_util.keystr(kp)} is {np.asarray(got).dtype}{list(got_shape)}, "
                f"expected {want_dtype}{list(want_shape)} (another network, layout or config?)"
            )
    return tree, meta


def _jsonable_eq(a, b) -> bool:
    return json.loads(json.dumps(a, default=_jsonable)) == json.loads(json.dumps(b, default=_jsonable))


def file_digest(path) -> str:
    """The first 16 hex digits of a file's SHA-256: what a run records of the files it trained with (BC partners, a
    warm start), so a resume with other files is refused."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
