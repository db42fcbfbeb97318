"""The service over real HTTP, with a real Celery worker: embedded (SQLite + filesystem
broker) and production-shaped (PostgreSQL + Redis)."""

from __future__ import annotations

import io
import json
import re
import time

import numpy as np
import pytest
import trimesh

from conftest import needs
from service_harness import (POSTGRES_URL, REDIS_URL, Service, draft_manifest, gltf_accessor, npy,
                             postgres_connect, sphere_files, unmatchable_clouds, upload,
                             wait_status)
from webhook_receiver import Receiver
from app.webhooks import signature

TRAIN = draft_manifest(6)
# Training at the API's priority here: at niceness 10 beside another test file's training
# the pool process was once starved past its whole 6-s budget, and no progress was seen on
# the way (CI, 2026-12-24). What niceness buys is measured by bench.load, not here.
HOOKS = {"webhook_secret": "whsec_" + "c2VydmljZSB0ZXN0IHNlY3JldA==",
         "webhook_hosts": "127.0.0.1", "webhook_backoff_s": 0.2, "webhook_poll_s": 0.2,
         "worker_nice": 0}


def _reset_postgres() -> None:
    with postgres_connect(autocommit=True) as conn:
        conn.execute("DROP TABLE IF EXISTS webhook_deliveries, blobs, workers, sequences, "
                     "alembic_version CASCADE")


def _reset_redis() -> None:
    import redis
    redis.Redis.from_url(REDIS_URL).flushdb()


@pytest.fixture(scope="module", params=["embedded", "postgres+redis"])
def service(request, tmp_path_factory):
    if request.param == "embedded":
        svc = Service(tmp_path_factory.mktemp("embedded"), max_point_steps=200_000, **HOOKS)
    else:
        needs("postgres", "redis")
        _reset_postgres()
        _reset_redis()
        svc = Service(tmp_path_factory.mktemp("prod"), POSTGRES_URL, REDIS_URL,
                      max_point_steps=200_000, **HOOKS)
    svc.start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def trained(service):
    with service.client() as c:
        r = upload(c, sphere_files(), TRAIN)
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        assert r.headers["location"] == f"/sequences/{sid}"
        seen: list = []
        body = wait_status(c, sid, {"ready", "failed"}, seen=seen)
    assert body["status"] == "ready", body
    return sid, seen


def test_training_reports_progress_and_finishes(service, trained):
    sid, seen = trained
    percents = [b["progress"].get("percent", 0) for b in seen]
    assert percents == sorted(percents)
    # Polled every 0.5 s through a 6-s budget: progress must have been seen on the way.
    midway = [b for b in seen if b["status"] == "training"
              and 0 < b["progress"].get("percent", 0) < 100]
    assert midway, [(b["status"], b["progress"].get("percent")) for b in seen]
    with service.client() as c:
        body = c.get(f"/sequences/{sid}").json()
        assert body["attempts"] == 1 and body["progress"]["percent"] == 100.0
        assert body["progress"]["curve"], "a loss curve is recorded"
        first = body["keyframes"][0]
        assert {k: first[k] for k in ("name", "kind", "vertices", "faces")} == \
            {"name": "k0.ply", "kind": "mesh", "vertices": 162, "faces": 320}
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
        np.testing.assert_allclose(first["bounds"], sphere.bounds, atol=1e-6)
        np.testing.assert_allclose(body["keyframes"][1]["bounds"],
                                   sphere.bounds + [[0.3, 0, 0]], atol=1e-6)


def test_a_webhook_hears_the_job_signed_and_the_sequence_lists_its_deliveries(service):
    manifest = json.loads(TRAIN)
    with Receiver(answers=(503, 200)) as rx, service.client() as c:
        manifest["webhook"] = {"url": rx.url, "events": ["training", "ready"]}
        r = upload(c, sphere_files(), json.dumps(manifest))
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        assert r.json()["webhook"]["url"] == rx.url
        assert wait_status(c, sid, {"ready", "failed"})["status"] == "ready"
        deadline = time.time() + 30
        while time.time() < deadline:
            rows = c.get(f"/sequences/{sid}/webhooks").json()
            if len(rows) == 2 and all(d["status"] == "delivered" for d in rows):
                break
            time.sleep(0.2)
        assert [d["event"] for d in rows] == ["training", "ready"], rows
        assert rows[0]["attempts"] == 2 and rows[0]["status"] == "delivered", rows
        types = [e["type"] for e in rx.events()]
        assert types == ["sequence.training", "sequence.training", "sequence.ready"], types
        for headers, body in rx.received:
            assert headers["webhook-signature"] == signature(
                HOOKS["webhook_secret"], headers["webhook-id"],
                int(headers["webhook-timestamp"]), body)


@pytest.mark.parametrize("hook, text", [
    ({"url": "http://169.254.169.254/latest/meta-data/"}, "not among the allowed hosts"),
    ({"url": "file:///etc/passwd"}, "must be http"),
    ({"url": "http://127.0.0.1:9/x", "events": []}, "events"),
    ({"url": "http://127.0.0.1:9/x", "progress_every": 0}, "progress_every"),
])
def test_bad_webhooks_are_refused_up_front(service, hook, text):
    manifest = json.loads(TRAIN)
    manifest["webhook"] = hook
    with service.client() as c:
        r = upload(c, sphere_files(), json.dumps(manifest))
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert text in r.text


def test_polling_with_etag_gets_304(service, trained):
    sid, _ = trained
    with service.client() as c:
        r = c.get(f"/sequences/{sid}")
        etag = r.headers["etag"]
        again = c.get(f"/sequences/{sid}", headers={"If-None-Match": etag})
        assert again.status_code == 304 and again.content == b""


def test_frames_inside_and_beyond_the_keyframes(service, trained):
    sid, _ = trained
    with service.client() as c:
        r = c.get(f"/sequences/{sid}/frame", params={"t": 0.5, "kind": "points",
                                                      "format": "npy"})
        assert r.status_code == 200 and r.headers["x-extrapolated"] == "false"
        pts = npy(r.content)
        assert pts.shape == (162, 3)
        assert pts.mean(0)[0] == pytest.approx(0.15, abs=0.06)
        r = c.get(f"/sequences/{sid}/frame", params={"t": 1.3, "kind": "points",
                                                      "format": "npy"})
        assert r.headers["x-extrapolated"] == "true"
        # The sphere moves +0.3 in x over [0, 1]: carried on, it is near 0.39 at t = 1.3.
        beyond = npy(r.content).mean(0)
        assert beyond[0] == pytest.approx(0.39, abs=0.06)
        assert np.abs(beyond[1:]).max() < 0.06
        mesh = c.get(f"/sequences/{sid}/frame", params={"t": 0.25, "kind": "mesh",
                                                        "resolution": 32})
        assert mesh.status_code == 200 and mesh.headers["content-type"] == "model/gltf-binary"
        assert mesh.headers["x-cache"] == "miss"
        loaded = trimesh.load(trimesh.util.wrap_as_stream(mesh.content), file_type="glb")
        assert sum(len(g.faces) for g in loaded.geometry.values()) > 50
        cached = c.get(f"/sequences/{sid}/frame", params={"t": 0.25, "kind": "mesh",
                                                          "resolution": 32})
        assert cached.headers["x-cache"] == "hit" and cached.content == mesh.content
        assert c.get(f"/sequences/{sid}/frame", params={"t": 0.25, "kind": "mesh",
                                                        "resolution": 32},
                     headers={"If-None-Match": cached.headers["etag"]}).status_code == 304
        # Which pieces a mesh keeps is part of what is cached; the old flag names one choice.
        largest = [c.get(f"/sequences/{sid}/frame", params={
            "t": 0.25, "kind": "mesh", "resolution": 32, **q}) for q in (
            {"components": "largest"}, {"largest_only": "true"})]
        assert [r.status_code for r in largest] == [200, 200]
        assert largest[0].headers["etag"] == largest[1].headers["etag"] != mesh.headers["etag"]
        bad = c.get(f"/sequences/{sid}/frame", params={"t": 0.25, "kind": "mesh",
                                                       "components": "some"})
        assert bad.status_code == 422 and "supported" in bad.text
        adv = c.get(f"/sequences/{sid}/frame", params={"t": 0.7, "kind": "advected",
                                                        "format": "json"}).json()
        assert len(adv["faces"]) == 320 and adv["t"] == 0.7
        # Mesh keyframes trained with matches: a frame that names no kind is advected.
        body = c.get(f"/sequences/{sid}").json()
        assert body["default_kind"] == "advected" and body["up_axis"] == "y"
        plain = c.get(f"/sequences/{sid}/frame", params={"t": 0.7, "format": "json"})
        assert plain.headers["x-kind"] == "advected" and plain.json() == adv


def test_an_animation_replays_the_frames_in_one_gltf(service, trained):
    pygltflib = pytest.importorskip("pygltflib", reason="pygltflib is a dev extra")
    sid, _ = trained
    with service.client() as c:
        r = c.get(f"/sequences/{sid}/animation", params={"fps": 4})
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "model/gltf-binary"
        assert r.headers["x-kind"] == "advected" and r.headers["x-frames"] == "5"
        assert "attachment" in r.headers["content-disposition"]
        gltf = pygltflib.GLTF2.load_from_bytes(r.content)
        (prim,) = gltf.meshes[0].primitives
        at_half = (gltf_accessor(gltf, prim.attributes.POSITION)
                   + gltf_accessor(gltf, prim.targets[1]["POSITION"]))
        frame = c.get(f"/sequences/{sid}/frame", params={
            "t": 0.5, "kind": "advected", "source_keyframe": 0, "format": "json"}).json()
        np.testing.assert_allclose(at_half, frame["vertices"], atol=1e-4)
        meshes = c.get(f"/sequences/{sid}/animation", params={
            "fps": 2, "kind": "mesh", "resolution": 24})
        assert meshes.status_code == 200 and meshes.headers["x-frames"] == "3"
        assert len(pygltflib.GLTF2.load_from_bytes(meshes.content).nodes) == 3
        for params, text in (({"fps": 240}, "exceed the limit of 240"),
                             ({"t0": 0.8, "t1": 0.2}, "t0 < t1"),
                             ({"t1": 99}, "outside the allowed window"),
                             ({"kind": "mesh", "fps": 60}, "exceed the limit of 48")):
            bad = c.get(f"/sequences/{sid}/animation", params=params)
            assert bad.status_code == 422, (params, bad.text)
            assert bad.headers["content-type"] == "application/problem+json"
            assert text in bad.json()["detail"], bad.json()


def test_the_up_axis_is_the_keyframes_height_unless_the_manifest_says(service):
    tall = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    tall.vertices[:, 2] *= 3.0                        # a Z-up capture: longest along z
    files = [(f"k{i}.ply", trimesh.Trimesh(tall.vertices + [0.1 * i, 0, 0], tall.faces)
              .export(file_type="ply")) for i in (0, 1)]
    with service.client() as c:
        for options, up in (({}, "z"), ({"up_axis": "x"}, "x")):
            manifest = json.dumps({"correspondences": "same_order",
                                   "options": {"preset": "draft", "steps": 10, **options}})
            r = upload(c, files, manifest)
            assert r.status_code == 202, r.text
            assert r.json()["up_axis"] == up
            wait_status(c, r.json()["id"], {"ready", "failed"})
            assert c.delete(f"/sequences/{r.json()['id']}").status_code == 204
        bad = upload(c, files, json.dumps({"options": {"up_axis": "w"}}))
        assert bad.status_code == 422 and "up_axis" in bad.text


@pytest.mark.parametrize("params,status,text", [
    ({"t": 99}, 422, "outside the allowed window"),
    ({"t": "nan"}, 422, "finite"),
    ({"t": 0.5, "kind": "voxels"}, 422, "kind"),
    ({"t": 0.5, "resolution": 100000}, 422, "resolution"),
    ({}, 422, "t"),
])
def test_bad_frame_requests_are_problems(service, trained, params, status, text):
    sid, _ = trained
    with service.client() as c:
        r = c.get(f"/sequences/{sid}/frame", params=params)
        assert r.status_code == status
        assert r.headers["content-type"] == "application/problem+json"
        assert text in r.json()["detail"]


def test_a_deform_that_would_cost_too_much_integration_is_refused_up_front(service, trained):
    sid, _ = trained
    cloud = io.BytesIO()
    np.save(cloud, np.random.default_rng(0).uniform(-0.3, 0.3, (5000, 3)))
    with service.client() as c:
        many = c.post(f"/sequences/{sid}/deform", files={"file": ("s.npy", cloud.getvalue())},
                      data={"t": json.dumps([0.5 + 0.01 * i for i in range(40)]),
                            "format": "npy"})
        one = c.post(f"/sequences/{sid}/deform", files={"file": ("s.npy", cloud.getvalue())},
                     data={"t": "0.5", "format": "npy"})
    assert many.status_code == 422 and many.headers["content-type"] == "application/problem+json"
    assert "5,000 points over" in many.json()["detail"] and "200,000" in many.json()["detail"]
    assert one.status_code == 200 and npy(one.content).shape == (5000, 3)


def test_a_pair_without_correspondences_gets_estimated_ones(service):
    # The user path with nothing but two meshes: the worker estimates, reports and trains.
    with service.client() as c:
        r = upload(c, sphere_files(0.05), json.dumps({"options": {"preset": "draft",
                                                                  "budget_s": 3}}))
        assert r.status_code == 202, r.text
        body = wait_status(c, r.json()["id"], {"ready", "failed"})
        assert body["status"] == "ready", body
        (record,) = body["matches"]
        assert record["origin"] == "estimated" and record["count"] > 50
        assert record["method"] == "rigid"  # 162 vertices: too few for a spectral basis
        # One icosphere moved: the same triangles, so the worker says "same_order" is there.
        assert '"same_order"' in record["note"]
        assert 0.0 < record["mean_confidence"] <= 1.0
        assert all(loss > 0 for _, loss in body["progress"]["curve"])  # no matching-phase zeros
        points = c.get(f"/sequences/{body['id']}/frame", params={"t": 0.5, "kind": "points",
                                                                 "format": "npy"})
        assert points.status_code == 200 and npy(points.content).shape == (162, 3)


def _npy_files(clouds) -> list[tuple[str, bytes]]:
    files = []
    for i, pts in enumerate(clouds):
        buf = io.BytesIO()
        np.save(buf, pts)
        files.append((f"k{i}.npy", buf.getvalue()))
    return files


def _unmatchable_clouds() -> list[tuple[str, bytes]]:
    return _npy_files(unmatchable_clouds())


def test_untrustworthy_estimated_matches_train_without_them_by_default(service):
    with service.client() as c:
        r = upload(c, _unmatchable_clouds(), json.dumps({"options": {"preset": "draft",
                                                                     "budget_s": 2}}))
        body = wait_status(c, r.json()["id"], {"ready", "failed"})
        assert body["status"] == "ready", body
        (record,) = body["matches"]
        assert record["origin"] == "none" and record["count"] == 0
        assert re.search(r"only \d+ of 642 matches passed the consistency checks",
                         record["reason"])
        assert "trained without matches" in record["reason"]
        mesh = c.get(f"/sequences/{body['id']}/frame", params={"t": 0.5, "resolution": 32})
        assert mesh.status_code == 200


def _figure_clouds(seed: int = 2024, n: int = 3000) -> list[tuple[str, bytes]]:
    """Two bare clouds of one procedural figure in two poses (no faces, no matches)."""
    from core.correspondence import figures
    rng = np.random.default_rng(seed)
    fig = figures.random_figure(rng)
    return _npy_files([figures.sample_surface(fig, figures.random_pose(rng, spread=0.6), n,
                                              rng).points for _ in (0, 1)])


def test_two_bare_clouds_with_no_options_are_matched_and_serve_points_and_meshes(service):
    with service.client() as c:
        r = upload(c, _figure_clouds(), json.dumps({"options": {"preset": "draft",
                                                                "budget_s": 4}}))
        assert r.status_code == 202, r.text
        body = wait_status(c, r.json()["id"], {"ready", "failed"})
        assert body["status"] == "ready", body
        (record,) = body["matches"]
        assert record["origin"] == "estimated" and record["count"] > 450, record
        sid = body["id"]
        points = c.get(f"/sequences/{sid}/frame", params={"t": 0.5, "kind": "points",
                                                          "format": "npy"})
        assert points.status_code == 200, points.text
        assert npy(points.content).shape == (3000, 3)
        mesh = c.get(f"/sequences/{sid}/frame", params={"t": 0.5, "kind": "mesh",
                                                        "resolution": 32, "format": "json"})
        assert mesh.status_code == 200 and len(mesh.json()["faces"]) > 0
        # By default a matched cloud pair is served as its key surface carried by V.
        assert body["default_kind"] == "advected"
        plain = c.get(f"/sequences/{sid}/frame", params={"t": 0.5, "resolution": 32,
                                                         "format": "json"})
        assert plain.status_code == 200 and plain.headers["x-kind"] == "advected"
        assert len(plain.json()["faces"]) > 0


def test_the_old_refusal_is_there_for_who_asks_for_it(service):
    with service.client() as c:
        r = upload(c, _unmatchable_clouds(), json.dumps(
            {"options": {"preset": "draft", "budget_s": 2, "unreliable_matches": "refuse"}}))
        body = wait_status(c, r.json()["id"], {"ready", "failed"})
    assert body["status"] == "failed"
    assert re.search(r"could not estimate reliable correspondences: only \d+ of 642",
                     body["error"])


def test_a_pair_can_be_trained_without_matches(service):
    # Bare point clouds the estimator refuses can still be interpolated by φ alone.
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.3).vertices
    pts = []
    for i in (0, 1):
        buf = io.BytesIO()
        np.save(buf, sphere + [0.3 * i, 0.0, 0.0])
        pts.append((f"k{i}.npy", buf.getvalue()))
    manifest = json.dumps({"correspondences": ["none"],
                           "options": {"preset": "draft", "budget_s": 4}})
    with service.client() as c:
        r = upload(c, pts, manifest)
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        body = wait_status(c, sid, {"ready", "failed"})
        assert body["status"] == "ready", body
        assert body["matches"] == [{"pair": 0, "origin": "none", "count": 0,
                                    "mean_confidence": None, "reason": None, "method": None,
                                    "note": None}]
        mesh = c.get(f"/sequences/{sid}/frame", params={"t": 0.5, "kind": "mesh",
                                                        "resolution": 32, "format": "json"})
        assert mesh.status_code == 200, mesh.text
        assert len(mesh.json()["faces"]) > 0
        assert body["default_kind"] == "mesh"
        plain = c.get(f"/sequences/{sid}/frame", params={"t": 0.5, "resolution": 32})
        assert plain.status_code == 200 and plain.headers["x-kind"] == "mesh"
        # Carried points would not follow the surface: a 409 that says what to ask for.
        points = c.get(f"/sequences/{sid}/frame", params={"t": 0.5, "kind": "points"})
        moved = c.post(f"/sequences/{sid}/deform", data={"t": "0.5"},
                       files={"file": pts[0]})
        streamed = c.post(f"/sequences/{sid}/deform", data={"t": "[0.2, 0.5]",
                                                             "format": "npy"},
                          files={"file": pts[0]})
        for r in (points, moved, streamed):
            assert r.status_code == 409, r.text
            assert r.headers["content-type"] == "application/problem+json"
            assert "kind=mesh" in r.json()["detail"]


@pytest.mark.parametrize("form,text", [
    ({"t": "1" + "0" * 400}, "finite"),
    ({"t": "1e999"}, "finite"),
    ({"t": "[]"}, "1 to 64 numbers"),
    ({"t": "soon"}, "number"),
    ({"t": "[0.1, 0.2]", "format": "ply"}, "npy or json"),
    ({"t": "0.5", "keyframe": "7"}, "keyframe must be in 0..1"),
])
def test_bad_deform_requests_are_problems(service, trained, form, text):
    sid, _ = trained
    with service.client() as c:
        r = c.post(f"/sequences/{sid}/deform", data=form,
                   files={"file": ("p.ply", sphere_files()[0][1])})
        assert r.status_code == 422, r.text
        assert r.headers["content-type"] == "application/problem+json"
        assert text in r.json()["detail"]


def test_deform_an_untrained_scan(service, trained):
    sid, _ = trained
    scan = trimesh.creation.icosphere(subdivisions=3, radius=0.29)
    with service.client() as c:
        r = c.post(f"/sequences/{sid}/deform",
                   files={"file": ("scan.ply", scan.export(file_type="ply"))},
                   data={"t": "1.0", "keyframe": "0", "format": "json"})
        assert r.status_code == 200, r.text
        body = r.json()
        assert len(body["faces"]) == len(scan.faces)
        assert np.asarray(body["vertices"]).mean(0)[0] == pytest.approx(0.3, abs=0.06)
        many = c.post(f"/sequences/{sid}/deform",
                      files={"file": ("scan.ply", scan.export(file_type="ply"))},
                      data={"t": "[0.0, 0.5, 1.0]", "format": "npy"})
        assert npy(many.content).shape == (3 * len(scan.vertices), 3)
        # Streamed frame by frame, the same numbers as one time at a time.
        doc = c.post(f"/sequences/{sid}/deform",
                     files={"file": ("scan.ply", scan.export(file_type="ply"))},
                     data={"t": "[0.5, 1.0]", "format": "json"}).json()
        assert doc["t"] == [0.5, 1.0] and len(doc["faces"]) == len(scan.faces)
        np.testing.assert_allclose(doc["vertices"][1], body["vertices"], atol=1e-5)
        np.testing.assert_allclose(npy(many.content).reshape(3, -1, 3)[2], body["vertices"],
                                   atol=1e-5)


def test_model_export_list_and_delete(service, trained):
    from core import artifact
    sid, _ = trained
    with service.client() as c:
        model = artifact.loads(c.get(f"/sequences/{sid}/model").content)
        assert model.timeline.end == 1.0
        (record,) = c.get(f"/sequences/{sid}").json()["matches"]
        assert record["origin"] == "given" and record["count"] == len(model.keyframes[0].vertices)
        listed = c.get("/sequences", params={"status": "ready"}).json()
        assert sid in [s["id"] for s in listed["items"]] and listed["total"] >= 1
        # A second sequence, cancelled while queued or training, then deleted.
        r = upload(c, sphere_files(0.2), json.dumps({"correspondences": "same_order",
                                                     "options": {"budget_s": 60}}))
        other = r.json()["id"]
        assert c.post(f"/sequences/{other}/cancel").status_code == 200
        assert wait_status(c, other, {"cancelled"}, timeout=60)["status"] == "cancelled"
        assert c.get(f"/sequences/{other}/frame", params={"t": 0.5}).status_code == 409
        assert c.delete(f"/sequences/{other}").status_code == 204
        assert c.get(f"/sequences/{other}").status_code == 404
        # A ready one whose frame and row the API holds in memory is gone at once, too.
        r = upload(c, sphere_files(0.1), draft_manifest(2))
        done = r.json()["id"]
        assert wait_status(c, done, {"ready", "failed"})["status"] == "ready"
        params = {"t": 0.5, "kind": "points", "format": "npy"}
        assert c.get(f"/sequences/{done}/frame", params=params).headers["x-cache"] == "miss"
        assert c.get(f"/sequences/{done}/frame", params=params).headers["x-cache"] == "hit"
        assert c.delete(f"/sequences/{done}").status_code == 204
        assert c.get(f"/sequences/{done}/frame", params=params).status_code == 404


def test_idempotency_key(service):
    with service.client() as c:
        key = {"Idempotency-Key": "upload-42"}
        manifest = json.dumps({"correspondences": "same_order",
                               "options": {"budget_s": 1, "preset": "draft"}})
        first = upload(c, sphere_files(0.1), manifest, key)
        again = upload(c, sphere_files(0.1), manifest, key)
        assert first.status_code == again.status_code == 202
        assert first.json()["id"] == again.json()["id"]
        other = upload(c, sphere_files(0.25), manifest, key)
        assert other.status_code == 409


def test_concurrent_requests_with_one_idempotency_key_make_one_sequence(service):
    # Both pass the key lookup before either stores: the loser answers as a replay, not a 500.
    from concurrent.futures import ThreadPoolExecutor
    manifest = json.dumps({"correspondences": "same_order",
                           "options": {"budget_s": 1, "preset": "draft"}})
    files = sphere_files(0.15)

    def send(_):
        with service.client() as c:
            return upload(c, files, manifest, {"Idempotency-Key": "race-7"})
    with ThreadPoolExecutor(4) as pool:
        answers = list(pool.map(send, range(4)))
    assert [r.status_code for r in answers] == [202] * 4, [r.text for r in answers]
    assert len({r.json()["id"] for r in answers}) == 1


@pytest.mark.parametrize("files,manifest,text", [
    ([("a.ply", b"")], None, "at least 2 keyframes"),
    ([("a.ply", b""), ("b.ply", b"")], None, "empty"),
    ([("a.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n"),
      ("b.ply", b"x")], None, "cannot parse"),
    ([("a.exe", b"MZ"), ("b.ply", b"x")], None, "unsupported format"),
    ("spheres", "{not json", "not valid JSON"),
    ("spheres", json.dumps({"times": [0, 0]}), "strictly increasing"),
    ("spheres", json.dumps({"times": [0, 1, 2]}), "expected 2 keyframe times"),
    ("spheres", json.dumps({"correspondences": [[[0, 99999]]]}), "target index"),
    ("spheres", json.dumps({"options": {"budget_s": -1}}), "budget_s"),
    ("spheres", json.dumps({"frobnicate": 1}), "frobnicate"),
])
def test_bad_uploads_are_4xx_problems_and_store_nothing(service, files, manifest, text):
    files = sphere_files() if files == "spheres" else files
    with service.client() as c:
        before = c.get("/sequences").json()["total"]
        r = upload(c, files, manifest)
        assert 400 <= r.status_code < 500, r.text
        assert r.headers["content-type"] == "application/problem+json"
        assert text in r.json()["detail"]
        assert c.get("/sequences").json()["total"] == before


def test_unknown_sequence_is_404_problem(service):
    with service.client() as c:
        r = c.get("/sequences/nope")
        assert r.status_code == 404 and r.json()["status"] == 404


def test_readiness_sees_database_broker_and_worker(service):
    with service.client() as c:
        deadline = __import__("time").time() + 30
        while True:
            body = c.get("/readyz").json()
            if body["status"] == "ok" or __import__("time").time() > deadline:
                break
        assert body["checks"] == {"database": "ok", "worker": "ok", "broker": "ok",
                                  "reaper_errors": "0"}


def test_list_polling_with_etag_and_keyframe_preview(service, trained):
    sid, _ = trained
    with service.client() as c:
        r = c.get("/sequences")
        assert c.get("/sequences", headers={"If-None-Match": r.headers["etag"]}).status_code == 304
        kf = c.get(f"/sequences/{sid}/keyframes/0")
        assert kf.status_code == 200 and kf.headers["content-type"] == "model/gltf-binary"
        loaded = trimesh.load(trimesh.util.wrap_as_stream(kf.content), file_type="glb")
        assert sum(len(g.faces) for g in loaded.geometry.values()) == 320
        assert c.get(f"/sequences/{sid}/keyframes/7").status_code == 404
