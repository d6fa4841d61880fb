"""The rig server's control lease (one client at a time, renewed by heartbeat, watchdog on
expiry) and drive uploads (announced, sent in chunks, checked as they arrive): network-thread
operations."""

from __future__ import annotations

import logging
import secrets
import time
from typing import Any

import numpy as np

from shakerlab.drivers.protocol import MAX_CHUNK_SAMPLES, LeaseError, ProtocolError, Request
from shakerlab.drivers.server_state import _Lease, _ServerBase, _Upload


class _Leases(_ServerBase):
    """Lease and upload handling of :class:`~shakerlab.drivers.server.RigServer`."""

    def _check_lease(self, token: str | None) -> _Lease:
        lease = self._lease
        if lease is not None and token == lease.token:
            return lease
        if token is not None and token in self._lapsed:
            raise LeaseError(f"your control lease {self._lapsed[token]}; acquire it again")
        if lease is None:
            raise LeaseError("no client holds the control lease; acquire it first")
        if token is None:
            raise LeaseError(
                f"this client does not hold the control lease: {lease.client!r} does (expires in "
                f"{max(0.0, lease.expires - time.monotonic()):.2f} s unless renewed); read-only")
        raise LeaseError(
            f"the control lease is held by {lease.client!r} (expires in "
            f"{max(0.0, lease.expires - time.monotonic()):.2f} s unless renewed); this client is read-only")

    def _lapse(self, lease: _Lease, why: str) -> None:
        self._lapsed[lease.token] = why
        while len(self._lapsed) > 64:
            self._lapsed.popitem(last=False)

    def _watchdog(self, now: float) -> None:
        lease = self._lease
        if lease is not None and now > lease.expires:
            self._lease = None
            self._lapse(lease, "expired (no heartbeat)")
            self._event(f"lease of {lease.client!r} expired after {lease.ttl:g} s without a heartbeat: "
                        f"rig {self._snapshot['state']}, aborting and disarming")
            self._post_urgent(("expire", None, None))

    def _op_acquire(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        now = time.monotonic()
        lease = self._lease
        name = req.args.get("client") or "anonymous"
        if user:
            name = f"{name} [{user[:8]}]"
        if lease is not None and req.lease != lease.token:
            raise LeaseError(
                f"cannot acquire the control lease: it is held by {lease.client!r} (expires in "
                f"{max(0.0, lease.expires - now):.2f} s unless renewed)")
        if lease is None:
            lease = _Lease(secrets.token_hex(16), name, req.args["ttl"], now + req.args["ttl"])
            self._lease = lease
            self._event(f"lease acquired by {name!r} (ttl {lease.ttl:g} s)", logging.INFO)
        else:
            lease.ttl = req.args["ttl"]
            lease.expires = now + lease.ttl
        return {"lease": lease.token, "ttl": lease.ttl}, []

    def _op_renew(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        lease = self._check_lease(req.lease)
        lease.expires = time.monotonic() + lease.ttl
        return {"ttl": lease.ttl}, []

    def _op_release(self, req: Request, envelope: list[bytes], user: str) -> None:
        lease = self._check_lease(req.lease)
        self._lease = None
        self._lapse(lease, "was released")
        self._event(f"lease released by {lease.client!r}", logging.INFO)
        self._post_urgent(("release", envelope, req.id))
        return None

    def _op_upload(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        a = req.args
        names = list(self.rig.drive_names)
        if sorted(a["channels"]) != sorted(names):
            raise ProtocolError(f"upload: channels {a['channels']} are not the rig's drive channels {names}")
        if abs(a["sample_rate"] - self.rig.sample_rate) > 1e-9 * self.rig.sample_rate:
            raise ProtocolError(f"upload: sample rate {a['sample_rate']:g} Hz is not the rig's "
                                f"{self.rig.sample_rate:g} Hz")
        if a["n_samples"] > self.max_drive_samples:
            raise ProtocolError(f"upload: {a['n_samples']} samples exceed the server's limit of "
                                f"{self.max_drive_samples} ({self.max_drive_samples / self.rig.sample_rate:g} s)")
        self._upload = None  # free the previous one first
        up = _Upload(secrets.token_hex(16), a["channels"], a["units"], a["sample_rate"],
                     np.empty((a["n_samples"], 6)))
        self._upload = up
        return {"upload": up.token, "n_samples": a["n_samples"], "max_chunk_samples": MAX_CHUNK_SAMPLES}, []

    def _op_chunk(self, req: Request, envelope: list[bytes], user: str) -> tuple[dict[str, Any], list[Any]]:
        up = self._upload
        if up is None or up.token != req.args["upload"]:
            raise ProtocolError("chunk: unknown upload (superseded by a newer upload, or never begun)")
        block = req.arrays[0]
        off = req.args["offset"]
        if off != up.received:
            raise ProtocolError(f"chunk: offset {off} but the upload continues at {up.received}")
        n = up.data.shape[0]
        if off + block.shape[0] > n:
            raise ProtocolError(f"chunk: samples {off}..{off + block.shape[0]} run past the "
                                f"announced {n} samples")
        if not np.all(np.isfinite(block)):
            k = off + int(np.argwhere(~np.isfinite(block))[0][0])
            raise ProtocolError(f"chunk: setpoint sample {k} is NaN or inf")
        up.data[off:off + block.shape[0]] = block
        up.received += block.shape[0]
        return {"received": up.received, "n_samples": n}, []
