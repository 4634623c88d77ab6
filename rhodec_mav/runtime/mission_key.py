"""Who may steer: the per-mission key, the mission instance id and the packets' HMAC
(docs/field.md, "Threat model").

* The **mission key** is 32 random bytes, stored as 64 hex characters in a key file that only
  its owner may read (mode 0600). ``rhodec-gcs run`` creates it at the first start of a mission
  (by default next to the mission log, ``LOG.key``) and reads it again when it is restarted on
  the same log; every agent gets it by path (``rhodec-agent --mission-key FILE``).
* The **mission instance id** is 16 random hex characters generated at the first start of the
  ground station and written to the mission log's header (a restart keeps it). Every packet
  carries it; an agent pins the instance of the first authenticated policy it adopts, the
  ground station accepts only its own.
* The **incarnation** counts the ground station's starts on one log (1, 2, … — a restarted
  station's packets carry a higher one; agents follow the highest incarnation). An agent's
  incarnation is its start time in milliseconds (it tells a restarted agent's sequence numbers
  from the earlier process's).
* Every packet carries ``mac`` = HMAC-SHA256(key, canonical JSON of the packet without
  ``mac``), the canonical JSON being sorted keys, no spaces, ASCII (:func:`canonical`).
  Without the key nobody can make a packet that verifies: not a policy an agent adopts, not a
  history or status the ground station counts.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import stat
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Bytes of the mission key.
KEY_BYTES = 32
#: Largest key file read (bytes): 64 hex characters and a newline, with room for whitespace.
MAX_KEY_FILE = 256
#: Length of a mission instance id (hex characters).
INSTANCE_CHARS = 16


class MissionKeyError(ValueError):
    """The key file cannot be created or read (one line for the user)."""


def key_path_for_log(log: str | Path) -> Path:
    """The default key file of mission log ``log``: ``LOG.key`` next to it."""
    p = Path(log)
    return p.with_name(p.name + ".key")


def new_instance() -> str:
    """A fresh mission instance id (16 hex characters, 64 random bits)."""
    return secrets.token_hex(INSTANCE_CHARS // 2)


def create_key(path: str | Path) -> bytes:
    """Write a new random key to ``path`` (mode 0600, atomically: a reader never sees a
    partial file); raises :class:`MissionKeyError` if it exists or cannot be written."""
    p = Path(path)
    key = secrets.token_bytes(KEY_BYTES)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(key.hex() + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.link(tmp, p)  # fails if p exists: never overwrite another mission's key
    except FileExistsError:
        raise MissionKeyError(f"mission key {p} already exists") from None
    except OSError as exc:
        raise MissionKeyError(f"mission key {p}: {exc.strerror or exc}") from None
    finally:
        try:
            os.unlink(tmp)
        except OSError:
            pass
    return key


def load_key(path: str | Path) -> bytes:
    """The key in key file ``path`` (64 hex characters); refuses a file others may read."""
    p = Path(path)
    try:
        st = p.stat()
        if not stat.S_ISREG(st.st_mode):
            raise MissionKeyError(f"mission key {p} is not a regular file")
        if st.st_size > MAX_KEY_FILE:
            raise MissionKeyError(f"mission key {p} is {st.st_size} bytes, not a key file")
        if st.st_mode & 0o077:
            raise MissionKeyError(f"mission key {p} may be read by others (mode "
                                  f"{stat.S_IMODE(st.st_mode):o}); chmod 600 it")
        text = p.read_bytes().decode("ascii").strip()
    except FileNotFoundError:
        raise MissionKeyError(f"mission key {p}: no such file") from None
    except UnicodeDecodeError:
        raise MissionKeyError(f"mission key {p} is not 64 hex characters") from None
    except OSError as exc:
        raise MissionKeyError(f"mission key {p}: {exc.strerror or exc}") from None
    if len(text) != 2 * KEY_BYTES or any(ch not in "0123456789abcdefABCDEF" for ch in text):
        raise MissionKeyError(f"mission key {p} is not {2 * KEY_BYTES} hex characters")
    return bytes.fromhex(text)


def load_or_create_key(path: str | Path) -> tuple[bytes, bool]:
    """(key, created): the key of ``path``, created first if there is none."""
    if Path(path).exists():
        return load_key(path), False
    try:
        return create_key(path), True
    except MissionKeyError:
        if Path(path).exists():  # created meanwhile by another process
            return load_key(path), False
        raise


def wait_for_key(path: str | Path, timeout: float,
                 stopped: Callable[[], bool] = lambda: False) -> bytes:
    """The key of ``path``, waiting up to ``timeout`` seconds for the ground station to create
    it (polled every 50 ms); :class:`MissionKeyError` if it does not appear."""
    end = time.monotonic() + max(0.0, timeout)
    for _ in range(int(max(0.0, timeout) / 0.05) + 2):
        if Path(path).exists() or time.monotonic() >= end or stopped():
            break
        time.sleep(0.05)
    if not Path(path).exists():
        raise MissionKeyError(f"mission key {path}: no such file after {timeout:g} s (the "
                              "ground station writes it next to its log, LOG.key)")
    return load_key(path)


def canonical(d: Mapping[str, Any]) -> bytes:
    """The bytes a packet's MAC covers: its JSON object without ``mac``, keys sorted, compact,
    ASCII. A float survives a JSON round trip exactly, so sender and receiver agree."""
    body = {k: v for k, v in d.items() if k != "mac"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False).encode()


@dataclass(frozen=True)
class PacketAuth:
    """What a sender signs with and a receiver checks against.

    Parameters
    ----------
    key : the mission key (:data:`KEY_BYTES` bytes)
    instance : the mission instance id the packets carry (a receiver: the one required; None —
        an agent before it pinned one — accepts any instance whose MAC verifies)
    incarnation : the sender's incarnation (ignored by receivers)
    """

    key: bytes
    instance: str | None = None
    incarnation: int = 0

    def mac(self, d: Mapping[str, Any]) -> str:
        """HMAC-SHA256 of :func:`canonical` ``(d)``, hex."""
        return hmac.new(self.key, canonical(d), hashlib.sha256).hexdigest()

    def verifies(self, d: Mapping[str, Any]) -> bool:
        """Whether ``d["mac"]`` is the MAC of ``d`` (constant-time comparison)."""
        got = d.get("mac")
        return isinstance(got, str) and hmac.compare_digest(got, self.mac(d))
