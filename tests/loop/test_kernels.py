"""The one cache of prepared closed-loop code (symquad.loop.kernels) and the one builder of a period.

Cache hits are proved by a compiler wrapper that logs its calls (tests/compiler_log.py), not by
timing. The plain loop and the nominal actuator are checked bit for bit against flights recorded
from the code before the builders were merged (two builders then: ``closed_loop_functions`` and
``actuated_functions``), and to rounding against the independent numpy plant of
tests/reference_model.py driven by the recorded commands.
"""

import ast
import hashlib
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import reference_model as ref
from compiler_log import calls, logging_cc
from numpy.testing import assert_allclose

from symquad import build_model
from symquad.codegen.generate import CompileFallbackWarning
from symquad.control.pid import pid_controller
from symquad.errors import CodegenError, ParameterError
from symquad.loop import kernels
from symquad.loop.actuator import Actuator, ActuatorLayout
from symquad.loop.kernels import KernelKey, kernel_key, library_name, prepare
from symquad.model import presets
from symquad.sim.runner import closed_loop, simulate

P = presets.gibiansky()
MODEL = build_model(P)
ROOT = Path(__file__).resolve().parents[2] / "symquad"

#: sha256 of the states (201 x 12) then the rotor commands (201 x 4), float64 C order, of a 1 s
#: flight from x0 = _kick() with the paper's gains, recorded from the code before the merge
#: (casadi backend; the compiled backend gave the same bits), and the final roll..yaw rate.
RECORDED = {
    ("reset", 1): (
        "446eff6b975cdf174d624a233b456f112e68a39dd4da8d539f0f10b7429bf5b6",
        [0.3458305309659045, -0.178422290842362, 0.12258530193147638],
    ),
    ("back-calculation", 3): (
        "f5b033a6fee4f90a24374325fed9106d704762f0ce3aedfeacef9a89afd9d746",
        [0.24476212241934672, -0.11033267139134394, 0.09790154827521012],
    ),
}


def _kick():
    x0 = np.zeros(12)
    x0[2] = 10.0
    x0[9:12] = np.radians([120.0, -80.0, 40.0])
    return x0


def _digest(res) -> str:
    w = res.stack(["w1", "w2", "w3", "w4"])
    return hashlib.sha256(
        np.ascontiguousarray(res.states, float).tobytes() + np.ascontiguousarray(w).tobytes()
    ).hexdigest()


# ----- one builder ------------------------------------------------------------------------------
@pytest.mark.parametrize("antiwindup, n_sub", list(RECORDED))
def test_plain_loop_flies_the_recorded_flight_bit_for_bit(antiwindup, n_sub):
    ctl = pid_controller(P, antiwindup=antiwindup)
    res = simulate(MODEL, ctl, _kick(), 1.0, dt=ctl.period / n_sub, backend="casadi")
    digest, final_angles = RECORDED[(antiwindup, n_sub)]
    assert res.states.shape == (201, 12) and res.states[-1, 6:9].tolist() == final_angles
    assert _digest(res) == digest
    # and independently: the numpy plant of tests/reference_model.py under the recorded commands
    w = res.stack(["w1", "w2", "w3", "w4"])
    kw = ref.params_kwargs(P)
    x = res.states[0].copy()
    for k in range(len(w) - 1):
        for _ in range(n_sub):
            x = ref.rk4_step(lambda s, u=w[k]: ref.xdot(s, u, **kw), x, ctl.period / n_sub)
        assert_allclose(x, res.states[k + 1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("antiwindup, n_sub", list(RECORDED))
def test_nominal_actuator_through_the_one_builder_is_the_plain_loop(antiwindup, n_sub):
    ctl = pid_controller(P, antiwindup=antiwindup)
    res = simulate(MODEL, ctl, _kick(), 1.0, dt=ctl.period / n_sub, backend="casadi", actuator=Actuator())
    digest = RECORDED[(antiwindup, n_sub)][0]
    if n_sub == 1:  # one expression either way: the same bits
        assert _digest(res) == digest
    else:
        # The plain loop runs its substeps as a loop over a held command w, the actuator path
        # writes them out: there CasADi simplifies the rotors' (sqrt gamma)^2 to gamma, so the
        # two round differently (as before the builders were merged), by a few ulp.
        plain = simulate(MODEL, ctl, _kick(), 1.0, dt=ctl.period / n_sub, backend="casadi")
        assert _digest(plain) == digest and _digest(res) != digest
        assert_allclose(res.states, plain.states, rtol=0, atol=1e-13)


def _calls(name: str):
    """(module, enclosing function) of every use of ``name`` (a plain name or an attribute) in the package."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):  # any use of the name: a call, or picking the law to call
                    used = (
                        node.id
                        if isinstance(node, ast.Name)
                        else node.attr
                        if isinstance(node, ast.Attribute)
                        else None
                    )
                    if used == name:
                        out.append((path.relative_to(ROOT).as_posix(), fn.name))
    return sorted(set(out))


def test_there_is_one_writing_of_the_period():
    """The controller update, the hold and the RK4 substeps of a period are written in loop/step.py
    only: the control laws, the integrator step and the substep loop are used nowhere else
    (outside the model, the controllers and the code generator themselves)."""
    for law in ("control_law", "state_feedback_law", "cascade_law"):
        assert [c for c in _calls(law) if not c[0].startswith("control/")] == [("loop/step.py", "_command")]
    # linear/iosys.py samples the plant alone (rotor speeds held over a period) for python-control
    # users who close the loop themselves with interconnect; no controller update is written there.
    assert [c for c in _calls("rk4") if not c[0].startswith("model/")] == [
        ("linear/iosys.py", "_functions"),
        ("loop/step.py", "_substep_function"),
        ("loop/step.py", "period_map"),
    ]
    assert [c for c in _calls("sampled_step") if not c[0].startswith("codegen/")] == [
        ("loop/step.py", "closed_loop_functions")
    ]
    # the loops broken at a signal: the PID's and the cascade's (each linearises period_map, nothing else)
    assert [c for c in _calls("period_map") if c[0] != "loop/step.py"] == [
        ("analysis/cascade_margins.py", "_jacobians"),
        ("analysis/loop_breaking.py", "_jacobians"),
    ]
    assert [c for c in _calls("closed_loop_functions") if c[0].startswith(("sim/", "design/"))] == []


def test_moved_names_resolve_with_a_deprecation_warning():
    from symquad.loop import actuator, step

    for name in ("period_map", "actuated_functions"):
        with pytest.warns(DeprecationWarning, match=f"symquad.loop.step.{name}"):
            assert getattr(actuator, name) is getattr(step, name)
    with pytest.raises(AttributeError):
        actuator.no_such_name  # noqa: B018


# ----- one cache --------------------------------------------------------------------------------
def test_key_holds_the_resolved_compiler_and_flags_and_a_second_request_compiles_nothing(tmp_path, monkeypatch):
    other_dir = tmp_path / "other"
    other_dir.mkdir()
    cc, log = logging_cc(tmp_path)
    cc2, log2 = logging_cc(other_dir)  # both wrap the real compiler
    monkeypatch.setenv("CC", cc)
    cache = tmp_path / "cache"
    key = kernel_key("rollout", "none", 1, 10, backend="compiled", cache_dir=cache)
    assert key.compiler == (cc,) and key.cache_dir == str(cache.resolve())
    assert key == kernel_key("rollout", "none", 1, 10, backend="compiled", cache_dir=cache)
    before = kernels.cache_info()
    fns, used = prepare(key)
    assert used == "compiled" and calls(log) == 1
    again = prepare(kernel_key("rollout", "none", 1, 10, backend="compiled", cache_dir=cache))
    assert again[0] is fns and calls(log) == 1
    info = kernels.cache_info()
    assert (info.misses - before.misses, info.hits - before.hits) == (1, 1)
    # other flags: another key, another compile
    o1 = kernel_key("rollout", "none", 1, 10, backend="compiled", cache_dir=cache, flags=["-O1", "-fPIC", "-shared"])
    assert o1 != key and o1.flags == ("-O1", "-fPIC", "-shared")
    assert prepare(o1)[1] == "compiled" and calls(log) == 2
    # another compiler (the second wrapper, its own log): another key, another compile
    monkeypatch.setenv("CC", cc2)
    key2 = kernel_key("rollout", "none", 1, 10, backend="compiled", cache_dir=cache)
    assert key2 != key and key2.compiler == (cc2,)
    prepare(key2)
    assert calls(log2) == 1 and calls(log) == 2
    # the flights agree (the same code, compiled twice)
    x0, r, d = np.zeros(16), np.tile([0, 0, 0, 10.0], (10, 1)).T, np.zeros((6, 10))
    c = pid_controller(P).vector()
    a, b = (np.array(f["cl_rollout"](x0, r, d, MODEL.p0, c)[0]) for f in (fns, prepare(key2)[0]))
    assert np.array_equal(a, b)


def test_runner_batch_and_tuning_cost_share_the_one_cache(tmp_path, monkeypatch):
    from symquad.design.cost import tuning_cases, tuning_cost
    from symquad.sim.batch import simulate_batch

    cc, log = logging_cc(tmp_path)
    monkeypatch.setenv("CC", cc)
    cache = tmp_path / "cache"
    ctl = pid_controller(P, antiwindup="none")

    def new_keys(before):
        return [k for k in kernels.cached_keys() if k not in before]

    held = kernels.cached_keys()
    simulate(MODEL, ctl, _kick(), 0.2, cache_dir=cache)
    (rollout,) = new_keys(held)
    assert (rollout.what, rollout.antiwindup, rollout.chunk, rollout.compiler) == ("rollout", "none", 1000, (cc,))
    assert calls(log) == 1
    held = kernels.cached_keys()
    closed_loop(MODEL, ctl, cache_dir=cache)  # the same settings: the same entry, nothing compiled
    simulate_batch(MODEL, ctl, np.tile(_kick(), (2, 1)), 0.2, cache_dir=cache, threads=1)
    (batch,) = new_keys(held)
    assert (batch.what, batch.antiwindup, batch.n_substeps, batch.chunk) == ("batch", "none", 1, 1)
    assert calls(log) == 2
    held = kernels.cached_keys()
    cases = tuning_cases(P, n_kicks=1, t_final=0.2, step=False, torque=False)
    cost = tuning_cost(P, cases, shared=True, cache_dir=cache)
    (tuning,) = new_keys(held)
    assert tuning.what == "tuning" and tuning.seeds_shape[1] == 3 and cost.backend == "compiled"
    assert calls(log) == 3
    # a second round of everything: no new entry, no compile
    held = kernels.cached_keys()
    simulate(MODEL, ctl, _kick(), 0.2, cache_dir=cache)
    simulate_batch(MODEL, ctl, np.tile(_kick(), (2, 1)), 0.2, cache_dir=cache, threads=1)
    tuning_cost(P, cases, shared=True, cache_dir=cache)
    assert new_keys(held) == [] and calls(log) == 3
    assert {rollout.library, batch.library, tuning.library} == {
        "closed_loop_none_s1_n1000",
        "batch_none_s1",
        "tune_pid_none_g3_n100",
    }


def test_threads_asking_for_one_new_kernel_compile_it_once(tmp_path, monkeypatch):
    cc, log = logging_cc(tmp_path)
    monkeypatch.setenv("CC", cc)
    key = kernel_key("rollout", "reset", 2, 20, backend="compiled", cache_dir=tmp_path / "cache")
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda _: prepare(key), range(4)))
    assert calls(log) == 1 and all(g[0] is got[0][0] for g in got)


def test_library_names_follow_one_scheme():
    def name(*args, **kw):
        return library_name(kernel_key(*args, backend="casadi", **kw))

    assert name("rollout", "back-calculation", 3, 1000) == "closed_loop_back_calculation_s3_n1000"
    assert name("rollout", "none", 2, 1000, kind="state-feedback") == "closed_loop_sf_none_s2_n1000"
    layout = Actuator(delay_steps=7, motor_tau=0.01).layout(5)
    assert name("rollout", "reset", 5, 1000, layout=layout) == "closed_loop_reset_md3_s5_n1000"
    assert name("rollout", "reset", 1, 1000, layout=ActuatorLayout()) == "closed_loop_reset_plain_s1_n1000"
    assert name("batch", "clamp", 2) == "batch_clamp_s2"
    assert name("tuning", "none", 1, 100, kind="state-feedback", seeds=np.zeros((61, 9))) == "tune_sf_none_g9_n100"


def test_casadi_key_does_not_depend_on_the_compiler(tmp_path, monkeypatch):
    a = kernel_key("rollout", "reset", 1, 10, backend="casadi", cache_dir=tmp_path / "a")
    monkeypatch.setenv("CC", "no-such-compiler-here")
    b = kernel_key("rollout", "reset", 1, 10, backend="casadi", cache_dir=tmp_path / "b")
    assert a == b and a.compiler == () and a.cache_dir is None


def test_auto_falls_back_with_one_warning_that_says_why_and_compiled_raises(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-here")
    key = kernel_key("rollout", "clamp", 2, 10, backend="auto", cache_dir=tmp_path)
    assert key.compiler[0] == "<none>"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fns, used = prepare(key)
        assert prepare(key)[0] is fns  # the fallback is cached too: no second warning
    assert used == "casadi" and [w.category for w in caught] == [CompileFallbackWarning]
    msg = str(caught[0].message)
    assert msg.startswith("symquad: compiled backend unavailable") and "no-such-compiler-here" in msg
    assert fns["cl_rollout"].size_in("r") == (4, 10)  # the in-process mapaccum was built for it
    with pytest.raises(CodegenError, match="no-such-compiler-here"):
        prepare(kernel_key("rollout", "clamp", 2, 10, backend="compiled", cache_dir=tmp_path))


def test_cache_is_bounded_and_clear_empties_it(monkeypatch):
    monkeypatch.setattr(kernels, "MAXSIZE", 2)
    keys = [kernel_key("rollout", "none", 1, n, backend="casadi") for n in (3, 4, 5)]
    for k in keys:
        prepare(k)
    assert kernels.cached_keys()[-2:] == tuple(keys[1:]) and keys[0] not in kernels.cached_keys()
    assert len(kernels.cached_keys()) <= 2
    kernels.clear()
    assert kernels.cache_info() == (0, 0, 2, 0)


def test_bad_keys():
    with pytest.raises(ParameterError, match="what"):
        kernel_key("rollouts", "reset")
    with pytest.raises(ParameterError, match="antiwindup"):
        kernel_key("rollout", "sometimes")
    with pytest.raises(ParameterError, match="seeds"):
        kernel_key("tuning", "none")
    with pytest.raises(ParameterError, match="seeds"):
        kernel_key("batch", "none", seeds=np.eye(2))
    with pytest.raises(ParameterError, match="PID only"):
        kernel_key("rollout", "none", kind="state-feedback", layout=ActuatorLayout())
    with pytest.raises(ParameterError, match="builder"):
        prepare(kernel_key("batch", "none", backend="casadi"))
    with pytest.raises(ParameterError, match="KernelKey"):
        prepare(("rollout", "none"))
    assert isinstance(kernel_key("rollout", "none", backend="casadi"), KernelKey)


# ----- no private name crosses a module ----------------------------------------------------------
#: Private names still imported across modules outside this work's files (the report package's
#: figure helper): each must still be there, so that the list is emptied when it is made public.
KNOWN: set[tuple[str, str]] = {("report/montecarlo_figures.py", "_figure")}


def test_no_private_name_is_imported_across_modules():
    found = set()
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("symquad")):
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        found.add((path.relative_to(ROOT).as_posix(), alias.name))
    assert found == KNOWN
