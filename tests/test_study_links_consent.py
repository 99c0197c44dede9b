"""Participant links (re-issued, built from the public URL, loopback warned) and consent (decline
recorded, contact shown) through the study's HTTP API (FastAPI TestClient, real SQLite file)."""

from __future__ import annotations

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.study.compose import compose_study
from app.study.researcher_routes import is_loopback_url
from app.study.settings import check_public_url
from participants.storage import StudyStore
from participants.study import CONSENT, StudyConfig

CRED = "links-researcher-credential-0123"
R = {"Authorization": f"Bearer {CRED}"}


def _client(tmp_path, *, public_url=None, base_url="http://testserver", **config):
    store = StudyStore(tmp_path / "study.sqlite")
    app = FastAPI()
    study = compose_study(store, researcher_token=CRED, output_dir=tmp_path / "out",
                          config=StudyConfig.shortened(seed=3, **config), public_url=public_url)
    app.include_router(study.router)
    return TestClient(app, base_url=base_url), store


def test_new_link_rotates_the_token_and_the_old_link_stops_working(tmp_path):
    client, store = _client(tmp_path, public_url="https://study.example.org")
    with client:
        a = client.post("/study/api/researcher/participants", headers=R).json()
        assert a["url"] == f"https://study.example.org/study/#t={a['token']}"
        assert a["link_warning"] is None
        old = {"X-Participant-Token": a["token"]}
        assert client.get("/study/api/me/next", headers=old).status_code == 200
        b = client.post(f"/study/api/researcher/participants/{a['code']}/link", headers=R).json()
        assert b["code"] == a["code"] and b["token"] != a["token"]
        assert b["url"] == f"https://study.example.org/study/#t={b['token']}"
        assert client.get("/study/api/me/next", headers=old).status_code == 401
        new = client.get("/study/api/me/next", headers={"X-Participant-Token": b["token"]})
        assert new.status_code == 200 and new.json()["code"] == a["code"]
        # refused: no credential, unknown participant (nothing rotated)
        assert client.post(f"/study/api/researcher/participants/{a['code']}/link").status_code == 401
        assert client.post("/study/api/researcher/participants/P-NOPE00/link", headers=R).status_code == 404
        kinds = [e for e in store.frames(store.study_ids()[-1])["events"]["kind"]]
        assert kinds.count("token_rotated") == 1
    store.close()


def test_links_from_a_loopback_dashboard_are_warned_about(tmp_path):
    client, store = _client(tmp_path, base_url="http://127.0.0.1:8080")
    with client:
        a = client.post("/study/api/researcher/participants", headers=R).json()
        assert a["url"].startswith("http://127.0.0.1:8080/study/#t=")
        assert "loopback" in a["link_warning"] and "--public-url" in a["link_warning"]
        prog = client.get("/study/api/researcher/progress", headers=R).json()
        assert prog["link_warning"] == a["link_warning"]
    store.close()


@pytest.mark.parametrize("url, ok", [("http://localhost:8080", True), ("http://[::1]/", True),
                                     ("http://127.0.0.2", True), ("https://study.example.org", False),
                                     ("http://10.0.0.5:8080", False)])
def test_loopback_urls(url, ok):
    assert is_loopback_url(url) is ok


@pytest.mark.parametrize("bad", ["study.example.org", "ftp://x.org", "https://", "https://x.org/?a=1",
                                 "https://u:p@x.org", "https://x.org:99999"])
def test_a_bad_public_url_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match="public_url"):
        check_public_url(bad)


def test_declining_consent_is_recorded_and_ends_participation(tmp_path):
    client, store = _client(tmp_path, contact_name="Dr. A. Researcher",
                            contact_email="a.researcher@example.org")
    with client:
        a = client.post("/study/api/researcher/participants", headers=R).json()
        me = {"X-Participant-Token": a["token"]}
        step = client.get("/study/api/me/next", headers=me).json()
        assert step["kind"] == "consent"
        assert (step["contact_name"], step["contact_email"]) == ("Dr. A. Researcher", "a.researcher@example.org")
        for device in ("gamepad", "3D mouse", "keyboard"):
            assert device in step["text"]
        r = client.post("/study/api/me/consent/decline", headers=me, json={"version": "old"})
        assert r.status_code == 409  # a stale consent form changes nothing
        r = client.post("/study/api/me/consent/decline", headers=me, json={"version": CONSENT.version})
        assert r.status_code == 200 and r.json()["kind"] == "declined"
        assert r.json()["contact_email"] == "a.researcher@example.org"
        # nothing further: no consent afterwards, no phase, no trial, no second decline
        assert client.post("/study/api/me/consent", headers=me,
                           json={"version": CONSENT.version}).status_code == 409
        assert client.post("/study/api/me/phase/tutorial/done", headers=me).status_code == 409
        assert client.post("/study/api/me/trials/0/start", headers=me).status_code == 409
        assert client.post("/study/api/me/consent/decline", headers=me,
                           json={"version": CONSENT.version}).status_code == 409
        assert client.get("/study/api/me/next", headers=me).json()["kind"] == "declined"
        prog = client.get("/study/api/researcher/progress", headers=R).json()["participants"][0]
        assert prog["declined"] is True and prog["consented"] is False and prog["next"] == "declined"
        frames = store.frames(store.study_ids()[-1])
        ev = frames["events"]
        assert list(ev.loc[ev.kind == "consent_declined", "data"])[0] == {"version": CONSENT.version}
        assert frames["participants"]["declined_at"].notna().all()
    store.close()


def test_serve_public_url_flag(tmp_path):
    from app.cli.main import build_parser
    from app.cli.serve import allowed_hosts, study_settings

    base = ["serve", "--db", str(tmp_path / "s.sqlite"), "--study-out", str(tmp_path / "out")]
    args = build_parser().parse_args([*base, "--public-url", "https://study.example.org/"])
    settings = study_settings(args)
    assert settings.public_url == "https://study.example.org"
    assert "study.example.org" in allowed_hosts(args)  # its Host header is answered
    args = build_parser().parse_args([*base, "--public-url", "study.example.org"])
    with pytest.raises(ValueError, match="--public-url: public_url must be an http"):
        study_settings(args)


def test_the_anonymised_export_keeps_the_decline_but_not_its_time(tmp_path):
    from participants.analysis import anonymise

    store = StudyStore(tmp_path / "s.sqlite")
    sid = store.create_study(StudyConfig.shortened(seed=1))
    a, _ = store.create_participant(sid)
    store.create_participant(sid)
    store.record_decline(a.id, CONSENT.version)
    parts = anonymise(store.frames(sid))["participants"]
    store.close()
    assert "declined_at" not in parts.columns
    assert sorted(parts["declined"]) == [False, True]
