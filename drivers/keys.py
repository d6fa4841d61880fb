"""CURVE key pairs for the rig server: generation, loading, and the client allow-list.

Key files use ZeroMQ's certificate format (the one ``zmq.auth.create_certificates``
writes and ``zmq.auth.load_certificate`` reads): ``NAME.key`` holds the public key
only and may be handed out; ``NAME.key_secret`` holds both keys and stays private
(mode 0600). Keys are Z85 text, 40 characters for 32 bytes.

The server authenticates clients with ZAP against an :class:`AllowList` of client
public keys, given as key files or directories of ``*.key`` files.
"""

from __future__ import annotations

import datetime
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

import zmq
import zmq.auth
from zmq.utils import z85

from shakerlab.drivers.protocol import ServerConfigError

PUBLIC_SUFFIX = ".key"
SECRET_SUFFIX = ".key_secret"


def _check_z85(key: bytes, what: str) -> bytes:
    try:
        raw = z85.decode(key)
    except Exception:  # noqa: BLE001 - z85 raises several types on garbage
        raw = b""
    if len(key) != 40 or len(raw) != 32:
        raise ServerConfigError(f"{what}: not a Z85-encoded 32-byte CURVE key")
    return key


def generate_keypair(directory: str | Path, name: str, *, force: bool = False) -> tuple[Path, Path]:
    """Create ``directory/name.key`` (public) and ``directory/name.key_secret`` (both, mode 0600).

    Files are written to a temporary file and renamed into place, so a crash leaves
    no half-written key. Existing files are kept unless ``force``.

    Returns:
        ``(public_path, secret_path)``.
    """
    if not name or any(c in name for c in "/\\") or name.startswith("."):
        raise ServerConfigError(f"key name {name!r}: must be a plain file name")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    public_path = d / f"{name}{PUBLIC_SUFFIX}"
    secret_path = d / f"{name}{SECRET_SUFFIX}"
    if not force:
        for p in (public_path, secret_path):
            if p.exists():
                raise ServerConfigError(f"{p}: already exists (use --force to overwrite)")
    public, secret = zmq.curve_keypair()
    stamp = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    head = f"#   ZeroMQ CURVE {{}} Certificate, generated {stamp} by shakerlab keys generate\n\n"
    body = f'curve\n    public-key = "{public.decode()}"\n'
    _write_atomic(secret_path, head.format("**Secret**") + "metadata\n" + body
                  + f'    secret-key = "{secret.decode()}"\n', mode=0o600)
    _write_atomic(public_path, head.format("Public") + "metadata\n" + body, mode=0o644)
    return public_path, secret_path


def load_public_key(source: str | Path) -> bytes:
    """A Z85 public key from a key file (public or secret) or given literally (40 characters)."""
    text = os.fspath(source)
    if len(text) == 40 and not os.path.exists(text):
        return _check_z85(text.encode("ascii", "replace"), "public key")
    try:
        public, _ = zmq.auth.load_certificate(text)
    except (OSError, ValueError) as exc:
        raise ServerConfigError(f"{text}: cannot read a CURVE public key ({exc})") from None
    return _check_z85(public, text)


def load_secret_key(path: str | Path) -> tuple[bytes, bytes]:
    """``(public, secret)`` Z85 keys from a ``*.key_secret`` file."""
    try:
        public, secret = zmq.auth.load_certificate(os.fspath(path))
    except (OSError, ValueError) as exc:
        raise ServerConfigError(f"{path}: cannot read a CURVE key pair ({exc})") from None
    if secret is None:
        raise ServerConfigError(f"{path}: holds no secret key (give the .key_secret file)")
    return _check_z85(public, str(path)), _check_z85(secret, str(path))


class AllowList:
    """The set of client public keys the server accepts (a ZAP credentials provider).

    Args:
        sources: key files, directories (every ``*.key`` in them), or literal Z85 keys.

    Raises:
        ServerConfigError: a source cannot be read, or the list ends up empty.
    """

    def __init__(self, sources: Iterable[str | Path]) -> None:
        keys: set[bytes] = set()
        for src in sources:
            p = Path(src)
            if p.is_dir():
                found = sorted(p.glob(f"*{PUBLIC_SUFFIX}"))
                if not found:
                    raise ServerConfigError(f"{p}: no *{PUBLIC_SUFFIX} public key files in this directory")
                keys.update(load_public_key(f) for f in found)
            else:
                keys.add(load_public_key(src))
        if not keys:
            raise ServerConfigError("the CURVE allow-list is empty: give --allow with client public keys")
        self.keys: frozenset[bytes] = frozenset(keys)

    def __len__(self) -> int:
        return len(self.keys)

    def __contains__(self, key: object) -> bool:
        return key in self.keys

    def callback(self, domain: str, key: bytes) -> bool:
        """ZAP hook (``zmq.auth`` calls it with the Z85 client key): True when allowed."""
        return key in self.keys


def _write_atomic(path: Path, text: str, *, mode: int) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
