"""The model file: one versioned file that holds everything a trained Predictor needs.

Layout: a magic line, one JSON header line, then the payload written by ``torch.save``::

    TRIPOSE-MODEL\\n
    {"format": 1, "bytes": <payload length>, "sha256": "<payload digest>", ...}\\n
    <payload>

The payload is a tree of dicts, lists, strings, numbers and tensors only, read back with
``torch.load(weights_only=True)``: a model file cannot run code when it is loaded, as a pickled
module could. The header's length and digest tell a truncated or corrupted file from a good one
before any of it is used; its format number tells a file of another tripose from one this
version reads. What the payload holds is the Predictor's business
(:meth:`tripose.predictor.Predictor.save`); this module only writes and reads the container.
"""
from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import torch

from tripose.data.atomic import atomic_path

MAGIC = b"TRIPOSE-MODEL\n"
#: The payload's layout version. Raise it whenever a key's meaning changes: an older tripose then
#: says the file is newer than it reads, instead of answering wrongly.
FORMAT = 1
#: The suffix ``tripose-export`` suggests.
SUFFIX = ".tripose"


class ModelFileError(ValueError):
    """A file that is not a tripose model file, or one this tripose cannot read; the message names
    the file and what is wrong with it."""


def write_model(path: str | Path, payload: dict, **header: object) -> int:
    """Writes ``payload`` as a model file at ``path``, atomically (a crash leaves no file there);
    ``header``: small JSON values shown by :func:`read_header` without reading the payload.
    Returns the file's size in bytes."""
    buf = io.BytesIO()
    torch.save(payload, buf)
    data = buf.getvalue()
    head = {**header, "format": FORMAT, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    line = json.dumps(head, sort_keys=True).encode() + b"\n"
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(MAGIC)
            f.write(line)
            f.write(data)
    return len(MAGIC) + len(line) + len(data)


def _open_header(f, path: Path) -> dict:
    if f.read(len(MAGIC)) != MAGIC:
        raise ModelFileError(f"{path} is not a tripose model file (write one with tripose-export run_dir=<run> "
                             f"out=<file>{SUFFIX})")
    line = f.readline(1 << 16)
    try:
        head = json.loads(line)
    except ValueError:
        head = None
    if not isinstance(head, dict) or not isinstance(head.get("format"), int):
        raise ModelFileError(f"{path}: the model file's header is damaged (the file is corrupt: export it again)")
    if head["format"] != FORMAT:
        newer = head["format"] > FORMAT
        raise ModelFileError(f"{path} is a model file of format {head['format']}; this tripose reads format {FORMAT}: "
                             + ("update tripose to load it" if newer else
                                "export the run again with this tripose (tripose-export run_dir=<run> out=<file>)"))
    return head


def read_header(path: str | Path) -> dict:
    """The file's JSON header (format, payload size and digest, what the writer added)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    with open(path, "rb") as f:
        return _open_header(f, path)


def read_model(path: str | Path) -> tuple[dict, dict]:
    """(header, payload) of the model file at ``path``, its tensors on the CPU.

    Raises:
        FileNotFoundError: no file there.
        ModelFileError: not a model file, another format version, or truncated or corrupt.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    with open(path, "rb") as f:
        head = _open_header(f, path)
        data = f.read()
    if len(data) != head.get("bytes"):
        raise ModelFileError(f"{path} is truncated: {len(data)} of its {head.get('bytes')} payload bytes are there "
                             "(an interrupted copy or download? copy it again)")
    if hashlib.sha256(data).hexdigest() != head.get("sha256"):
        raise ModelFileError(f"{path} is corrupt: its payload does not match the digest it was written with "
                             "(copy it again, or export it again)")
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as e:  # the digest matched: a payload this torch cannot read
        raise ModelFileError(f"{path}: its payload cannot be read by this torch ({type(e).__name__}: {e})") from None
    if not isinstance(payload, dict):
        raise ModelFileError(f"{path}: the payload is not a model's (a {type(payload).__name__})")
    return head, payload
