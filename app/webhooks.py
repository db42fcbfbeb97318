"""Webhooks: what a sequence asks to be told, how events are signed, where they may go.

Events are written by ``JobStore`` in the same transaction as the change they announce (an
outbox: ``emit``), and sent by the sender beside each worker (``worker.webhook_sender``), so a
receiver that is down loses nothing and training never waits on it.

Signing follows the Standard Webhooks convention: headers ``webhook-id`` (the delivery id,
the same on every retry), ``webhook-timestamp`` (Unix seconds of this attempt) and
``webhook-signature: v1,<base64 HMAC-SHA256 of "{id}.{timestamp}.{body}">``, keyed by
``FOURDEFORM_WEBHOOK_SECRET`` (after a ``whsec_`` prefix, base64; otherwise its UTF-8 bytes).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import ipaddress
import json
import socket
from datetime import datetime, timezone
from typing import Literal
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field

from .db import SequenceRow, WebhookDeliveryRow

EVENTS = ("training", "progress", "ready", "failed", "cancelled")
Event = Literal["training", "progress", "ready", "failed", "cancelled"]


class WebhookSpec(BaseModel):
    """``webhook`` in the manifest of ``POST /sequences``."""

    model_config = ConfigDict(extra="forbid")

    url: str = Field(max_length=2000, description="http(s) URL the events are POSTed to")
    events: list[Event] = Field(list(EVENTS), min_length=1,
                                description="which events to send; default all")
    progress_every: int = Field(10, ge=1, le=100,
                                description="a `progress` event each time training passes "
                                            "another this many percent")


class UnsafeDestination(ValueError):
    pass


def check_destination(url: str, allowed_hosts: frozenset[str]) -> list[str]:
    """Refuse a URL the service must not call: not http(s), or (unless its host is allowed by
    name) resolving to any address that is not public, e.g. 127.0.0.1, 10.0.0.0/8 or the
    169.254.169.254 cloud metadata service.

    Returns the vetted addresses, for the caller to connect to (not the name again, which
    may resolve elsewhere by then); none for a host allowed by name."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise UnsafeDestination(f"a webhook URL must be http(s)://host/..., got {url!r}")
    host = parts.hostname.lower()
    if host in allowed_hosts:
        return []
    if allowed_hosts:
        raise UnsafeDestination(f"webhook host {host!r} is not among the allowed hosts "
                                f"(FOURDEFORM_WEBHOOK_HOSTS)")
    try:
        infos = socket.getaddrinfo(host, parts.port or (443 if parts.scheme == "https" else 80),
                                   proto=socket.IPPROTO_TCP)
    except (socket.gaierror, UnicodeError) as exc:
        raise UnsafeDestination(f"webhook host {host!r} does not resolve ({exc})") from None
    addresses = []
    for info in infos:
        addr = ipaddress.ip_address(info[4][0].split("%")[0])
        if not addr.is_global:
            raise UnsafeDestination(
                f"webhook host {host!r} resolves to {addr}, which is not a public address; "
                f"a server operator can allow it by name in FOURDEFORM_WEBHOOK_HOSTS")
        addresses.append(str(addr))
    return addresses


def secret_bytes(secret: str) -> bytes:
    return base64.b64decode(secret[6:]) if secret.startswith("whsec_") else secret.encode()


def signature(secret: str, message_id: str, timestamp: int, body: str) -> str:
    mac = hmac.new(secret_bytes(secret), f"{message_id}.{timestamp}.{body}".encode(),
                   hashlib.sha256).digest()
    return "v1," + base64.b64encode(mac).decode()


def signed_headers(secret: str, message_id: str, timestamp: int, body: str) -> dict[str, str]:
    return {"content-type": "application/json", "webhook-id": message_id,
            "webhook-timestamp": str(timestamp),
            "webhook-signature": signature(secret, message_id, timestamp, body)}


def emit(session, row: SequenceRow, event: str, now: datetime) -> None:
    """Add ``event`` for ``row`` to the outbox if its webhook asked for it (inside the caller's
    transaction). ``progress`` is sent only when another ``progress_every`` percent passed."""
    hook = row.webhook
    if not hook or event not in hook.get("events", EVENTS):
        return
    progress = row.progress or {}
    if event == "progress":
        step = int(float(progress.get("percent", 0.0)) // hook.get("progress_every", 10))
        if step <= hook.get("progress_sent", 0):
            return
        row.webhook = {**hook, "progress_sent": step}  # a new dict: JSON columns track assignment
    body = json.dumps({
        "type": f"sequence.{event}",
        "timestamp": now.replace(tzinfo=timezone.utc).isoformat(),
        "data": {"id": row.id, "status": row.status, "attempt": row.attempts,
                 "percent": progress.get("percent"), "phase": progress.get("phase"),
                 "error": row.error, "matches": row.matches,
                 "links": {"self": f"/sequences/{row.id}"}},
    }, separators=(",", ":"))
    session.add(WebhookDeliveryRow(sequence_id=row.id, event=event, url=hook["url"],
                                   payload=body, status="pending", attempts=0,
                                   next_attempt_at=now, created_at=now))
