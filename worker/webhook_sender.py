"""The webhook sender: posts due events from the outbox, retries with backoff, records each try.

It runs as a thread of the reaper process (never of the Celery parent, whose forks must not
inherit a thread's locks) and only ever waits on the network, so training never waits on a
receiver. Each round claims due deliveries (``JobStore.claim_deliveries``: one sender per
attempt even with many workers) and posts them from a small thread pool, so one receiver that
hangs until the timeout does not hold back the others; one sequence's events of a round go
out in the order they happened (a retried one may arrive after a later one: receivers order
by the payload's ``timestamp``). A failed attempt (connection refused, a
timeout, any answer but 2xx) is retried after ``webhook_backoff_s`` × 2^(attempt − 1) (capped,
±20% jitter) until ``webhook_retry_for_s`` after the event; then the delivery is marked failed.
The destination is checked again before every attempt (a host may start resolving elsewhere),
and the attempt connects to the address just checked (``pinned_http``), unless the operator
routes webhooks through a proxy (``HTTP(S)_PROXY``), which then resolves the name itself.
"""

from __future__ import annotations

import logging
import random
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timedelta

from app.db import WebhookDeliveryRow, utcnow
from app.jobs import JobStore
from app.settings import Settings
from app.webhooks import UnsafeDestination, check_destination, signed_headers

from . import pinned_http

log = logging.getLogger("fourdeform.webhooks")


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args, **kwargs):  # a redirect could point anywhere: not followed
        return None


_OPENER = urllib.request.build_opener(_NoRedirect)


@dataclass(frozen=True)
class Outcome:
    """One attempt's result: the receiver's HTTP status if it answered, and what went wrong."""

    status: int | None
    error: str | None
    retry: bool = True       # False: refused before sending, trying again cannot help

    @property
    def delivered(self) -> bool:
        return self.status is not None and 200 <= self.status < 300


def post(delivery: WebhookDeliveryRow, settings: Settings) -> Outcome:
    """One attempt at one delivery."""
    try:
        addresses = check_destination(delivery.url, settings.allowed_webhook_hosts)
    except UnsafeDestination as exc:
        return Outcome(None, f"refused: {exc}", retry=False)
    if not settings.webhook_secret:
        return Outcome(None, "refused: the server has no FOURDEFORM_WEBHOOK_SECRET to sign "
                             "with", retry=False)
    headers = signed_headers(settings.webhook_secret, delivery.id, int(time.time()),
                             delivery.payload)
    headers["user-agent"] = "fourdeform-webhooks/1"
    req = urllib.request.Request(delivery.url, data=delivery.payload.encode(), method="POST",
                                 headers=headers)
    proxied = urllib.request.getproxies().get(req.type) and \
        not urllib.request.proxy_bypass(req.host)
    opener = pinned_http.opener(addresses, _NoRedirect) if addresses and not proxied \
        else _OPENER
    try:
        with opener.open(req, timeout=settings.webhook_timeout_s) as resp:
            return Outcome(resp.status, None)
    except urllib.error.HTTPError as exc:
        return Outcome(exc.code, f"HTTP {exc.code}")
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", exc)
        return Outcome(None, f"{type(reason).__name__}: {reason}"[:500])


def retry_time(delivery: WebhookDeliveryRow, settings: Settings,
               rng: random.Random) -> datetime | None:
    """When to try again, or None once the event is older than ``webhook_retry_for_s``."""
    delay = min(settings.webhook_max_backoff_s,
                settings.webhook_backoff_s * 2 ** max(0, delivery.attempts - 1))
    at = utcnow() + timedelta(seconds=delay * rng.uniform(0.8, 1.2))
    if at > delivery.created_at + timedelta(seconds=settings.webhook_retry_for_s):
        return None
    return at


def deliver_due(store: JobStore, settings: Settings, pool: ThreadPoolExecutor,
                rng: random.Random, limit: int = 32) -> int:
    """One round: claim what is due, post it, record the outcome. Returns how many were tried."""
    batch = store.claim_deliveries(limit, hold_s=settings.webhook_timeout_s + 30)

    def attempt(d: WebhookDeliveryRow) -> None:
        out = post(d, settings)
        retry_at = retry_time(d, settings, rng) if out.retry and not out.delivered else None
        store.record_attempt(d.id, d.attempts, out.status, out.error, out.delivered, retry_at)
        if not out.delivered:
            log.info("webhook %s (%s) attempt %d: %s%s", d.id, d.event, d.attempts, out.error,
                     "" if retry_at else "; giving up")

    # One sequence's events go out one after another, oldest first; sequences in parallel.
    by_sequence: dict[str, list[WebhookDeliveryRow]] = {}
    for d in sorted(batch, key=lambda d: (d.created_at, d.id)):
        by_sequence.setdefault(d.sequence_id, []).append(d)
    for _ in pool.map(lambda ds: [attempt(d) for d in ds], by_sequence.values()):
        pass
    return len(batch)


class WebhookSender:
    """The sender's thread: a round every ``webhook_poll_s`` until stopped."""

    def __init__(self, store: JobStore, settings: Settings, workers: int = 4) -> None:
        self.store, self.settings = store, settings
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix="fourdeform-webhook")
        self._rng = random.Random()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name="fourdeform-webhook-sender")

    def start(self) -> "WebhookSender":
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                tried = deliver_due(self.store, self.settings, self._pool, self._rng)
            except Exception:  # the database away for a moment: try again next round
                log.exception("webhook round failed")
                tried = 0
            if not tried:
                self._stop.wait(self.settings.webhook_poll_s)

    def stop(self, timeout_s: float = 10.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)
        self._pool.shutdown(wait=False, cancel_futures=True)
