"""Bad input on every surface of the command line: one line ``symquad: error: ...``, exit 2, nothing left.

The table :data:`CASES` holds bad invocations of montecarlo, margins, tune, report --tuned, fmu,
simulate, linearize, codegen and info, and bad study, gains (tuned) and parameter files. Each is
run in-process through :func:`symquad.cli.commands.main` (argument and file checks happen before
any heavy work, so the whole table runs in seconds) and must

* exit with status 2,
* print exactly one line on stderr, starting ``symquad: error:`` and naming the problem (a
  distinctive word of the expected reason), and no traceback,
* leave nothing in the folder the output would go to,
* finish within a time bound.

A handful run as real subprocesses under a timeout (a FIFO given as a file hung before; the
console script's one-line error). Property-based fuzz (hypothesis) feeds the study, tuned/gains
readers arbitrary text and structures and finds no exception but ParameterError. The two ways a
finished study used to be lost (a re-flight that fails, figures that crash) end with samples and
summary on disk.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from symquad.cli.commands import main
from symquad.design.tuning import load_tuned
from symquad.errors import ParameterError
from symquad.model import presets
from symquad.model.paramfile import params_to_toml
from symquad.studies.study import load_study, study_from_dict

#: Seconds one in-process bad invocation may take (each is refused before any heavy work).
IN_PROCESS_BOUND = 30.0
#: Timeout of each subprocess case [s].
SUBPROCESS_TIMEOUT = 60

_GOOD_PARAMS = params_to_toml(presets.gibiansky())
_DEEP = 2000  # nesting far beyond the readers' limit (64) and Python's recursion limit


#: Input files, by name: text (str), bytes, or a special kind made by the fixture.
FILES: dict[str, object] = {
    # ---- study files
    "study_bad_utf8.toml": b"samples = 10\nname = '\xff\xfe'\n",
    "study_deep_array.toml": "x0 = " + "[" * _DEEP + "]" * _DEEP + "\n",
    "study_deep_table.toml": "vary = " + "{a = " * _DEEP + "1" + "}" * _DEEP + "\n",
    "study_not_toml.toml": "samples = = 3\n",
    "study_unknown.toml": "sample = 10\n",
    "study_samples_str.toml": 'samples = "many"\n',
    "study_samples_float.toml": "samples = 1.5\n",
    "study_samples_bool.toml": "samples = true\n",
    "study_samples_huge.toml": "samples = 10000000000000\n",
    "study_samples_digits.toml": "samples = " + "9" * 5000 + "\n",
    "study_too_much_work.toml": "samples = 1000000\nt_final = 1000.0\n",
    "study_seed.toml": "seed = -1\n",
    "study_t_final.toml": "t_final = -1.0\n",
    "study_t_final_nan.toml": "t_final = nan\n",
    "study_period_zero.toml": "period = 0.0\n",
    "study_period_unstable.toml": "period = 0.5\n",
    "study_period_both.toml": "period = 0.005\ncontroller_dt = 0.005\n",
    "study_dt.toml": "dt = 0.003\n",
    "study_antiwindup.toml": 'antiwindup = "foo"\n',
    "study_gains_two.toml": "gains = [1.0, 2.0]\n",
    "study_gains_str.toml": 'gains = "4 3 5.5"\n',
    "study_gains_negative.toml": "gains = [-1.0, 3.0, 5.5]\n",
    "study_gains_zero.toml": "gains = [0.0, 0.0, 0.0]\n",
    "study_gains_huge.toml": "gains = [1e308, 1.0, 1.0]\n",
    "study_gains_inf.toml": "gains = [inf, 1.0, 1.0]\n",
    "study_design.toml": 'design = "robust"\n',
    "study_kick_negative.toml": "kick = -5.0\n",
    "study_kick_str.toml": 'kick = "big"\n',
    "study_x0.toml": "x0 = [1.0, 2.0]\n",
    "study_x0_table.toml": "x0 = {a = 1}\n",
    "study_vary_scalar.toml": "vary = 5\n",
    "study_vary_number.toml": "[vary]\nmass = 5\n",
    "study_vary_values_scalar.toml": '[vary]\nmass = {dist = "choice", values = 5}\n',
    "study_vary_values_empty.toml": '[vary]\nmass = {dist = "choice", values = []}\n',
    "study_vary_values_str.toml": '[vary]\nmass = {dist = "choice", values = ["a"]}\n',
    "study_vary_values_negative.toml": '[vary]\nmass = {dist = "choice", values = [-1.0]}\n',
    "study_vary_values_nested.toml": '[vary]\nIzz = {dist = "choice", values = [[1.0]]}\n',
    "study_vary_values_zero_inertia.toml": '[vary]\nIxx = {dist = "choice", values = [0.0, 0.01]}\n',
    "study_vary_width_str.toml": '[vary]\nmass = {dist = "uniform", width = "x"}\n',
    "study_vary_width_negative.toml": '[vary]\nmass = {dist = "uniform", width = -0.1}\n',
    "study_vary_relative.toml": '[vary]\nmass = {dist = "uniform", width = 0.1, relative = 1}\n',
    "study_vary_values_not_choice.toml": '[vary]\nmass = {dist = "uniform", values = [1.0]}\n',
    "study_vary_no_dist.toml": "[vary]\nmass = {width = 0.1}\n",
    "study_vary_extra_key.toml": '[vary]\nmass = {dist = "uniform", extra = 1}\n',
    "study_vary_unknown.toml": '[vary]\nbogus = "uniform:10%"\n',
    "study_vary_dist_list.toml": '[vary]\nmass = {dist = ["uniform"]}\n',
    "study_vary_spec_str.toml": '[vary]\nmass = "uniform"\n',
    "study_vary_choice_negative_gain.toml": '[vary]\nKd = "choice:-1,4"\n',
    "study_success_scalar.toml": "success = 5\n",
    "study_success_key.toml": "[success]\nfoo = 1\n",
    "study_success_tol.toml": "[success]\nsettle_tol_deg = 0.0\n",
    "study_success_sat.toml": "[success]\nmax_saturation = -1.0\n",
    "study_success_by.toml": '[success]\nsettle_by = "x"\n',
    "study_duplicate.toml": "samples = 1\nsamples = 2\n",
    # ---- tuned (gains) files
    "tuned_bad_utf8.json": b'{"gains": {"kd": 4, "kp": 3, "ki": 5.5}, "x": "\xc3\x28"}',
    "tuned_deep.json": '{"gains": ' + "[" * _DEEP + "]" * _DEEP + "}",
    "tuned_deep_object.json": '{"gains": ' + '{"a": ' * _DEEP + "1" + "}" * _DEEP + "}",
    "tuned_not_json.json": '{"gains": ',
    "tuned_no_gains.json": '{"x": 1}',
    "tuned_gains_scalar.json": '{"gains": 5}',
    "tuned_gains_list.json": '{"gains": [4, 3, 5.5]}',
    "tuned_list.json": "[]",
    "tuned_missing_key.json": '{"gains": {"kd": 1}}',
    "tuned_str_gain.json": '{"gains": {"kd": "a", "kp": 1, "ki": 1}}',
    "tuned_negative.json": '{"gains": {"kd": -1, "kp": 3, "ki": 5.5}}',
    "tuned_huge.json": '{"gains": {"kd": 1e308, "kp": 3, "ki": 5.5}}',
    "tuned_nan.json": '{"gains": {"kd": NaN, "kp": 3, "ki": 5.5}}',
    "tuned_bool.json": '{"gains": {"kd": true, "kp": 3, "ki": 5.5}}',
    "tuned_axis_bad.json": '{"gains": {"roll": {"kd": 4, "kp": 3, "ki": 5.5}, "pitch": 5, "yaw": {}}}',
    "tuned_duplicate.json": '{"gains": {"kd": 4, "kd": 5, "kp": 3, "ki": 5.5}}',
    "tuned_unstable.json": '{"gains": {"kd": 0, "kp": 0, "ki": 0}}',
    "tuned_axis_unstable.json": json.dumps(
        {"gains": {"roll": {"kd": 4, "kp": 3, "ki": 5.5}, "pitch": {"kd": 4, "kp": 0.1, "ki": 100}, "yaw": {}}}
    ).replace('"yaw": {}', '"yaw": {"kd": 4, "kp": 3, "ki": 5.5}'),
    "tuned_digits.json": '{"gains": {"kd": ' + "9" * 5000 + ', "kp": 3, "ki": 5.5}}',
    # ---- parameter files
    "params_bad_utf8.toml": b"name = '\xff'\n",
    "params_deep.toml": "mass = " + "[" * _DEEP + "]" * _DEEP + "\n",
    "params_unknown.toml": _GOOD_PARAMS + "bogus = 1\n",
    "params_mass.toml": _GOOD_PARAMS.replace("mass = ", "mass = -", 1),
    "params_digits.toml": "mass = " + "9" * 5000 + "\n",
    "params_not_toml.toml": "mass = = 1\n",
    "params_cascade_bad.toml": _GOOD_PARAMS + "\n[cascade]\nvel_q = 1.0\n",
    "params_cascade.toml": _GOOD_PARAMS + "\n[cascade]\ntilt_max = 0.5\n",
    # ---- cascade gains and mission files
    "cascade_top_level.toml": "tilt_max = 0.5\n",
    "cascade_unknown.toml": "[cascade]\nvel_q = 1.0\n",
    "cascade_pair_key.toml": "[cascade]\nvel_p = {zz = 1.0}\n",
    "cascade_negative.toml": "[cascade]\npos_p = {xy = -1.0}\n",
    "cascade_thrust.toml": "[cascade]\nthrust_min = 0.95\n",
    "mission_one.toml": "speed = 1.0\nacceptance_radius = 0.5\n[[waypoints]]\nposition = [0, 0, 10]\n",
    "mission_no_speed.toml": "acceptance_radius = 0.5\n[[waypoints]]\nposition = [0, 0, 10]\n",
    "mission_position.toml": (
        "speed = 1.0\nacceptance_radius = 0.5\n[[waypoints]]\nposition = [0, 0]\n[[waypoints]]\nposition = [1, 0, 10]\n"
    ),
    # ---- other
    "a_file": "not a folder\n",
}


def _layout_list_params() -> str:
    """The parameter file with ``[layout] type = ["plus"]`` (a list where a layout's name belongs)."""
    head = _GOOD_PARAMS.split("[layout]")[0]
    return head + '[layout]\ntype = ["plus"]\narm_length = 0.25\n'


FILES["params_layout_list.toml"] = _layout_list_params()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """A folder of every input of :data:`FILES`, plus a FIFO, a folder and a symbolic link."""
    d = tmp_path_factory.mktemp("inputs")
    for name, content in FILES.items():
        if isinstance(content, bytes):
            (d / name).write_bytes(content)
        else:
            (d / name).write_text(content, encoding="utf-8")
    os.mkfifo(d / "fifo")
    (d / "a_folder").mkdir()
    (d / "a_link").symlink_to(d / "a_folder")
    return d


IN, OUT = "{IN}", "{OUT}"
MC = ["montecarlo", "--out", f"{OUT}/mc"]
MCS = ["montecarlo", "--out", f"{OUT}/mc", "--study"]
MG = ["margins"]
TU = ["tune", "--out", f"{OUT}/tune"]
RP = ["report", "--out", f"{OUT}/report"]
RPT = ["report", "--out", f"{OUT}/report", "--tuned"]
FM = ["fmu", "--out", f"{OUT}/quad.fmu"]
SM = ["simulate", "--out", f"{OUT}/sim"]
SMC = ["simulate", "--controller", "cascade", "--out", f"{OUT}/sim"]
LN = ["linearize"]
CG = ["codegen"]
INFO = ["info", "--params"]

#: (id, argv with {IN} and {OUT} placeholders, a word the error line must contain)
CASES: list[tuple[str, list[str], str]] = [
    # ---- montecarlo: sizes, spreads, Dask addresses
    ("mc-samples-1e12", [*MC, "--samples", "1000000000000"], "MAX_SAMPLES"),
    ("mc-samples-0", [*MC, "--samples", "0"], "samples"),
    ("mc-samples-negative", [*MC, "--samples", "-1"], "integer"),
    ("mc-samples-float", [*MC, "--samples", "1e12"], "integer"),
    ("mc-seed-negative", [*MC, "--seed", "-1"], "integer"),
    ("mc-t-final-0", [*MC, "--t-final", "0"], "> 0"),
    ("mc-t-final-nan", [*MC, "--t-final", "nan"], "finite"),
    ("mc-t-final-inf", [*MC, "--t-final", "inf"], "finite"),
    ("mc-t-final-huge", [*MC, "--t-final", "1e9"], "steps"),
    ("mc-t-final-short", [*MC, "--t-final", "1e-6"], "periods"),
    ("mc-vary-no-equals", [*MC, "--vary", "mass"], "NAME=DIST"),
    ("mc-vary-unknown", [*MC, "--vary", "foo=uniform:10%"], "quantity"),
    ("mc-vary-dist", [*MC, "--vary", "mass=gauss:10%"], "distribution"),
    ("mc-vary-no-width", [*MC, "--vary", "mass=uniform"], "DIST:WIDTH"),
    ("mc-vary-width-text", [*MC, "--vary", "mass=uniform:abc"], "not a number"),
    ("mc-vary-width-nan", [*MC, "--vary", "mass=uniform:nan"], "finite"),
    ("mc-vary-width-inf", [*MC, "--vary", "mass=uniform:inf%"], "finite"),
    ("mc-vary-width-negative", [*MC, "--vary", "mass=uniform:-10%"], ">= 0"),
    ("mc-vary-choice-empty", [*MC, "--vary", "mass=choice:"], "not a number"),
    ("mc-vary-mass-negative", [*MC, "--vary", "mass=choice:-1"], "mass must be > 0"),
    ("mc-vary-mass-zero", [*MC, "--vary", "mass=choice:0.5,0"], "mass must be > 0"),
    ("mc-vary-inertia-zero", [*MC, "--vary", "Ixx=choice:0"], "Ixx must be > 0"),
    ("mc-vary-k-negative", [*MC, "--vary", "k=choice:-1e-6"], "k must be > 0"),
    ("mc-vary-wmax-zero", [*MC, "--vary", "w_max=choice:0"], "w_max must be > 0"),
    ("mc-vary-arm-negative", [*MC, "--vary", "arm_length=choice:-0.2"], "arm_length must be > 0"),
    ("mc-vary-gain-negative", [*MC, "--vary", "Kd=choice:-1"], "Kd must be >= 0"),
    ("mc-vary-ki-negative", [*MC, "--vary", "Ki=choice:5.5,-5.5"], "Ki must be >= 0"),
    ("mc-vary-kd-drag-negative", [*MC, "--vary", "kd=choice:-0.1"], "kd must be >= 0"),
    ("mc-vary-choice-nan", [*MC, "--vary", "Ki=choice:1,nan"], "finite"),
    ("mc-vary-choice-overflow", [*MC, "--vary", "k=choice:1e400"], "finite"),
    ("mc-vary-overflow-normal", [*MC, "--vary", "Ki=normal:1e308"], "overflow"),
    ("mc-vary-overflow-relative", [*MC, "--vary", "Ki=normal:1e308%"], "MAX_DRAWN"),
    ("mc-vary-overflow-torque", [*MC, "--vary", "tau_dx=normal:1e307"], "overflow"),
    ("mc-workers-0", [*MC, "--workers", "0"], "--workers"),
    ("mc-workers-negative", [*MC, "--workers", "-1"], "integer"),
    ("mc-workers-and-scheduler", [*MC, "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "not allowed"),
    ("mc-scheduler-ucx", [*MC, "--scheduler", "ucx://127.0.0.1:8786"], "protocol"),
    ("mc-scheduler-unknown-scheme", [*MC, "--scheduler", "foo://127.0.0.1:8786"], "protocol"),
    ("mc-scheduler-inproc", [*MC, "--scheduler", "inproc://127.0.0.1:8786"], "protocol"),
    ("mc-scheduler-no-port", [*MC, "--scheduler", "tcp://127.0.0.1"], "port"),
    ("mc-scheduler-port-0", [*MC, "--scheduler", "tcp://127.0.0.1:0"], "port"),
    ("mc-scheduler-port-big", [*MC, "--scheduler", "tcp://127.0.0.1:70000"], "port"),
    ("mc-scheduler-port-text", [*MC, "--scheduler", "tcp://127.0.0.1:http"], "port"),
    ("mc-scheduler-empty", [*MC, "--scheduler", ""], "address"),
    ("mc-scheduler-no-host", [*MC, "--scheduler", "tcp://"], "not an address"),
    ("mc-scheduler-spaces", [*MC, "--scheduler", "tcp://a b:1"], "not an address"),
    ("mc-out-is-file", ["montecarlo", "--out", f"{IN}/a_file"], "not a folder"),
    ("mc-out-is-device", ["montecarlo", "--out", "/dev/null"], "not a folder"),
    ("mc-out-is-link", ["montecarlo", "--out", f"{IN}/a_link"], "symbolic link"),
    ("mc-out-empty", ["montecarlo", "--out", ""], "path"),
    ("mc-out-under-file", ["montecarlo", "--out", f"{IN}/a_file/sub"], "not a folder"),
    ("mc-out-missing", ["montecarlo"], "required"),
    # ---- study files
    ("study-missing", [*MCS, f"{IN}/nope.toml"], "cannot be read"),
    ("study-dev-zero", [*MCS, "/dev/zero"], "character device"),
    ("study-folder", [*MCS, f"{IN}/a_folder"], "folder"),
    ("study-empty-path", [*MCS, ""], "path"),
    ("study-not-utf8", [*MCS, f"{IN}/study_bad_utf8.toml"], "UTF-8"),
    ("study-deep-array", [*MCS, f"{IN}/study_deep_array.toml"], "deep"),
    ("study-deep-table", [*MCS, f"{IN}/study_deep_table.toml"], "deep"),
    ("study-not-toml", [*MCS, f"{IN}/study_not_toml.toml"], "TOML"),
    ("study-duplicate-key", [*MCS, f"{IN}/study_duplicate.toml"], "TOML"),
    ("study-unknown-key", [*MCS, f"{IN}/study_unknown.toml"], "unknown study keys"),
    ("study-samples-str", [*MCS, f"{IN}/study_samples_str.toml"], "samples"),
    ("study-samples-float", [*MCS, f"{IN}/study_samples_float.toml"], "samples"),
    ("study-samples-bool", [*MCS, f"{IN}/study_samples_bool.toml"], "samples"),
    ("study-samples-huge", [*MCS, f"{IN}/study_samples_huge.toml"], "MAX_SAMPLES"),
    ("study-samples-digits", [*MCS, f"{IN}/study_samples_digits.toml"], "digits"),
    ("study-too-much-work", [*MCS, f"{IN}/study_too_much_work.toml"], "MAX_STUDY_STEPS"),
    ("study-seed", [*MCS, f"{IN}/study_seed.toml"], "seed"),
    ("study-t-final", [*MCS, f"{IN}/study_t_final.toml"], "t_final"),
    ("study-t-final-nan", [*MCS, f"{IN}/study_t_final_nan.toml"], "t_final"),
    ("study-period-zero", [*MCS, f"{IN}/study_period_zero.toml"], "period"),
    ("study-period-unstable", [*MCS, f"{IN}/study_period_unstable.toml"], "period"),
    ("study-period-both", [*MCS, f"{IN}/study_period_both.toml"], "not both"),
    ("study-dt", [*MCS, f"{IN}/study_dt.toml"], "divide"),
    ("study-antiwindup", [*MCS, f"{IN}/study_antiwindup.toml"], "antiwindup"),
    ("study-gains-two", [*MCS, f"{IN}/study_gains_two.toml"], "gains"),
    ("study-gains-str", [*MCS, f"{IN}/study_gains_str.toml"], "gains"),
    ("study-gains-negative", [*MCS, f"{IN}/study_gains_negative.toml"], "gains"),
    ("study-gains-zero", [*MCS, f"{IN}/study_gains_zero.toml"], "stabilise"),
    ("study-gains-huge", [*MCS, f"{IN}/study_gains_huge.toml"], "MAX_GAIN"),
    ("study-gains-inf", [*MCS, f"{IN}/study_gains_inf.toml"], "finite"),
    ("study-design", [*MCS, f"{IN}/study_design.toml"], "design"),
    ("study-kick-negative", [*MCS, f"{IN}/study_kick_negative.toml"], "kick"),
    ("study-kick-str", [*MCS, f"{IN}/study_kick_str.toml"], "kick"),
    ("study-x0", [*MCS, f"{IN}/study_x0.toml"], "x0"),
    ("study-x0-table", [*MCS, f"{IN}/study_x0_table.toml"], "x0"),
    ("study-vary-scalar", [*MCS, f"{IN}/study_vary_scalar.toml"], "vary"),
    ("study-vary-number", [*MCS, f"{IN}/study_vary_number.toml"], "spread"),
    ("study-vary-values-scalar", [*MCS, f"{IN}/study_vary_values_scalar.toml"], "list"),
    ("study-vary-values-empty", [*MCS, f"{IN}/study_vary_values_empty.toml"], "at least one"),
    ("study-vary-values-str", [*MCS, f"{IN}/study_vary_values_str.toml"], "real number"),
    ("study-vary-values-negative", [*MCS, f"{IN}/study_vary_values_negative.toml"], "mass must be > 0"),
    ("study-vary-values-nested", [*MCS, f"{IN}/study_vary_values_nested.toml"], "real number"),
    ("study-vary-zero-inertia", [*MCS, f"{IN}/study_vary_values_zero_inertia.toml"], "Ixx must be > 0"),
    ("study-vary-width-str", [*MCS, f"{IN}/study_vary_width_str.toml"], "width"),
    ("study-vary-width-negative", [*MCS, f"{IN}/study_vary_width_negative.toml"], "width"),
    ("study-vary-relative", [*MCS, f"{IN}/study_vary_relative.toml"], "relative"),
    ("study-vary-values-not-choice", [*MCS, f"{IN}/study_vary_values_not_choice.toml"], "choice"),
    ("study-vary-no-dist", [*MCS, f"{IN}/study_vary_no_dist.toml"], "dist"),
    ("study-vary-extra-key", [*MCS, f"{IN}/study_vary_extra_key.toml"], "unknown keys"),
    ("study-vary-unknown", [*MCS, f"{IN}/study_vary_unknown.toml"], "quantity"),
    ("study-vary-dist-list", [*MCS, f"{IN}/study_vary_dist_list.toml"], "distribution"),
    ("study-vary-spec-str", [*MCS, f"{IN}/study_vary_spec_str.toml"], "DIST:WIDTH"),
    ("study-vary-negative-gain", [*MCS, f"{IN}/study_vary_choice_negative_gain.toml"], "Kd must be >= 0"),
    ("study-success-scalar", [*MCS, f"{IN}/study_success_scalar.toml"], "success"),
    ("study-success-key", [*MCS, f"{IN}/study_success_key.toml"], "success"),
    ("study-success-tol", [*MCS, f"{IN}/study_success_tol.toml"], "settle_tol_deg"),
    ("study-success-saturation", [*MCS, f"{IN}/study_success_sat.toml"], "max_saturation"),
    ("study-success-by", [*MCS, f"{IN}/study_success_by.toml"], "settle_by"),
    # ---- margins: gains, sizes, the option to blame
    ("margins-gains-zero", [*MG, "--gains", "kp=0,ki=0,kd=0"], "stabilise"),
    ("margins-gains-huge", [*MG, "--gains", "kp=1e308,ki=1e308,kd=1e308"], "MAX_GAIN"),
    ("margins-gains-kd-huge", [*MG, "--kd", "1e7"], "MAX_GAIN"),
    ("margins-gains-negative", [*MG, "--gains", "kp=3,ki=5.5,kd=-1"], "kd must be >= 0"),
    ("margins-gains-ki-negative", [*MG, "--gains", "kp=3,ki=-5.5,kd=4"], "ki must be >= 0"),
    ("margins-kp-negative", [*MG, "--kp", "-1"], "kp must be >= 0"),
    ("margins-gains-unstable", [*MG, "--gains", "kp=0.1,ki=100,kd=4"], "stabilise"),
    ("margins-gains-too-fast", [*MG, "--gains", "kp=1e5,ki=1e5,kd=1e5"], "period"),
    ("margins-gains-nan", [*MG, "--gains", "kp=nan,ki=5.5,kd=4"], "finite"),
    ("margins-gains-inf", [*MG, "--gains", "kp=inf,ki=5.5,kd=4"], "finite"),
    ("margins-gains-missing", [*MG, "--gains", "kp=3,ki=5.5"], "missing kd"),
    ("margins-gains-bare", [*MG, "--gains", "4", "3", "5.5"], "named"),
    ("margins-gains-text", [*MG, "--gains", "kp=a,ki=5.5,kd=4"], "finite"),
    ("margins-period-0", [*MG, "--period", "0"], "> 0"),
    ("margins-period-long", [*MG, "--period", "1"], "period"),
    ("margins-delay-negative", [*MG, "--delay", "-1"], "--delay"),
    ("margins-delay-1e6", [*MG, "--delay", "1e6"], "MAX_DELAY_STEPS"),
    ("margins-delay-1.5", [*MG, "--delay", "1.5"], "MAX_DELAY_STEPS"),
    ("margins-validate-delay", [*MG, "--validate", "--delay", "0.2"], "MAX_VALIDATION_DELAY_STEPS"),
    ("margins-delay-fraction", [*MG, "--delay", "0.0000123"], "whole number"),
    ("margins-delay-nan", [*MG, "--delay", "nan"], "finite"),
    ("margins-motor-tau-tiny", [*MG, "--motor-tau", "1e-12"], "--motor-tau"),
    ("margins-motor-tau-tiny-with-delay", [*MG, "--motor-tau", "1e-12", "--delay", "0.01"], "--motor-tau"),
    ("margins-motor-tau-negative", [*MG, "--motor-tau", "-1"], "--motor-tau"),
    ("margins-motor-tau-inf", [*MG, "--motor-tau", "inf"], "finite"),
    ("margins-format", [*MG, "--format", "xml"], "invalid choice"),
    ("margins-out-folder", [*MG, "--out", f"{IN}/a_folder"], "not a regular file"),
    ("margins-out-device", [*MG, "--out", "/dev/null"], "not a regular file"),
    ("margins-params-not-utf8", [*MG, "--params", f"{IN}/params_bad_utf8.toml"], "UTF-8"),
    # ---- tune: sizes and constraints that cannot be met
    ("tune-scenarios-huge", [*TU, "--scenarios", "100000000"], "MAX_SCENARIOS"),
    ("tune-scenarios-2", [*TU, "--scenarios", "2"], "at least 3"),
    ("tune-scenarios-negative", [*TU, "--scenarios", "-1"], "integer"),
    ("tune-gain-margin-100", [*TU, "--min-gain-margin", "100"], "cannot be met"),
    ("tune-gain-margin-1e300", [*TU, "--min-gain-margin", "1e300"], "cannot be met"),
    ("tune-gain-margin-1", [*TU, "--min-gain-margin", "1"], "min_gain_margin"),
    ("tune-gain-margin-half", [*TU, "--min-gain-margin", "0.5"], "min_gain_margin"),
    ("tune-gain-margin-nan", [*TU, "--min-gain-margin", "nan"], "finite"),
    ("tune-max-ms-half", [*TU, "--max-ms", "0.5"], "max_ms"),
    ("tune-max-ms-1", [*TU, "--max-ms", "1"], "max_ms"),
    ("tune-disk-margin-2", [*TU, "--min-disk-margin", "2"], "min_disk_margin"),
    ("tune-disk-margin-3", [*TU, "--min-disk-margin", "3"], "min_disk_margin"),
    ("tune-ms-and-disk", [*TU, "--max-ms", "1.5", "--min-disk-margin", "0.5"], "not allowed"),
    ("tune-method", [*TU, "--method", "newton"], "invalid choice"),
    ("tune-seed", [*TU, "--seed", "-1"], "integer"),
    ("tune-format", [*TU, "--format", "yaml"], "invalid choice"),
    ("tune-out-file", ["tune", "--out", f"{IN}/a_file"], "not a folder"),
    ("tune-params-deep", [*TU, "--params", f"{IN}/params_deep.toml"], "deep"),
    # ---- report --tuned (gains files) and report's own options
    ("tuned-missing", [*RPT, f"{IN}/nope.json"], "cannot be read"),
    ("tuned-dev-zero", [*RPT, "/dev/zero"], "character device"),
    ("tuned-folder", [*RPT, f"{IN}/a_folder"], "folder"),
    ("tuned-not-utf8", [*RPT, f"{IN}/tuned_bad_utf8.json"], "UTF-8"),
    ("tuned-deep-array", [*RPT, f"{IN}/tuned_deep.json"], "deep"),
    ("tuned-deep-object", [*RPT, f"{IN}/tuned_deep_object.json"], "deep"),
    ("tuned-not-json", [*RPT, f"{IN}/tuned_not_json.json"], "JSON"),
    ("tuned-no-gains", [*RPT, f"{IN}/tuned_no_gains.json"], "needs"),
    ("tuned-gains-scalar", [*RPT, f"{IN}/tuned_gains_scalar.json"], "needs"),
    ("tuned-gains-list", [*RPT, f"{IN}/tuned_gains_list.json"], "needs"),
    ("tuned-top-list", [*RPT, f"{IN}/tuned_list.json"], "needs"),
    ("tuned-missing-key", [*RPT, f"{IN}/tuned_missing_key.json"], "keys"),
    ("tuned-str-gain", [*RPT, f"{IN}/tuned_str_gain.json"], "gains.kd"),
    ("tuned-negative", [*RPT, f"{IN}/tuned_negative.json"], "gains.kd"),
    ("tuned-huge", [*RPT, f"{IN}/tuned_huge.json"], "MAX_GAIN"),
    ("tuned-nan", [*RPT, f"{IN}/tuned_nan.json"], "finite"),
    ("tuned-bool", [*RPT, f"{IN}/tuned_bool.json"], "gains.kd"),
    ("tuned-axis-bad", [*RPT, f"{IN}/tuned_axis_bad.json"], "gains.pitch"),
    ("tuned-duplicate-key", [*RPT, f"{IN}/tuned_duplicate.json"], "twice"),
    ("tuned-digits", [*RPT, f"{IN}/tuned_digits.json"], "digits"),
    ("tuned-unstable", [*RPT, f"{IN}/tuned_unstable.json"], "stabilise"),
    ("tuned-axis-unstable", [*RPT, f"{IN}/tuned_axis_unstable.json"], "(pitch)"),
    ("report-gains-option", [*RP, "--gains", f"{IN}/tuned_no_gains.json"], "--tuned"),
    ("report-period-0", [*RP, "--period", "0"], "> 0"),
    ("report-period-long", [*RP, "--period", "1"], "period"),
    ("report-seed", [*RP, "--seed", "-1"], "integer"),
    ("report-backend", [*RP, "--backend", "fast"], "invalid choice"),
    ("report-out-file", ["report", "--out", f"{IN}/a_file"], "not a folder"),
    # ---- fmu
    ("fmu-step-0", [*FM, "--step", "0"], "> 0"),
    ("fmu-step-negative", [*FM, "--step", "-1"], "> 0"),
    ("fmu-step-nan", [*FM, "--step", "nan"], "finite"),
    ("fmu-step-tiny", [*FM, "--step", "1e-12"], "FMU_MIN_STEP"),
    ("fmu-step-huge", [*FM, "--step", "1e9"], "FMU_MAX_STEP"),
    ("fmu-kind", [*FM, "--kind", "both-ways"], "invalid choice"),
    ("fmu-out-missing", ["fmu"], "required"),
    ("fmu-out-folder", ["fmu", "--out", f"{IN}/a_folder"], "not a regular file"),
    ("fmu-params-layout-list", [*FM, "--params", f"{IN}/params_layout_list.toml"], "layout"),
    # ---- simulate
    ("sim-scenario", [*SM, "--scenario", "loop"], "invalid choice"),
    ("sim-seed", [*SM, "--seed", "-1"], "integer"),
    ("sim-t-final-0", [*SM, "--t-final", "0"], "> 0"),
    ("sim-t-final-nan", [*SM, "--t-final", "nan"], "finite"),
    ("sim-t-final-huge", [*SM, "--t-final", "1e9"], "steps"),
    ("sim-t-final-short", [*SM, "--t-final", "1e-4"], "periods"),
    ("sim-dt-divide", [*SM, "--dt", "0.003"], "divide"),
    ("sim-dt-0", [*SM, "--dt", "0"], "> 0"),
    ("sim-period-0", [*SM, "--period", "0"], "> 0"),
    ("sim-period-long", [*SM, "--period", "1", "--t-final", "20"], "period"),
    ("sim-controller-dt-0", [*SM, "--controller-dt", "0"], "> 0"),
    ("sim-gains-zero", [*SM, "--gains", "kp=0,ki=0,kd=0"], "stabilise"),
    ("sim-gains-pd-unstable", [*SM, "--gains", "kp=0,ki=0,kd=4"], "stabilise"),
    ("sim-gains-negative", [*SM, "--gains", "kp=3,ki=5.5,kd=-1"], "kd must be >= 0"),
    ("sim-gains-huge", [*SM, "--gains", "kp=1,ki=1,kd=1e308"], "MAX_GAIN"),
    ("sim-antiwindup", [*SM, "--antiwindup", "magic"], "invalid choice"),
    ("sim-backend", [*SM, "--backend", "gpu"], "invalid choice"),
    ("sim-fps-0", [*SM, "--fps", "0"], "> 0"),
    ("sim-out-file", ["simulate", "--out", f"{IN}/a_file"], "not a folder"),
    ("sim-params-unknown", [*SM, "--params", f"{IN}/params_unknown.toml"], "bogus"),
    # ---- simulate --controller cascade: options, gains and mission files
    ("sim-controller", [*SM, "--controller", "lqr"], "invalid choice"),
    ("sim-pid-cascade-file", [*SM, "--cascade", f"{IN}/cascade_unknown.toml"], "--cascade is an option of the cascade"),
    ("sim-pid-wind", [*SM, "--wind", "1,0,0"], "--wind is an option of the cascade"),
    ("sim-pid-hold", [*SM, "--controller", "pid", "--hold", "0,0,10"], "--hold is an option"),
    ("sim-cascade-scenario", [*SMC, "--scenario", "gust"], "--scenario is an option of --controller pid"),
    ("sim-cascade-gains", [*SMC, "--gains", "kp=3,ki=5,kd=4"], "option of --controller pid"),
    ("sim-cascade-compare", [*SMC, "--compare"], "--compare is an option of --controller pid"),
    ("sim-cascade-file-missing", [*SMC, "--cascade", f"{IN}/nope.toml"], "cannot be read"),
    ("sim-cascade-file-fifo", [*SMC, "--cascade", f"{IN}/fifo"], "FIFO"),
    ("sim-cascade-file-top-level", [*SMC, "--cascade", f"{IN}/cascade_top_level.toml"], "one [cascade] table"),
    ("sim-cascade-file-unknown", [*SMC, "--cascade", f"{IN}/cascade_unknown.toml"], "vel_q"),
    ("sim-cascade-file-pair-key", [*SMC, "--cascade", f"{IN}/cascade_pair_key.toml"], "zz"),
    ("sim-cascade-file-negative", [*SMC, "--cascade", f"{IN}/cascade_negative.toml"], "pos_p.xy"),
    ("sim-cascade-file-thrust", [*SMC, "--cascade", f"{IN}/cascade_thrust.toml"], "thrust_min"),
    ("sim-cascade-params-table", [*SMC, "--params", f"{IN}/params_cascade_bad.toml"], "vel_q"),
    ("info-params-cascade-table", [*INFO, f"{IN}/params_cascade.toml"], "no cascade"),
    ("sim-outer-ratio-0", [*SMC, "--outer-ratio", "0"], "integer >= 1"),
    ("sim-outer-ratio-huge", [*SMC, "--outer-ratio", "1000"], "at most"),
    ("sim-mission-missing", [*SMC, "--mission", f"{IN}/nope.toml"], "cannot be read"),
    ("sim-mission-one", [*SMC, "--mission", f"{IN}/mission_one.toml"], "at least 2"),
    ("sim-mission-no-speed", [*SMC, "--mission", f"{IN}/mission_no_speed.toml"], "speed"),
    ("sim-mission-position", [*SMC, "--mission", f"{IN}/mission_position.toml"], "position"),
    ("sim-trajectory-kind", [*SMC, "--trajectory", "spiral:radius=1,speed=1"], "figure8"),
    ("sim-trajectory-key", [*SMC, "--trajectory", "circle:radius=1,speed=1,size=2"], "unknown key"),
    ("sim-trajectory-twice", [*SMC, "--trajectory", "circle:radius=1,radius=2,speed=1"], "twice"),
    ("sim-trajectory-missing", [*SMC, "--trajectory", "figure8:size=2"], "missing key"),
    ("sim-trajectory-radius", [*SMC, "--trajectory", "circle:radius=-1,speed=1"], "radius"),
    ("sim-trajectory-nan", [*SMC, "--trajectory", "circle:radius=1,speed=nan"], "finite"),
    ("sim-trajectory-center", [*SMC, "--trajectory", "circle:radius=1,speed=1,center=0:0"], "X:Y:Z"),
    ("sim-trajectory-and-hold", [*SMC, "--trajectory", "circle:radius=1,speed=1", "--hold", "0,0,1"], "not allowed"),
    ("sim-trajectory-long", [*SMC, "--trajectory", "circle:radius=1e6,speed=1e-3"], "steps"),
    ("sim-hold-two", [*SMC, "--hold", "0,10"], "X,Y,Z"),
    ("sim-hold-inf", [*SMC, "--hold", "0,0,inf"], "finite"),
    ("sim-start-text", [*SMC, "--start", "a,b,c"], "not a number"),
    ("sim-wind-nan", [*SMC, "--wind", "nan,0,0"], "finite"),
    ("sim-gust-order", [*SMC, "--gust", "1,0,0,2,1"], "after"),
    ("sim-gust-four", [*SMC, "--gust", "1,0,0,2"], "T0,T1"),
    ("sim-payload-heavy", [*SMC, "--payload", "100"], "too heavy"),
    ("sim-payload-negative", [*SMC, "--payload", "-0.5"], "> 0"),
    ("sim-cascade-t-final-short", [*SMC, "--t-final", "1e-4"], "periods"),
    # ---- linearize
    ("lin-velocity-nan", [*LN, "--velocity", "nan", "0", "0"], "finite"),
    ("lin-velocity-two", [*LN, "--velocity", "1", "2"], "expected 3"),
    ("lin-yaw-inf", [*LN, "--yaw", "inf"], "finite"),
    ("lin-inputs", [*LN, "--inputs", "motors"], "invalid choice"),
    ("lin-outputs", [*LN, "--outputs", "some"], "invalid choice"),
    ("lin-format", [*LN, "--format", "xml"], "invalid choice"),
    ("lin-binary-stdout", [*LN, "--format", "npz"], "--out"),
    ("lin-out-folder", [*LN, "--out", f"{IN}/a_folder"], "not a regular file"),
    ("lin-params-mass", [*LN, "--params", f"{IN}/params_mass.toml"], "mass"),
    # ---- codegen
    ("codegen-rollout-negative", [*CG, "--rollout-steps", "-1"], "integer"),
    ("codegen-rollout-float", [*CG, "--rollout-steps", "1e9"], "integer"),
    ("codegen-out-file", [*CG, "--out", f"{IN}/a_file"], "not a folder"),
    ("codegen-cache-empty", [*CG, "--cache-dir", ""], "path"),
    ("codegen-params-digits", [*CG, "--params", f"{IN}/params_digits.toml"], "digits"),
    # ---- parameter files (the reader every file shares)
    ("params-missing", [*INFO, f"{IN}/nope.toml"], "cannot be read"),
    ("params-dev-zero", [*INFO, "/dev/zero"], "character device"),
    ("params-folder", [*INFO, f"{IN}/a_folder"], "folder"),
    ("params-not-utf8", [*INFO, f"{IN}/params_bad_utf8.toml"], "UTF-8"),
    ("params-deep", [*INFO, f"{IN}/params_deep.toml"], "deep"),
    ("params-layout-list", [*INFO, f"{IN}/params_layout_list.toml"], "layout"),
    ("params-not-toml", [*INFO, f"{IN}/params_not_toml.toml"], "TOML"),
    ("params-empty-path", [*INFO, ""], "path"),
    ("params-and-preset", ["info", "--preset", "gibiansky", "--params", f"{IN}/a_file"], "not allowed"),
    ("preset-unknown", ["info", "--preset", "nope"], "invalid choice"),
]


def _fill(argv: list[str], inputs: Path, out: Path) -> list[str]:
    return [a.replace(IN, str(inputs)).replace(OUT, str(out)) for a in argv]


def _one_error_line(err: str, word: str) -> None:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("symquad: error:"), err
    assert "Traceback" not in err
    assert word.lower() in lines[0].lower(), f"{word!r} not in {lines[0]!r}"


def test_the_table_is_large_and_unique():
    assert len(CASES) >= 150
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("argv, word", [pytest.param(a, w, id=i) for i, a, w in CASES])
def test_bad_invocation_is_one_line_exit_2_and_leaves_nothing(argv, word, inputs, tmp_path, capsys):
    out = tmp_path / "work"
    out.mkdir()
    before = sorted(p.name for p in inputs.iterdir())
    t0 = time.perf_counter()
    status = main(_fill(argv, inputs, out))
    elapsed = time.perf_counter() - t0
    captured = capsys.readouterr()
    assert status == 2, captured.err
    _one_error_line(captured.err, word)
    assert list(out.iterdir()) == []  # nothing left behind where the output would go
    assert sorted(p.name for p in inputs.iterdir()) == before  # nor beside the inputs
    assert elapsed < IN_PROCESS_BOUND


# ----- a handful as real processes, under a timeout ---------------------------------------------
SUBPROCESS_CASES = [
    ("fifo-study", [*MCS, f"{IN}/fifo"], "FIFO"),
    ("fifo-tuned", [*RPT, f"{IN}/fifo"], "FIFO"),
    ("fifo-params", [*INFO, f"{IN}/fifo"], "FIFO"),
    ("mc-samples-1e12-process", [*MC, "--samples", "1000000000000"], "MAX_SAMPLES"),
    ("margins-delay-1e6-process", [*MG, "--delay", "1e6"], "MAX_DELAY_STEPS"),
]


@pytest.mark.parametrize("argv, word", [pytest.param(a, w, id=i) for i, a, w in SUBPROCESS_CASES])
def test_bad_invocation_as_a_process(argv, word, inputs, tmp_path):
    out = tmp_path / "work"
    out.mkdir()
    r = subprocess.run(
        [sys.executable, "-m", "symquad", *_fill(argv, inputs, out)],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 2, r.stderr
    _one_error_line(r.stderr, word)
    assert list(out.iterdir()) == []


# ----- fuzz of the readers: nothing but ParameterError ---------------------------------------------
_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12,
)
_study_keys = st.sampled_from(
    ["samples", "seed", "t_final", "period", "dt", "antiwindup", "gains", "design", "kick", "x0", "vary", "success"]
)
_spreads = st.one_of(
    _values,
    st.sampled_from(["uniform:10%", "normal:1e-3", "choice:1,2", "choice:", "uniform", "x:y"]),
    st.fixed_dictionaries(
        {},
        optional={
            "dist": st.one_of(st.sampled_from(["uniform", "normal", "choice"]), _values),
            "width": _values,
            "relative": _values,
            "values": _values,
        },
    ),
)
_quantities = st.sampled_from(["mass", "Ixx", "k", "w_max", "wx0", "Ki", "Kd", "tau_dx", "bogus"])
_studies = st.one_of(
    st.dictionaries(_study_keys, _values, max_size=5),
    st.fixed_dictionaries(
        {"vary": st.dictionaries(_quantities, _spreads, max_size=3)},
        optional={"samples": _values, "success": st.one_of(_values, st.dictionaries(st.text(max_size=15), _values))},
    ),
)
_FUZZ = settings(
    derandomize=True, max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)


def _only_parameter_errors(call) -> None:
    with contextlib.suppress(ParameterError):  # anything else fails the test
        call()


@_FUZZ
@given(data=_studies)
def test_fuzz_study_from_dict_raises_only_parameter_error(data):
    _only_parameter_errors(lambda: study_from_dict(data))


@_FUZZ
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_fuzz_study_file_text_raises_only_parameter_error(text, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "study.toml"
    path.write_text(text, encoding="utf-8", errors="surrogateescape")
    _only_parameter_errors(lambda: load_study(path))


@_FUZZ
@given(raw=st.binary(max_size=120))
def test_fuzz_study_file_bytes_raises_only_parameter_error(raw, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "study.toml"
    path.write_bytes(b"[vary]\n" + raw)
    _only_parameter_errors(lambda: load_study(path))


def _toml_of(data: dict) -> str:
    """A TOML rendering of what a study may hold (strings, numbers, arrays, inline tables)."""

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if isinstance(v, float) and math.isnan(v):
                return "nan"
            if isinstance(v, float) and math.isinf(v):
                return "inf" if v > 0 else "-inf"
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v if x is not None) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items() if x is not None) + "}"
        return '""'

    return "".join(f"{json.dumps(k)} = {value(v)}\n" for k, v in data.items() if v is not None)


@_FUZZ
@given(data=_studies)
def test_fuzz_study_files_of_structures_raise_only_parameter_error(data, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "study.toml"
    path.write_text(_toml_of(data), encoding="utf-8", errors="surrogatepass")
    _only_parameter_errors(lambda: load_study(path))


_gain_sets = st.one_of(
    _values,
    st.fixed_dictionaries({}, optional={"kd": _values, "kp": _values, "ki": _values}),
)
_tuned = st.one_of(
    _values,
    st.fixed_dictionaries({"gains": _gain_sets}),
    st.fixed_dictionaries(
        {"gains": st.fixed_dictionaries({}, optional={"roll": _gain_sets, "pitch": _gain_sets, "yaw": _gain_sets})}
    ),
)


@_FUZZ
@given(data=_tuned)
def test_fuzz_tuned_files_raise_only_parameter_error(data, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "tuned.json"
    path.write_text(json.dumps(data), encoding="utf-8", errors="surrogatepass")
    _only_parameter_errors(lambda: load_tuned(path))


@_FUZZ
@given(raw=st.binary(max_size=120))
def test_fuzz_tuned_file_bytes_raise_only_parameter_error(raw, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "tuned.json"
    path.write_bytes(b'{"gains": ' + raw)
    _only_parameter_errors(lambda: load_tuned(path))


# ----- no finished study is lost -------------------------------------------------------------------
def _samples_and_summary(out: Path, samples: int) -> dict:
    with open(out / "samples.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == samples and [int(r["index"]) for r in rows] == list(range(samples))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples"] == samples
    return summary


def test_a_study_whose_worst_sample_needs_more_than_the_nominal_rotor_limit_is_kept(tmp_path, capsys):
    """``--vary k=normal:40%``: a weak rotor's hover needs more than the nominal w_max. The re-flight
    flies the sample as the batch did (the rotor limit clipped up to what the drawn plant needs), and
    whatever happens to the extras the samples and summary are on disk."""
    out = tmp_path / "mc"
    argv = ["montecarlo", "--vary", "k=normal:40%", "--samples", "12", "--t-final", "1", "--seed", "3"]
    status = main([*argv, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 0, err
    assert "Traceback" not in err and "error" not in err
    _samples_and_summary(out, 12)
    assert (out / "worst_flight.csv").exists()  # the re-flight works now


def test_figures_that_fail_are_one_warning_each_and_the_study_is_kept(tmp_path, capsys):
    """A name with mathtext, a gain of 1e308 and a kick of 1e308 deg/s: the study and summary are
    written, each figure is drawn or skipped with one warning line, and the run succeeds."""
    params = tmp_path / "quad.toml"
    params.write_text(params_to_toml(presets.gibiansky().replace(name=r"quad $\frac{a$ $x^2$ $\badcmd$")))
    study = tmp_path / "study.toml"
    study.write_text('samples = 6\nt_final = 1.0\nkick = 1e308\n[vary]\nKi = "choice:5.5,1e308"\n')
    out = tmp_path / "mc"
    status = main(["montecarlo", "--params", str(params), "--study", str(study), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 0, err
    assert "Traceback" not in err
    for line in err.splitlines():
        assert line.startswith("symquad: warning:") and "skipped" in line, line
    summary = _samples_and_summary(out, 6)
    assert summary["params"].startswith("quad $")
    assert (out / "metrics.png").exists() and (out / "outcomes.png").exists()  # drawn despite $ and 1e308


def test_a_figure_that_raises_is_skipped_with_one_warning(tmp_path, capsys, monkeypatch):
    """Whatever a figure raises, the study's samples and summary stay and the run succeeds."""
    import symquad.report.montecarlo_figures as figures

    def broken(result, *a, **k):
        raise ValueError("a figure that cannot be drawn")

    monkeypatch.setattr(figures, "metric_histograms", broken)
    out = tmp_path / "mc"
    status = main(["montecarlo", "--samples", "4", "--t-final", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 0, err
    assert err.splitlines() == ["symquad: warning: metrics.png skipped: a figure that cannot be drawn"]
    _samples_and_summary(out, 4)
    assert not (out / "metrics.png").exists() and (out / "outcomes.png").exists()


def test_a_failing_reflight_is_one_warning_and_the_study_is_kept(tmp_path, capsys, monkeypatch):
    import symquad.studies.montecarlo as mc

    def broken(*a, **k):
        raise RuntimeError("the re-flight went wrong")

    monkeypatch.setattr(mc, "resimulate", broken)
    out = tmp_path / "mc"
    status = main(["montecarlo", "--samples", "4", "--t-final", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 0, err
    (line,) = err.splitlines()
    assert line.startswith("symquad: warning: the re-flight of the worst sample") and "went wrong" in line
    _samples_and_summary(out, 4)
    assert not (out / "worst_flight.csv").exists() and not (out / "worst_flight.png").exists()


def test_an_interrupt_during_the_figures_keeps_the_finished_study(tmp_path, capsys, monkeypatch):
    """Ctrl-C after the flights, while the figures are drawn: exit 130, one line, and the samples and
    summary are in --out (the extras are what is lost, not the study)."""
    import symquad.report.montecarlo_figures as figures

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "save_study_figures", interrupted)
    out = tmp_path / "mc"
    status = main(["montecarlo", "--samples", "4", "--t-final", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 130
    (line,) = err.splitlines()
    assert line.startswith("symquad: interrupted: the study is kept")
    _samples_and_summary(out, 4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc"]  # no staging folder left
