"""Webhooks: signing, the destination guard, and the sender against real local receivers."""

from __future__ import annotations

import base64
import hmac
import json
import random
import shutil
import ssl
import subprocess
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor

import pytest

from app.db import Base, SequenceRow, make_engine, session_factory
from app.jobs import JobStore
from app.settings import Settings
from app.webhooks import UnsafeDestination, check_destination, signature
from service_harness import free_port
from webhook_receiver import Receiver
from worker import pinned_http
from worker.webhook_sender import deliver_due

SECRET = "whsec_" + base64.b64encode(b"a test secret of some length").decode()


def test_the_signature_is_the_standard_webhooks_one():
    # The Standard Webhooks reference test vector.
    assert signature("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw", "msg_p5jXN8AQM9LWM0D4loKWxJek",
                     1614265330, '{"test": 2432232314}') == \
        "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE="


@pytest.mark.parametrize("url", [
    "http://169.254.169.254/latest/meta-data/",  # the cloud metadata service
    "http://[fe80::1]/hook", "http://10.1.2.3/hook", "http://192.168.0.7/hook",
    "http://127.0.0.1:8000/hook", "http://localhost/hook", "ftp://example.com/x", "hook"])
def test_private_link_local_and_odd_destinations_are_refused_by_default(url):
    with pytest.raises(UnsafeDestination):
        check_destination(url, frozenset())


def test_a_public_address_passes_and_an_allow_list_is_exact():
    # The vetted addresses come back: the sender connects to them, not to the name again.
    assert check_destination("https://93.184.216.34/hook", frozenset()) == ["93.184.216.34"]
    assert check_destination("http://127.0.0.1:9/hook", frozenset({"127.0.0.1"})) == []
    with pytest.raises(UnsafeDestination, match="not among the allowed"):
        check_destination("https://93.184.216.34/hook", frozenset({"127.0.0.1"}))


def test_the_connection_goes_to_the_vetted_address_and_keeps_the_name():
    # rebind.invalid resolves nowhere: the request can only reach the receiver through the
    # address it was pinned to, and the receiver still sees the name (DNS rebinding closed).
    with Receiver() as rx:
        url = rx.url.replace("127.0.0.1", "rebind.invalid")
        req = urllib.request.Request(url, data=b"{}", method="POST")
        # The first vetted address refuses (the receiver listens on 127.0.0.1 only): the next
        # one is tried, as for a host with an IPv6 and an IPv4 address.
        with pinned_http.opener(["127.0.0.2", "127.0.0.1"]).open(req, timeout=5) as resp:
            assert resp.status == 200
        assert rx.received[0][0]["host"] == f"rebind.invalid:{rx.port}"


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_tls_to_a_pinned_address_checks_the_certificate_against_the_name(tmp_path):
    # A certificate for rebind.invalid only: the handshake succeeds only if SNI and the
    # hostname check use the name, though the socket goes to 127.0.0.1.
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-subj", "/CN=rebind.invalid", "-addext", "subjectAltName=DNS:rebind.invalid",
                    "-keyout", str(key), "-out", str(cert)], check=True, capture_output=True)
    server_ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    server_ctx.load_cert_chain(cert, key)
    client_ctx = ssl.create_default_context(cafile=str(cert))
    with Receiver(tls=server_ctx) as rx:
        url = f"https://rebind.invalid:{rx.port}/hook"
        req = urllib.request.Request(url, data=b"{}", method="POST")
        with pinned_http.opener(["127.0.0.1"], context=client_ctx).open(req, timeout=5) as resp:
            assert resp.status == 200
        # Asked for by address, the same certificate is refused: the check is a real one.
        with pytest.raises(urllib.error.URLError, match="certificate"):
            pinned_http.opener(["127.0.0.1"], context=client_ctx).open(
                urllib.request.Request(f"https://127.0.0.1:{rx.port}/hook", data=b"{}"),
                timeout=5)


@pytest.fixture
def store(tmp_path) -> JobStore:
    url = f"sqlite:///{tmp_path / 'hooks.db'}"
    Base.metadata.create_all(make_engine(url))
    return JobStore(session_factory(url))


def _settings(**kw) -> Settings:
    base = dict(webhook_secret=SECRET, webhook_hosts="127.0.0.1", webhook_backoff_s=0.1,
                webhook_max_backoff_s=0.5, webhook_timeout_s=1.0, webhook_retry_for_s=30.0)
    return Settings(**{**base, **kw})


def _sequence(store: JobStore, url: str, events=("training", "progress", "ready", "failed",
                                                 "cancelled"), every: int = 10) -> str:
    with store.sessions.begin() as s:
        row = SequenceRow(times=[0.0, 1.0], options={}, keyframes=[], progress={},
                          webhook={"url": url, "events": list(events), "progress_every": every})
        s.add(row)
    return row.id


def _train_to_ready(store: JobStore, sid: str) -> None:
    assert store.claim(sid, "w1", lease_s=60, max_attempts=3) is not None
    assert store.finish(sid, "w1", "ready", progress={"phase": "done", "percent": 100.0})


def _deliver_until(store, settings, sid, done, timeout_s: float = 15.0) -> list:
    pool, rng = ThreadPoolExecutor(4), random.Random(0)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        deliver_due(store, settings, pool, rng)
        rows = store.deliveries(sid)
        if done(rows):
            return rows
        time.sleep(0.05)
    raise AssertionError(f"not done in {timeout_s} s: {[(d.event, d.status) for d in rows]}")


def _verified(headers: dict, body: str) -> bool:
    expected = signature(SECRET, headers["webhook-id"], int(headers["webhook-timestamp"]), body)
    return hmac.compare_digest(expected, headers["webhook-signature"])


def test_events_reach_a_receiver_signed_in_order(store):
    with Receiver() as rx:
        sid = _sequence(store, rx.url)
        _train_to_ready(store, sid)
        rows = _deliver_until(store, _settings(), sid,
                              lambda r: len(r) == 2 and all(d.status == "delivered" for d in r))
        assert [e["type"] for e in rx.events()] == ["sequence.training", "sequence.ready"]
        assert all(_verified(h, b) for h, b in rx.received)
        assert rx.events()[1]["data"]["id"] == sid
        assert [d.attempts for d in rows] == [1, 1]
        # A tampered body no longer verifies.
        h, b = rx.received[0]
        assert not _verified(h, b.replace("training", "ready"))


def test_a_receiver_that_is_down_and_comes_back_gets_every_event(store):
    port = free_port()
    sid = _sequence(store, f"http://127.0.0.1:{port}/hook")
    _train_to_ready(store, sid)
    settings = _settings()
    pool, rng = ThreadPoolExecutor(2), random.Random(0)
    deliver_due(store, settings, pool, rng)  # nobody listens: refused, to be retried
    first = store.deliveries(sid)
    assert all(d.status == "pending" and d.attempts == 1 and d.last_error for d in first)
    time.sleep(0.3)
    deliver_due(store, settings, pool, rng)
    with Receiver(port=port) as rx:
        rows = _deliver_until(store, settings, sid,
                              lambda r: all(d.status == "delivered" for d in r))
        assert sorted(e["type"] for e in rx.events()) == ["sequence.ready", "sequence.training"]
    assert all(d.attempts >= 2 for d in rows)


def test_a_receiver_answering_500_is_retried_with_the_same_id_until_it_takes_it(store):
    with Receiver(answers=(500, 500, 204)) as rx:
        sid = _sequence(store, rx.url, events=("ready",))
        _train_to_ready(store, sid)
        started = time.monotonic()
        (row,) = _deliver_until(store, _settings(), sid, lambda r: r[0].status == "delivered")
        assert row.attempts == 3 and row.last_status == 204
        assert len({h["webhook-id"] for h, _ in rx.received}) == 1 == len(set(
            b for _, b in rx.received))
        # Backoff: 0.1 s then 0.2 s (±20%) between the tries.
        assert time.monotonic() - started > 0.2


def test_a_hanging_receiver_times_out_gives_up_in_bounded_time_and_holds_up_no_one(store):
    settings = _settings(webhook_timeout_s=0.3, webhook_retry_for_s=1.5)
    with Receiver(hang_s=3.0) as slow, Receiver() as fine:
        stuck = _sequence(store, slow.url, events=("ready",))
        other = _sequence(store, fine.url, events=("ready",))
        _train_to_ready(store, stuck)
        _train_to_ready(store, other)
        started = time.monotonic()
        _deliver_until(store, settings, other, lambda r: r[0].status == "delivered")
        assert time.monotonic() - started < 1.5
        (row,) = _deliver_until(store, settings, stuck, lambda r: r[0].status == "failed")
        assert "timed out" in row.last_error and 2 <= row.attempts <= 6
        assert time.monotonic() - started < 6


def test_progress_events_come_every_n_percent_and_a_failure_is_told(store):
    with Receiver() as rx:
        sid = _sequence(store, rx.url, events=("progress", "failed"), every=25)
        assert store.claim(sid, "w1", lease_s=60, max_attempts=3)
        for pct in (5, 20, 26, 40, 51, 52, 80):
            assert not store.heartbeat(sid, "w1", 60, {"phase": "training", "percent": pct})
        assert store.finish(sid, "w1", "failed", error="boom")
        _deliver_until(store, _settings(), sid,
                       lambda r: all(d.status == "delivered" for d in r))
        events = rx.events()
        assert [(e["type"], e["data"]["percent"]) for e in events[:-1]] == [
            ("sequence.progress", 26), ("sequence.progress", 51), ("sequence.progress", 80)]
        assert events[-1]["type"] == "sequence.failed" and events[-1]["data"]["error"] == "boom"


def test_a_destination_that_became_unsafe_is_not_called_and_not_retried(store):
    sid = _sequence(store, "http://127.0.0.1:9/hook", events=("ready",))
    _train_to_ready(store, sid)
    (row,) = _deliver_until(store, _settings(webhook_hosts=""), sid,
                            lambda r: r[0].status == "failed")
    assert row.attempts == 1 and "not a public address" in row.last_error


def test_deleting_a_sequence_deletes_its_deliveries(store):
    sid = _sequence(store, "http://127.0.0.1:9/hook")
    _train_to_ready(store, sid)
    assert len(store.deliveries(sid)) == 2
    assert store.delete(sid)
    assert store.deliveries(sid) == []


def test_payload_is_compact_json_with_the_sequence_state(store):
    sid = _sequence(store, "http://127.0.0.1:9/hook", events=("ready",))
    _train_to_ready(store, sid)
    (row,) = store.deliveries(sid)
    body = json.loads(row.payload)
    assert body["type"] == "sequence.ready" and body["data"]["status"] == "ready"
    assert body["data"]["links"]["self"] == f"/sequences/{sid}"
    assert row.payload == json.dumps(body, separators=(",", ":"))
