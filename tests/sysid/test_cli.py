"""``grindforce sysid frf|compliance`` into a temporary directory."""

import csv
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from grindforce.cli import main
from grindforce.sysid import ExperimentSpec, FrfStudySpec, run_experiment, run_frf_study


def _run(capsys, *argv):
    code = main(["sysid", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def _write_csv(path, columns: dict):
    names = list(columns)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*columns.values(), strict=True):
            w.writerow([f"{v:.12g}" for v in row])


def test_frf_from_a_spec_writes_json_and_a_figure(tmp_path, capsys):
    spec = {"units": "thesis", "plant": {"robot_delay_s": 0.1}, "output": "acceleration", "measurement_noise": 0.005}
    (tmp_path / "frf.json").write_text(json.dumps(spec))
    png = tmp_path / "frf.png"
    code, out, err = _run(capsys, "frf", str(tmp_path / "frf.json"), "--plot", str(png))
    assert code == 0, err
    d = json.loads(out)
    expected = run_frf_study(FrfStudySpec.model_validate(spec))
    assert d["delay"]["tau"] == pytest.approx(expected.delay.tau, rel=1e-12)
    assert d["delay"]["ticks"] == 4
    assert [round(s["frequency"], 3) for s in d["sines"]] == [1.116, 2.232, 4.464, 8.929]
    assert d["response"]["valid_band"] == [0.6, 10.0]
    assert "record" not in d
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_frf_from_csv_matches_the_in_process_analysis(tmp_path, capsys):
    rec = run_experiment(ExperimentSpec(units="thesis", plant={"robot_delay": 4}, output="position",
                                        measurement_noise=2.0))
    _write_csv(tmp_path / "random.csv", {"t": rec.t, "u": rec.u, "z": rec.z})
    sine = run_experiment(ExperimentSpec(units="thesis", plant={"robot_delay": 4},
                                         excitation={"kind": "sine", "samples_per_cycle": 16}))
    _write_csv(tmp_path / "sine16.csv", {"u": sine.u, "z": sine.z})
    code, out, err = _run(capsys, "frf", "--csv", str(tmp_path / "random.csv"), "--sine-csv",
                          str(tmp_path / "sine16.csv"), "--units", "thesis", "--records",
                          "--plot", str(tmp_path / "f.png"))
    assert code == 0, err
    d = json.loads(out)
    assert d["delay"]["ticks"] == 4
    assert_allclose(d["record"]["u"], rec.u)
    assert d["sines"][0]["phase_unwrapped_deg"] == pytest.approx(-90.0, abs=0.5)
    assert (tmp_path / "f.png").exists()


def test_compliance_from_a_spec_and_from_csv(tmp_path, capsys):
    spec = {"units": "thesis", "plant": {"compliance": {"preset": "thesis-sec5"}, "noise_std": 3.0},
            "amplitudes": [100, 200]}
    (tmp_path / "c.json").write_text(json.dumps(spec))
    code, out, err = _run(capsys, "compliance", str(tmp_path / "c.json"), "--plot", str(tmp_path / "c.png"))
    assert code == 0, err
    d = json.loads(out)
    assert d["labels"] == ["A = 100 counts", "A = 200 counts"] and d["best"] == 1
    assert d["model"]["thesis"]["a"] == pytest.approx(0.011, rel=0.05)
    assert d["model"]["thesis"]["b"] == pytest.approx(0.1, rel=0.05)
    assert len(d["fits"][1]["displacement"]) == len(d["fits"][1]["branch"])
    assert (tmp_path / "c.png").stat().st_size > 10_000

    rec = run_experiment(ExperimentSpec(units="thesis", output="force", plant={"compliance": {"preset": "thesis-sec5"}},
                                        excitation={"kind": "raised_cosine", "amplitude": 200}))
    _write_csv(tmp_path / "a200.csv", {"u": rec.u, "force": rec.z})
    code, out, err = _run(capsys, "compliance", "--csv", str(tmp_path / "a200.csv"), "--units", "thesis")
    assert code == 0, err
    d = json.loads(out)
    assert d["labels"] == ["a200"]
    assert d["fits"][0]["combined"]["a"] == pytest.approx(0.011, rel=1e-6)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["frf"], "either a spec file or --csv"),
        (["compliance", "--csv", "{tmp}/missing.csv"], "no such file"),
        (["frf", "--csv", "{tmp}/nou.csv"], "no 'u' column"),
        (["frf", "--csv", "{tmp}/two.csv"], "exactly one output column"),
        (["frf", "--csv", "{tmp}/text.csv"], "line 3, column 'z': not a number"),
        (["frf", "--csv", "{tmp}/short.csv"], "too short for one segment"),
        (["frf", "{tmp}/bad.json"], "random.gain"),
        (["compliance", "{tmp}/badc.json"], "output"),
    ],
)
def test_user_errors_are_one_line_with_exit_code_2(tmp_path, capsys, argv, message):
    (tmp_path / "nou.csv").write_text("t,z\n0,1\n")
    (tmp_path / "two.csv").write_text("u,z,force\n0,1,2\n")
    (tmp_path / "text.csv").write_text("u,z\n0,1\n1,abc\n")
    _write_csv(tmp_path / "short.csv", {"u": np.sin(np.arange(100.0)), "z": np.cos(np.arange(100.0))})
    (tmp_path / "bad.json").write_text(json.dumps({"random": {"gain": -3}}))
    (tmp_path / "badc.json").write_text(json.dumps({"output": "position"}))
    code, out, err = _run(capsys, *[a.format(tmp=tmp_path) for a in argv])
    assert code == 2
    assert message in err and err.count("\n") == 1
    assert out == ""


def test_tune_from_the_identification_outputs(tmp_path, capsys):
    frf_spec = tmp_path / "frf.json"
    frf_spec.write_text(json.dumps({"plant": {"robot_delay_s": 0.1}, "sines": []}))
    comp_spec = tmp_path / "comp.json"
    comp_spec.write_text(json.dumps({"plant": {"compliance": {"preset": "thesis-a0.012-b0.2"}}, "amplitudes": [4.0]}))
    outs = {}
    for name, path in (("frf", frf_spec), ("compliance", comp_spec)):
        code, out, _ = _run(capsys, name, str(path))
        assert code == 0
        outs[name] = tmp_path / f"{name}.out.json"
        outs[name].write_text(out)
    code, out, _ = _run(capsys, "tune", "--frf", str(outs["frf"]), "--compliance", str(outs["compliance"]),
                        "--law", '{"kind": "nonlinear", "gain": 0.14}')
    assert code == 0
    t = json.loads(out)
    assert t["cell"]["source"] == {"delay": "frequency response fit", "compliance": "compliance fit"}
    assert t["cell"]["robot_delay_s"] == pytest.approx(0.1, abs=0.005) and t["delay"] == 5
    assert t["score"] <= t["default_score"] and t["default"]["gain"] == 0.14
    # the same cell ticking every 4 ms (RSI at its own rate): the scenarios at 4 ms, n = 25 ticks + the interface's
    code, out, _ = _run(capsys, "tune", "--frf", str(outs["frf"]), "--compliance", str(outs["compliance"]),
                        "--law", '{"kind": "nonlinear", "gain": 0.14}', "--period", "0.004")
    assert code == 0
    fast = json.loads(out)
    assert fast["cell"]["period_s"] == 0.004 and fast["delay"] == 26 and fast["score"] <= fast["default_score"]
    code, _, err = _run(capsys, "tune", "--period", "0.0001")
    assert code == 2 and "--period" in err
    code, _, err = _run(capsys, "tune", "--law", '{"kind": "pi", "gain": -1}')
    assert code != 0 and "gain" in err
