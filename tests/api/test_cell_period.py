"""A console whose simulated cell ticks every 4 ms: the meta, the run's period and its time axis come from the cell,
and system identification samples at it."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from grindforce.api.main import create_app

from .conftest import database_at_head, make_settings, start_console
from .test_cell_runs import SHORT, wait_end

pytestmark = pytest.mark.parametrize("backend", ["sqlite", "postgresql"], indirect=True)


@pytest.fixture
def fast_cell(tmp_path, request, backend):
    with database_at_head(request, backend, tmp_path) as url:
        c = start_console(create_app(make_settings(
            tmp_path, database_url=url,
            cell={"enabled": True, "plant": {"preset": "thesis-ideal"}, "options": {"period_s": 0.004}})))
        try:
            yield c
        finally:
            c.client.__exit__(None, None, None)


def test_a_stored_profile_runs_at_the_cells_4ms_and_the_run_keeps_its_period(fast_cell):
    c = fast_cell
    assert c.get("/api/meta").json()["period_s"] == 0.004
    assert c.get("/api/meta").json()["profile_period_s"] == 0.028
    profile = c.post("/api/profiles", {"name": "short sine", "profile": SHORT}).json()
    assert profile["ticks"] == 60 and profile["duration_s"] == pytest.approx(1.68)  # stored in 28 ms ticks
    models = c.get("/api/compliance-models").json()["items"]
    model = next(m["id"] for m in models if m["name"] == "thesis-a0.011-b0.17")
    config = c.post("/api/controller-configs", {"name": "nl", "law": {"kind": "nonlinear", "gain": 0.14}}).json()
    r = c.post("/api/runs", {"profile_id": profile["id"], "controller_config_id": config["id"],
                             "compliance_model_id": model}, role="operator")
    assert r.status_code == 201, r.text
    run = wait_end(c, r.json()["id"])
    assert run["status"] == "complete" and run["period_s"] == 0.004 and run["ticks"] == 420  # 1.68 s at 4 ms
    listed = c.get("/api/runs").json()["items"][0]
    assert listed["id"] == run["id"] and listed["period_s"] == 0.004
    trace = c.get(f"/api/runs/{run['id']}/trace").json()
    ch = {k: np.asarray([np.nan if v is None else v for v in vals], dtype=float) for k, vals in trace["channels"].items()}
    fc = ch["state"] == 3.0
    assert fc.sum() == 420
    assert_allclose(ch["t"], ch["k"] * 0.004, rtol=0, atol=1e-12)
    t = ch["t"][fc]
    assert_allclose(ch["r"][fc], 5.0 * (1 - np.cos(2 * np.pi * 0.5 * t)), rtol=0, atol=1e-9)  # the profile in time
    markers = {m["label"]: m["t"] for m in trace["markers"]}
    assert markers["DEPART"] == pytest.approx(420 * 0.004)


def test_system_identification_runs_at_the_cells_4ms(fast_cell):
    """Each record is a 4 ms pass through the worker in real time: short records (128 and 64 ticks of 28 ms)."""
    c = fast_cell
    plant = c.app.state.settings.cell.plant.build("product", 0.004)
    frf = c.post("/api/sysid/experiments", {"kind": "frf", "level": "low", "ticks": 128}, role="engineer")
    assert frf.status_code == 201, frf.text
    res = frf.json()["result"]
    assert res["through"] == "worker" and frf.json()["spec"]["period_s"] == 0.004
    # the ideal cell's robot: 4 ticks of the cell, 16 ms at 4 ms; found in seconds and in ticks of 4 ms
    assert plant.robot_delay * 0.004 == pytest.approx(0.016)
    assert res["delay"]["period_s"] == 0.004 and res["delay"]["ticks"] == 4
    assert res["delay"]["tau_s"] == pytest.approx(0.016, abs=0.001)
    assert max(res["frf"]["freq"]) == pytest.approx(125.0)  # Welch at fs = 1 / (4 ms)
    stored = c.get(f"/api/sysid/experiments/{frf.json()['id']}", params={"full": True}).json()
    assert stored["spec"]["period_s"] == 0.004 and "4 ms" in stored["summary"]
    assert stored["analysis"]["delay"]["period"] == 0.004
    comp = c.post("/api/sysid/experiments", {"kind": "compliance", "ticks": 64}, role="engineer")
    assert comp.status_code == 201, comp.text
    assert comp.json()["spec"]["period_s"] == 0.004 and comp.json()["spec"]["pair_delay"] == 4
    fit = comp.json()["result"]["fit"]["product"]
    assert fit["a"] == pytest.approx(plant.compliance.a, rel=1e-3) and fit["b"] == pytest.approx(plant.compliance.b,
                                                                                                 rel=1e-3)
    assert c.get("/api/cell").json()["state"] == "COMPLETE"  # the experiment's pass departed and completed
    # a study for another cell's period is refused before anything moves
    bad = c.post("/api/sysid/experiments", {"kind": "frf", "study": {"period_s": 0.028}}, role="engineer")
    assert bad.status_code == 422 and "period_s" in bad.text and "4 ms" in bad.text, bad.text


def test_without_a_worker_a_4ms_cell_is_identified_by_simulation_at_4ms(tmp_path, request, backend):
    with database_at_head(request, backend, tmp_path) as url:
        c = start_console(create_app(make_settings(
            tmp_path, database_url=url,
            cell={"enabled": False, "plant": {"preset": "thesis-ideal", "robot_delay_s": 0.02},
                  "options": {"period_s": 0.004}})))
        try:
            frf = c.post("/api/sysid/experiments", {"kind": "frf", "level": "low", "ticks": 512}, role="engineer")
            assert frf.status_code == 201, frf.text
            res = frf.json()["result"]
            assert res["through"] == "simulation" and frf.json()["spec"]["period_s"] == 0.004
            assert res["delay"]["ticks"] == 5 and res["delay"]["period_s"] == 0.004
            assert res["delay"]["tau_s"] == pytest.approx(0.02, abs=1e-4)
            comp = c.post("/api/sysid/experiments", {"kind": "compliance", "ticks": 256}, role="engineer")
            assert comp.status_code == 201 and comp.json()["spec"]["pair_delay"] == 5, comp.text
            # tuning for the identified cell runs its scenarios at the cell's 4 ms: n = 5 ticks + the interface's
            tuned = c.post(f"/api/sysid/experiments/{frf.json()['id']}/tune",
                           {"law": {"kind": "nonlinear", "gain": 0.14}, "save": False}, role="engineer")
            assert tuned.status_code == 201, tuned.text
            t = tuned.json()
            assert t["cell"]["period_s"] == 0.004 and t["cell"]["robot_delay_s"] == pytest.approx(0.02, abs=1e-4)
            assert t["delay"] == 6 and t["score"] <= t["default_score"]
        finally:
            c.client.__exit__(None, None, None)


def test_the_dry_run_predicts_a_4ms_pass_at_4ms(fast_cell):
    """Issue 15: the prediction runs at the cell's period (the ideal cell, nothing identified: its nominal plant),
    so on the ideal cell it is the pass the worker then runs, sample for sample in time."""
    c = fast_cell
    profile = c.post("/api/profiles", {"name": "short sine", "profile": SHORT}).json()
    models = c.get("/api/compliance-models").json()["items"]
    model = next(m["id"] for m in models if m["name"] == "thesis-a0.011-b0.17")
    config = c.post("/api/controller-configs", {"name": "nl", "law": {"kind": "nonlinear", "gain": 0.14}}).json()
    body = {"profile_id": profile["id"], "controller_config_id": config["id"], "compliance_model_id": model}
    dry = c.post("/api/runs/dryrun", body, role="operator")
    assert dry.status_code == 200, dry.text
    d = dry.json()["dry_run"]
    assert d["period_s"] == 0.004 and d["ticks"] == 420 and d["model"]["period_s"] == 0.004
    assert_allclose(np.diff(d["traces"]["t"][:3]), 0.004, rtol=0, atol=1e-12)
    r = c.post("/api/runs", body, role="operator")
    assert r.status_code == 201, r.text
    run = wait_end(c, r.json()["id"])
    assert run["status"] == "complete"
    assert d["metrics"]["rms_error"] == pytest.approx(run["metrics"]["rms_error"], rel=0.02)
