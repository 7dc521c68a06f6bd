"""Tests of symquad.codegen.controller_export: the cascade as standalone C, against symquad's own flights.

The exported C is compiled with ``-std=c99 -Wall -Wextra -pedantic -Werror`` (the Makefile's
warnings, and with the compiled backend's flags :data:`~symquad.codegen._build.DEFAULT_FLAGS` for
the ctypes library) and called along flights symquad flies: the runner's compiled cascade flight,
and a flight integrated here in Python with the controller's CasADi Function and the model's
derivative. The rotor commands and the memory must be the same bit for bit: the C evaluates the
same operations in the same IEEE double arithmetic (x86-64 has no fused multiply-add without
``-march``, and neither the Makefile nor the cache uses ``-ffast-math``), so any difference at all
is a bug in the wrapper (argument order, ``k``, the initial memory), not rounding.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from symquad import build_model
from symquad.cli.commands import main as cli_main
from symquad.codegen._build import DEFAULT_FLAGS, resolve_compiler
from symquad.codegen.controller_export import CONTROLLER_TEMPLATES, controller_law, export_controller, vector_units
from symquad.control.cascade import (
    CASCADE_SETPOINT_LAYOUT,
    CASCADE_STATE_LAYOUT,
    CASCADE_VECTOR_LAYOUT,
    cascade_controller,
    cascade_law,
)
from symquad.control.missions import Circle
from symquad.errors import CodegenError, ParameterError
from symquad.model import presets
from symquad.model.equations import STATE_LABELS

STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
NZ, NR, NK = len(CASCADE_STATE_LAYOUT), len(CASCADE_SETPOINT_LAYOUT), len(CASCADE_VECTOR_LAYOUT)
P = presets.gibiansky()


def _cc() -> str:
    try:
        return resolve_compiler()[0]
    except CodegenError as exc:  # pragma: no cover - every test machine has cc
        pytest.fail(f"no C compiler: {exc}")


class CController:
    """The exported controller loaded with ctypes (its library built here with the given flags)."""

    def __init__(self, folder: Path, name: str, flags=DEFAULT_FLAGS):
        lib = folder / f"lib{name}_ctypes.so"
        cmd = [_cc(), *STRICT, *[f for f in flags if f != "-shared"], "-shared", "-fPIC", f"{name}.c", "-o", lib.name]
        proc = subprocess.run([*cmd, "-lm"], cwd=folder, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        self.lib = ctypes.CDLL(str(lib))
        dp = ctypes.POINTER(ctypes.c_double)
        self.step_fn = getattr(self.lib, f"{name}_step")
        self.step_fn.argtypes = [dp] * 5
        self.step_fn.restype = ctypes.c_int
        self.init_fn = getattr(self.lib, f"{name}_init")
        self.init_fn.argtypes = [dp, dp]
        self.init_fn.restype = None
        self.k = np.ctypeslib.as_array((ctypes.c_double * NK).in_dll(self.lib, f"{name}_k"))

    @staticmethod
    def _ptr(a):
        return None if a is None else a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def init(self, estimate) -> np.ndarray:
        mem = np.full(NZ, np.nan)
        x = np.ascontiguousarray(estimate, dtype=float)
        self.init_fn(self._ptr(mem), self._ptr(x))
        return mem

    def step(self, estimate, setpoint, memory, rates=None) -> tuple[int, np.ndarray]:
        """Status and rotor commands; ``memory`` (float array) is advanced in place."""
        x = np.ascontiguousarray(estimate, dtype=float)
        r = np.ascontiguousarray(setpoint, dtype=float)
        w = np.ascontiguousarray(rates, dtype=float) if rates is not None else None
        u = np.full(4, np.nan)
        status = self.step_fn(self._ptr(x), self._ptr(w), self._ptr(r), self._ptr(memory), self._ptr(u))
        return status, u


def _law(ctl, x, z, r, rates=None) -> tuple[np.ndarray, np.ndarray]:
    """symquad's law in CasADi's virtual machine: the controller's Function, or, with ``rates``, the
    law written with a rates input (:func:`cascade_law`)."""
    if rates is None:
        out = ctl.function.call({"x": x, "z": z, "r": r, "k": ctl.vector()})
    else:
        xs, zs, rs, ks, ws = (ca.SX.sym(n, m) for n, m in (("x", 12), ("z", NZ), ("r", NR), ("k", NK), ("w", 3)))
        ex = cascade_law(xs, zs, rs, ks, rates=ws)
        fn = ca.Function(
            "with_rates", [xs, zs, rs, ks, ws], [ex["w"], ex["z_next"]], ["x", "z", "r", "k", "rates"], ["w", "z_next"]
        )
        out = fn.call({"x": x, "z": z, "r": r, "k": ctl.vector(), "rates": rates})
    return np.array(out["w"]).ravel(), np.array(out["z_next"]).ravel()


@pytest.fixture(scope="module")
def circle_ctl():
    """A cascade flying a circle, its outer loops every other period, one loop gain changed."""
    return cascade_controller(P, reference=Circle(radius=2.0, speed=1.5), outer_ratio=2, loop_gains={"vel_sp_x": 0.9})


@pytest.fixture(scope="module")
def exported(circle_ctl, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ctl") / "out"
    files = export_controller(circle_ctl, folder, name="quad_ctl", example_steps=25)
    return folder, files, CController(folder, "quad_ctl")


def test_make_is_available():
    assert shutil.which("make") is not None, "install make (e.g. apt-get install make) to test the C export"


def test_folder_builds_with_warnings_as_errors_and_the_example_matches_the_law(exported, circle_ctl):
    folder, files, _ = exported
    assert sorted(f.name for f in files) == ["Makefile", "README.md", "main.c", "quad_ctl.c", "quad_ctl.h"]
    assert "-Werror" in (folder / "Makefile").read_text()
    proc = subprocess.run(["make", "-C", str(folder), "run"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (folder / "libquad_ctl.a").is_file() and (folder / "example").is_file()
    rows = re.findall(r"^step (\d+) t (\S+) rotor_cmd (.+)$", proc.stdout, flags=re.M)
    assert [int(r[0]) for r in rows] == list(range(25))
    memory_line = re.search(r"^memory (.+)$", proc.stdout, flags=re.M)
    assert memory_line is not None
    # the example: a fixed estimate (the standalone export's disturbed hover), the reference's setpoints
    x0 = np.zeros(12)
    x0[2], x0[9:12] = 10.0, (0.2, -0.1, 0.05)
    times = np.arange(25) * circle_ctl.period
    setpoints = circle_ctl.setpoints(times, x0)
    z = circle_ctl.initial_memory(x0)
    for (_, _t, cmd), r in zip(rows, setpoints, strict=True):
        w, z = _law(circle_ctl, x0, z, r)
        np.testing.assert_array_equal(np.array(cmd.split(), dtype=float), w)  # %.17g reads back exactly
    np.testing.assert_array_equal(np.array(memory_line.group(1).split(), dtype=float), z)


def test_header_and_k_follow_the_layouts(exported, circle_ctl):
    folder, _, c = exported
    header = (folder / "quad_ctl.h").read_text()
    source = (folder / "quad_ctl.c").read_text()
    for size, n in (("NX", 12), ("NZ", NZ), ("NR", NR), ("NK", NK), ("NU", 4), ("NRATES", 3)):
        assert re.search(rf"^#define QUAD_CTL_{size} {n} ", header, flags=re.M), size
    for letter, labels in (
        ("X", STATE_LABELS),
        ("R", CASCADE_SETPOINT_LAYOUT.labels),
        ("Z", CASCADE_STATE_LAYOUT.labels),
        ("K", CASCADE_VECTOR_LAYOUT.labels),
    ):
        found = re.findall(rf"^#define QUAD_CTL_{letter}_(\w+) (\d+) /\* \[([^\]]*)\]", header, flags=re.M)
        assert [(lab, int(i)) for lab, i, _ in found] == [(lab.upper(), i) for i, lab in enumerate(labels)]
        assert all(unit and unit != "?" for _, _, unit in found), f"{letter}: every entry has a unit"
    units = dict(re.findall(r"^#define QUAD_CTL_(?:X|Z|R)_(\w+) \d+ /\* \[([^\]]*)\]", header, flags=re.M))
    assert units["VX"] == "m/s" and units["RATE_INT_X"] == "rad/s^2" and units["YAW_REF"] == "rad"
    assert float(re.search(r"#define QUAD_CTL_PERIOD (\S+)", header).group(1)) == circle_ctl.period
    # k: baked in exactly, one commented line per entry
    np.testing.assert_array_equal(c.k, circle_ctl.vector())
    entries = re.findall(r"^  (\S+?),? /\* \[(\d+)\] (\w+) \[", source, flags=re.M)
    assert [(int(i), lab) for _, i, lab in entries] == list(enumerate(CASCADE_VECTOR_LAYOUT.labels))
    assert c.k[CASCADE_VECTOR_LAYOUT.index("outer_ratio")] == 2.0
    assert c.k[CASCADE_VECTOR_LAYOUT.index("loop_gain_vel_sp_x")] == 0.9
    # the README lists every index
    readme = (folder / "README.md").read_text()
    for i, lab in enumerate(CASCADE_VECTOR_LAYOUT.labels):
        assert f"| {i} | `{lab}` |" in readme
    assert "quad_ctl_step(const double estimate[12]" in readme


def test_vector_units_name_every_entry():
    rows = vector_units()
    assert [r[0] for r in rows] == list(CASCADE_VECTOR_LAYOUT.labels)
    assert all(unit != "?" for _, unit, _ in rows)
    d = {lab: unit for lab, unit, _ in rows}
    assert (d["vel_i_xy"], d["rate_max_yaw"], d["Izz"], d["mix00"], d["alloc10"]) == (
        "1/s^2",
        "rad/s",
        "kg m^2",
        "rad^2/s^2/N",
        "N m s^2/rad^2",
    )


def test_init_is_initial_memory(exported, circle_ctl):
    _, _, c = exported
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = rng.normal(size=12)
        np.testing.assert_array_equal(c.init(x), circle_ctl.initial_memory(x))


@pytest.fixture(scope="module")
def runner_flight(circle_ctl, tmp_path_factory):
    from symquad.sim.runner import simulate

    x0 = np.zeros(12)
    x0[0:3] = (2.3, -0.2, 9.7)  # off the circle's start: every loop works
    x0[6:9] = (0.05, -0.04, 0.1)
    res = simulate(
        build_model(P),
        circle_ctl,
        x0,
        3.0,
        force=[0.3, -0.2, 0.1],
        backend="compiled",
        cache_dir=tmp_path_factory.mktemp("cache"),
    )
    assert res.status != "diverged"
    return res


def test_c_controller_along_the_runners_flight_bit_for_bit(exported, circle_ctl, runner_flight):
    _, _, c = exported
    res = runner_flight
    X = res.states
    R = res.stack(CASCADE_SETPOINT_LAYOUT.labels)
    Z = res.stack(CASCADE_STATE_LAYOUT.labels)
    W = res.rotor_speeds
    n = len(res.time) - 1  # the last sample's command is not held over a period
    assert n >= 500 and np.ptp(W[:n], axis=0).min() > 1.0  # a real flight, the commands move
    np.testing.assert_array_equal(c.init(X[0]), Z[0])
    mem = c.init(X[0])
    for i in range(n):
        np.testing.assert_array_equal(mem, Z[i], err_msg=f"memory at sample {i}")
        status, u = c.step(X[i], R[i], mem)  # mem becomes z_next
        assert status == 0
        np.testing.assert_array_equal(u, W[i], err_msg=f"rotor commands at sample {i}")
    # each sample on its own too: the memory symquad recorded in, the next one out
    for i in (0, 1, 2, 3, n // 2, n - 1):
        m = Z[i].copy()
        c.step(X[i], R[i], m)
        np.testing.assert_array_equal(m, Z[i + 1])


def test_c_controller_along_a_python_flight_with_filtered_rates(exported, circle_ctl):
    """A flight integrated here (the controller's Function, RK4 on the model's derivative), the rate
    loop reading a gyro with a bias and a first-order lag: C equals the law written with a rates input."""
    _, _, c = exported
    model = build_model(P)
    dt = circle_ctl.period
    x = np.zeros(12)
    x[0:3] = (1.5, 0.4, 10.3)
    x[9:12] = (0.3, -0.2, 0.1)
    z_py = circle_ctl.initial_memory(x)
    z_c = c.init(x)
    gyro = x[9:12].copy()
    bias = np.array([0.01, -0.02, 0.005])
    times = np.arange(300) * dt
    setpoints = circle_ctl.setpoints(times, x)
    cmds = []
    for r in setpoints:
        gyro = gyro + 0.5 * (x[9:12] + bias - gyro)
        w_py, z_py_next = _law(circle_ctl, x, z_py, r, rates=gyro)
        status, w_c = c.step(x, r, z_c, rates=gyro)
        assert status == 0
        np.testing.assert_array_equal(w_c, w_py)
        np.testing.assert_array_equal(z_c, z_py_next)
        z_py = z_py_next
        cmds.append(w_c)
        u = w_c
        k1 = model.rhs(x, u)
        k2 = model.rhs(x + dt / 2 * k1, u)
        k3 = model.rhs(x + dt / 2 * k2, u)
        k4 = model.rhs(x + dt * k3, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.ptp(np.array(cmds), axis=0).min() > 1.0
    assert np.linalg.norm(x[0:3] - setpoints[-1][0:3]) < 2.0  # it flew towards the circle
    # rates=NULL reads the estimate's rates: the controller's own Function
    m = circle_ctl.initial_memory(x)
    w_null = c.step(x, setpoints[0], m.copy())[1]
    np.testing.assert_array_equal(w_null, _law(circle_ctl, x, m, setpoints[0])[0])
    np.testing.assert_array_equal(w_null, c.step(x, setpoints[0], m.copy(), rates=x[9:12])[1])


def test_null_pointers_change_nothing(exported, circle_ctl):
    _, _, c = exported
    x = np.zeros(12)
    x[2] = 10
    mem = c.init(x)
    before = mem.copy()
    u = np.full(4, -1.0)
    p = c._ptr
    assert c.step_fn(p(x), None, None, p(mem), p(u)) == 2
    assert c.step_fn(None, None, p(circle_ctl.setpoints([0.0], x)[0]), p(mem), p(u)) == 2
    np.testing.assert_array_equal(mem, before)
    np.testing.assert_array_equal(u, -1.0)


def test_the_law_is_the_controllers_function_with_rates_apart(circle_ctl):
    law = controller_law(circle_ctl, "abc")
    assert law.name() == "abc_law" and law.name_in() == ["x", "rates", "z", "r", "k"]
    rng = np.random.default_rng(3)
    x = rng.normal(size=12) * 0.3 + np.r_[0, 0, 10, np.zeros(9)]
    z = circle_ctl.initial_memory(x)
    r = circle_ctl.setpoints([0.7], x)[0]
    out = law.call({"x": x, "rates": x[9:12], "z": z, "r": r, "k": circle_ctl.vector()})
    w, zn = _law(circle_ctl, x, z, r)
    np.testing.assert_array_equal(np.array(out["w"]).ravel(), w)
    np.testing.assert_array_equal(np.array(out["z_next"]).ravel(), zn)


def test_hostile_parameter_set_name_stays_in_comments(tmp_path):
    ctl = cascade_controller(P.replace(name="evil */ int pwned; /* `x` \\ line"))
    export_controller(ctl, tmp_path, example_steps=2)
    for f in ("symquad_controller.c", "symquad_controller.h", "main.c"):
        text = (tmp_path / f).read_text()
        assert "pwned" not in text or "evil ?? int pwned; ??" in text
        assert "*/ int pwned" not in text
    readme = (tmp_path / "README.md").read_text()
    assert "`evil ?? int pwned; ?? ?x? ? line`" in readme and "/* `x`" not in readme
    proc = subprocess.run(["make", "-C", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(
    "name", ["1abc", "a b", "x;int", "__x", "_x", "a__b", "main", "casadi_f0", "", "ctl\n", "n" * 49, 3, None]
)
def test_bad_names_are_refused(tmp_path, name):
    with pytest.raises(ParameterError, match="name must be a C identifier"):
        export_controller(cascade_controller(P), tmp_path / "o", name=name)
    assert not (tmp_path / "o").exists()


def test_bad_arguments_are_refused(tmp_path):
    ctl = cascade_controller(P)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ParameterError, match="out_dir .* is not a folder"):
        export_controller(ctl, tmp_path / "file")
    with pytest.raises(ParameterError, match="out_dir must be a non-empty path"):
        export_controller(ctl, "")
    with pytest.raises(ParameterError, match="out_dir must be a non-empty path"):
        export_controller(ctl, "a\x00b")
    (tmp_path / "link").symlink_to(tmp_path)
    with pytest.raises(ParameterError, match="symbolic link"):
        export_controller(ctl, tmp_path / "link")
    with pytest.raises(ParameterError, match="controller must be a CascadeController"):
        export_controller("cascade", tmp_path / "o")
    with pytest.raises(ParameterError, match="example_steps"):
        export_controller(ctl, tmp_path / "o", example_steps=0)
    with pytest.raises(ParameterError, match="example_state must have 12 entries"):
        export_controller(ctl, tmp_path / "o", example_state=[0, 0, 1])
    assert not (tmp_path / "o").exists()


# ----- the command line ------------------------------------------------------------------------
def test_cli_writes_the_controller_and_exits_0(tmp_path, capsys):
    gains = tmp_path / "gains.toml"
    gains.write_text("[cascade]\nvel_p = { z = 2.5 }\n")
    out = tmp_path / "ctl"
    argv = ["codegen", "--controller", "cascade", "--out", str(out), "--cascade", str(gains)]
    assert cli_main([*argv, "--outer-ratio", "3", "--name", "fc", "--period", "0.004", "--preset", "x450"]) == 0
    printed = capsys.readouterr().out
    assert f"wrote 5 files to {out}" in printed and "fc_step" in printed
    assert sorted(p.name for p in out.iterdir()) == [
        ".symquad-manifest.json",
        "Makefile",
        "README.md",
        "fc.c",
        "fc.h",
        "main.c",
    ]
    c = CController(out, "fc")
    expected = cascade_controller(presets.x450(), {"vel_p": {"z": 2.5}}, period=0.004, outer_ratio=3).vector()
    np.testing.assert_array_equal(c.k, expected)
    proc = subprocess.run(["make", "-C", str(out), "run"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    # a second run with another name: the folder holds only that run's files
    assert cli_main(["codegen", "--controller", "cascade", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"symquad_controller.c", "symquad_controller.h"} <= names and not {"fc.c", "fc.h"} & names


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--name", "bad name"], "--name must be a C identifier"),
        (["--bake-params"], "--bake-params is for the model"),
        (["--rollout-steps", "10"], "--rollout-steps is for the model"),
        (["--cascade", "missing.toml"], "cascade file"),
        (["--outer-ratio", "0"], "--outer-ratio"),
        (["--period", "-1"], "--period"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2_and_no_files(tmp_path, capsys, extra, message):
    out = tmp_path / "ctl"
    status = cli_main(["codegen", "--controller", "cascade", "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("symquad: error:") and message in err
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == []


def test_cli_controller_options_need_the_cascade(tmp_path, capsys):
    assert cli_main(["codegen", "--controller", "cascade"]) == 2
    assert "give --out DIR" in capsys.readouterr().err
    for extra in (["--name", "fc"], ["--period", "0.01"], ["--outer-ratio", "2"]):
        assert cli_main(["codegen", "--out", str(tmp_path / "m"), *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--controller cascade" in err
    assert not (tmp_path / "m").exists()


def test_every_controller_template_is_package_data():
    from symquad.codegen._templates import read_template, template_names

    folder = Path(__file__).resolve().parents[2] / "symquad" / "codegen" / "templates"
    for template in CONTROLLER_TEMPLATES.values():
        assert template in template_names()
        assert read_template(template) == (folder / template).read_text()
