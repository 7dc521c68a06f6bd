"""End-to-end tests of ``symquad montecarlo``: files, printed figures, the same table on a LocalCluster."""

import json

import pandas as pd
import pytest
from PIL import Image

from symquad.cli.commands import main
from symquad.sim.results import load_result
from symquad.studies.montecarlo import binomial_ci


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SYMQUAD_CACHE_DIR", str(tmp_path / "cache"))


def test_study_writes_table_summary_figures_and_the_same_table_on_a_local_cluster(tmp_path, capsys):
    study = tmp_path / "study.toml"
    study.write_text(
        'period = 0.01\nkick = 200.0\n[vary]\nmass = "uniform:10%"\nKd = "normal:0.5"\n'
        "[success]\nsettle_tol_deg = 5.0\nsettle_by = 2.5\n"
    )
    args = [
        "montecarlo",
        "--preset",
        "gibiansky",
        "--study",
        str(study),
        "--vary",
        "mass=normal:5%",
        "--samples",
        "30",
        "--seed",
        "3",
        "--t-final",
        "3",
    ]
    assert main(args + ["--out", str(tmp_path / "here")]) == 0
    text = capsys.readouterr().out
    out = tmp_path / "here"
    df = pd.read_csv(out / "samples.csv")
    assert len(df) == 30 and df["index"].tolist() == list(range(30))
    assert {"mass", "Kd", "wx0", "settling_time", "peak_rotor_speed", "status", "success"} <= set(df.columns)
    assert df["mass"].std() < 0.1 * 0.5  # --vary replaced the study's +-10 % uniform by a 5 % normal
    summary = json.loads((out / "summary.json").read_text())
    k = int(df["success"].sum())
    lo, hi = binomial_ci(k, 30)
    assert summary["success"]["count"] == k and summary["success"]["ci"] == [lo, hi]
    assert 0 < k < 30  # the criterion separates the flights
    assert f"success {k}/30 = {100 * k / 30:.1f} % (95 % CI {100 * lo:.1f} to {100 * hi:.1f} %)" in text
    worst = summary["worst"][0]["index"]
    assert f"worst: sample {worst}" in text and not summary["worst"][0]["success"]
    flight = load_result(out / "worst_flight.csv")  # re-simulated in full: it ends where the batch did
    assert flight.states[-1, 2] == df["final_z"][worst] and flight.states[-1, 8] == df["final_psi"][worst]
    for name in ("metrics.png", "outcomes.png", "worst_flight.png"):
        with Image.open(out / name) as im:
            assert im.size[0] > 400
    assert main(args + ["--workers", "2", "--out", str(tmp_path / "cluster")]) == 0
    assert "(dask, 2 workers" in capsys.readouterr().out
    assert (tmp_path / "cluster" / "samples.csv").read_bytes() == (out / "samples.csv").read_bytes()


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--vary", "mass"], "NAME=DIST:WIDTH"),
        (["--vary", "weight=uniform:1%"], "quantity"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with"),
        (["--scheduler", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler"),
        (["--t-final", "0.02"], "controller periods"),
    ],
)
def test_bad_options_are_one_line_errors(extra, match, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("symquad.studies.distributed.CONNECT_TIMEOUT", "1s")  # nobody listens there
    assert main(["montecarlo", "--samples", "2", "--out", str(tmp_path / "o")] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("symquad: error:") and match in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


CASCADE_STUDY = """
controller = "cascade"
samples = 3
seed = 2
t_final = 2.0
hold = [0.5, 0.0, 10.0]

[vary]
vel_p.xy = "uniform:20%"
Fx = "normal:0.2"

[success]
max_tracking_error = 0.5
"""


def test_a_cascade_study_writes_the_tracking_errors_and_judges_by_them(tmp_path, capsys):
    from symquad.model import presets
    from symquad.model.paramfile import params_to_toml

    study = tmp_path / "study.toml"
    study.write_text(CASCADE_STUDY + "[cascade]\nrate_p = {yaw = 9.0}\natt_p = {yaw = 2.0}\n")
    gains = tmp_path / "gains.toml"
    gains.write_text("[cascade]\nvel_p = {z = 6.0}\natt_p = {yaw = 2.5}\n")
    params = tmp_path / "quad.toml"  # the [cascade] of --params, under the study's, under --cascade's
    params.write_text(
        params_to_toml(presets.gibiansky()) + "[cascade]\nvel_p = {xy = 1.1, z = 5.0}\nrate_p = {yaw = 8.0}\n"
    )
    out = tmp_path / "out"
    args = ["montecarlo", "--params", str(params), "--study", str(study), "--cascade", str(gains)]
    args += ["--vary", "pos_p.z=uniform:10%"]
    assert main(args + ["--out", str(out)]) == 0
    text = capsys.readouterr().out
    df = pd.read_csv(out / "samples.csv")
    assert {"vel_p.xy", "pos_p.z", "Fx", "rms_position_error", "max_position_error", "tracked"} <= set(df.columns)
    assert (df["success"] == ((df["max_position_error"] <= 0.5) & (df["status"] == "ok"))).all()
    summary = json.loads((out / "summary.json").read_text())
    table = summary["study"]["cascade"]
    assert summary["study"]["controller"] == "cascade" and table["vel_p"] == {"xy": 1.1, "z": 6.0}
    assert table["rate_p"]["yaw"] == 9.0 and table["att_p"]["yaw"] == 2.5
    assert summary["columns"]["max_position_error"] == "m"
    assert f"tracked {summary['tracking']['tracked']}/3 within 0.5 m" in text
    flight = load_result(out / "worst_flight.csv")  # the worst flight flown again: a cascade flight
    worst = summary["worst"][0]["index"]
    assert flight.meta["controller"] == "cascade" and flight.meta["sample"] == worst
    assert flight.meta["tracking"]["max_position_error"] == pytest.approx(df["max_position_error"][worst], rel=1e-12)


def test_controller_cascade_turns_a_pid_study_into_a_cascade_study(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["montecarlo", "--controller", "cascade", "--vary", "vel_p.xy=uniform:10%", "--samples", "2"]
    assert main(args + ["--t-final", "1", "--out", str(out)]) == 0
    df = pd.read_csv(out / "samples.csv")
    assert {"wx0", "vel_p.xy", "max_position_error"} <= set(
        df.columns
    )  # the default study's kick, flown by the cascade


@pytest.mark.parametrize(
    "extra, study, match",
    [
        (["--vary", "vel_p.xy=uniform:10%"], None, 'need controller = "cascade"'),
        (["--outer-ratio", "2"], None, "--outer-ratio is an option of the cascade"),
        (["--controller", "pid"], CASCADE_STUDY, "--controller pid: the study file flies the cascade"),
        (["--controller", "cascade", "--vary", "Kp=uniform:10%"], None, "Kp are the PID's gains"),
        ([], CASCADE_STUDY + '[cascade]\nvel_p = {xy = "fast"}\n', "vel_p.xy"),
        ([], CASCADE_STUDY.replace("hold = [0.5, 0.0, 10.0]", 'trajectory = "circle:radius=2"'), "missing key 'speed'"),
    ],
)
def test_bad_cascade_studies_are_one_line_errors(extra, study, match, tmp_path, capsys):
    args = ["montecarlo", "--samples", "2", "--out", str(tmp_path / "o")] + extra
    if study is not None:
        (tmp_path / "s.toml").write_text(study)
        args += ["--study", str(tmp_path / "s.toml")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("symquad: error:") and match in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()
