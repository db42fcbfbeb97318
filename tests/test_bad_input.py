"""Every upload in the malformed corpus gets a 4xx problem+json and leaves nothing stored."""

from __future__ import annotations

import sqlite3

import pytest

from bad_inputs import corpus
from service_harness import Service, upload

CASES = list(corpus())


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("bad"))
    svc.migrate()
    svc.start_api()
    yield svc
    svc.stop()


def test_corpus_is_large_enough():
    assert len(CASES) >= 50


@pytest.mark.parametrize("label,files,manifest", CASES, ids=[c[0] for c in CASES])
def test_malformed_upload_is_refused_clearly(api, label, files, manifest):
    with api.client() as c:
        r = upload(c, files, manifest)
    assert 400 <= r.status_code < 500, f"{label}: {r.status_code} {r.text[:300]}"
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == r.status_code and body["detail"]


def test_nothing_was_stored(api):
    with sqlite3.connect(api.data_dir / "fourdeform.db") as db:
        assert db.execute("SELECT COUNT(*) FROM sequences").fetchone()[0] == 0
        assert db.execute("SELECT COUNT(*) FROM blobs").fetchone()[0] == 0
