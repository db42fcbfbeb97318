"""Every upload in the malformed corpus gets a 422 problem+json that says what is wrong, and
leaves nothing stored."""

from __future__ import annotations

import sqlite3

import pytest

from app.sequences import RegulariserWeights
from bad_inputs import EXPECTED, GOOD, GOOD2, corpus
from core.config import REGULARISERS
from service_harness import Service, upload

CASES = list(corpus())


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("bad"))
    svc.migrate()
    svc.start_api()  # no worker: a sequence that is accepted stays queued, and stored
    yield svc
    svc.stop()


def _stored(api) -> tuple[int, int]:
    with sqlite3.connect(api.data_dir / "fourdeform.db") as db:
        return (db.execute("SELECT COUNT(*) FROM sequences").fetchone()[0],
                db.execute("SELECT COUNT(*) FROM blobs").fetchone()[0])


def test_corpus_is_large_enough_and_every_case_has_its_expected_answer():
    assert len(CASES) >= 50
    assert sorted(EXPECTED) == sorted(label for label, _, _ in CASES)


def test_the_manifest_offers_exactly_the_regularisers_core_accepts():
    assert set(RegulariserWeights.model_fields) == set(REGULARISERS)


@pytest.mark.parametrize("label,files,manifest", CASES, ids=[c[0] for c in CASES])
def test_malformed_upload_is_refused_clearly_and_stores_nothing(api, label, files, manifest):
    before = _stored(api)
    with api.client() as c:
        r = upload(c, files, manifest)
    assert r.status_code == 422, f"{label}: {r.status_code} {r.text[:300]}"
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["status"] == 422 and EXPECTED[label] in body["detail"], body
    assert _stored(api) == before


def test_a_good_upload_is_stored_so_the_count_above_can_see_one(api):
    before = _stored(api)
    with api.client() as c:
        r = upload(c, [("a.ply", GOOD), ("b.ply", GOOD2)], None)
    assert r.status_code == 202, r.text
    after = _stored(api)
    assert after[0] == before[0] + 1 and after[1] >= before[1] + 2
