"""MAVLink 2 signing keys: load a 32-byte secret from a key file.

A key file holds either 32 raw bytes, or 64 hexadecimal characters, or a passphrase (any other
text; the key is its SHA-256, as MAVProxy's ``signing setup <passphrase>`` derives it).
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

#: Signing timestamps count 10 µs units since 2015-01-01 00:00 UTC.
SIGNING_EPOCH = 1420070400


class SigningKeyError(ValueError):
    """The key file cannot be read or holds no usable key."""


def key_from_passphrase(passphrase: str) -> bytes:
    return hashlib.sha256(passphrase.encode()).digest()


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret stored in ``path`` (raw, hex or passphrase)."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: {exc.strerror or exc}") from None
    if len(raw) == 32:
        return raw
    text = raw.decode("utf-8", errors="replace").strip()
    if not text:
        raise SigningKeyError(f"signing key file {path} is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return key_from_passphrase(text)


def signing_timestamp(now: float | None = None) -> int:
    """The current MAVLink 2 signing timestamp (10 µs units since 2015)."""
    t = time.time() if now is None else now
    return int((max(t, SIGNING_EPOCH) - SIGNING_EPOCH) * 100_000)
