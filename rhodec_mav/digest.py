"""SHA-256 objects for :func:`rhodec_mav.model.model_hash`, chosen by the input's size.

``import hashlib`` loads OpenSSL (``_hashlib``: 3–5 ms in ``python -X importtime -c 'import
hashlib'`` here), which a small model does not need: up to :data:`SMALL_BYTES` the
interpreter's own SHA-256 module is used (``_sha2`` from Python 3.12, ``_sha256`` before),
beyond it hashlib's (OpenSSL, several times faster per byte). Both compute the same digest.
"""

from __future__ import annotations

from typing import Any

#: Largest input (bytes) hashed with the built-in implementation.
SMALL_BYTES = 1 << 18


def sha256(expected_bytes: int) -> Any:
    """A new SHA-256 hash object (``update``, ``hexdigest``) for about ``expected_bytes``.

    Parameters
    ----------
    expected_bytes
        How many bytes will be hashed (an estimate: it only picks the implementation).
    """
    if expected_bytes <= SMALL_BYTES:
        try:
            from _sha2 import sha256 as builtin  # Python ≥ 3.12
        except ImportError:
            try:
                from _sha256 import sha256 as builtin  # Python 3.11
            except ImportError:  # pragma: no cover - a build without them
                builtin = None
        if builtin is not None:
            return builtin()
    import hashlib

    return hashlib.sha256()
