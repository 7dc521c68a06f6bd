"""The batch driver with a drawn noise input: strict C, and the numpy twin's numbers."""

import subprocess
from string import Template

import casadi as ca
import numpy as np
import pytest

from symquad.codegen import batch_loop
from symquad.codegen._build import casadi_source
from symquad.codegen._templates import read_template
from symquad.codegen.driver_loop import renamed_step
from symquad.codegen.generate import resolve_compiler
from symquad.control.noise_stream import flight_noise, flight_seeds
from symquad.errors import ParameterError

STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
PRELUDE = '#define CASADI_SYMBOL_EXPORT __attribute__((visibility("default")))\n#include "toy.h"\n'


def _toy():
    """x+ = x + a n0 + n1 (a per sample, n drawn), observed by the sum of x^2."""
    x, a, nz, m, q, out = (
        ca.SX.sym("x"),
        ca.SX.sym("a"),
        ca.SX.sym("n", 2),
        ca.SX.sym("m"),
        ca.SX.sym("q"),
        ca.SX.sym("o"),
    )
    step = ca.Function("acc", [x, a, nz], [x + a * nz[0] + nz[1], x])
    mon = ca.Function("sumsq", [m, x, a, nz, out, q], [m + out**2])
    return step, mon


def test_the_noise_driver_compiles_with_all_warnings_as_errors(tmp_path):
    step, mon = _toy()
    name = "toy"
    _, h_text = casadi_source([renamed_step(step, name + "_step"), renamed_step(mon, name + "_mon")], name)
    values = dict(p=name, step=name + "_step", mon=name + "_mon", nin=3, nout=2, nx=1, nm=1, numel_out="1, 1")
    values.update(batch_loop._noise_values(name, 2, 2))
    values.update(batch_loop._table_values(None), **batch_loop._monitor_values(step, False))
    c_batch, h_batch = (Template(read_template(t)).substitute(values) for t in batch_loop.BATCH_TEMPLATES)
    assert "symquad_normal" in c_batch and "noise_stride" in h_batch
    (tmp_path / "toy.h").write_text(h_text + h_batch)
    (tmp_path / "driver.c").write_text(PRELUDE + c_batch)
    cc = resolve_compiler()[0]
    proc = subprocess.run([cc, *STRICT, "-fPIC", "-c", "driver.c"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    # without noise the driver has none of it
    plain = dict(values, **batch_loop._noise_values(name, None, 0))
    assert "symquad" not in Template(read_template("batch_loop.c.in")).substitute(plain).split("*/", 1)[1]


@pytest.mark.parametrize("threads", [1, 2])
def test_compiled_and_in_process_draw_the_numpy_stream(tmp_path, threads):
    step, mon = _toy()
    comp = batch_loop.compile_batch(step, mon, name="toy_noise", cache_dir=tmp_path, noise_input=2)
    vm = batch_loop.batch_in_process(step, mon, noise_input=2)
    n_s, n = 5, 40
    seeds = flight_seeds(3, n_s)
    par = np.array([[0.1, -0.2, 1.0 + s, 0.0, 0.0, 0.5] for s in range(n_s)])  # per sample: bias, white, walk
    a = np.arange(n_s, dtype=float)[:, None]
    jobs = [k.run(k.job(np.zeros((n_s, 1)), [a], [0.0], [0.0], n, seeds=seeds, noise=par), threads=threads, block=1)
            for k in (comp, vm)]  # fmt: skip
    for s in range(n_s):  # the flight written out: x+ = x + a n0 + n1 with the numpy stream
        e = flight_noise(int(seeds[s]), par[s], n + 1)
        x, m = 0.0, 0.0
        for k in range(n + 1):
            m = m + x**2
            if k < n:
                x = x + a[s, 0] * e[k, 0] + e[k, 1]
        for job in jobs:
            assert job.x_final[s, 0] == x and job.m_final[s, 0] == m


def test_noise_arguments_are_checked(tmp_path):
    step, mon = _toy()
    vm = batch_loop.batch_in_process(step, mon, noise_input=2)
    with pytest.raises(ParameterError, match="needs seeds and noise"):
        vm.job(np.zeros((2, 1)), [[1.0]], [0.0], [0.0], 3)
    with pytest.raises(ParameterError, match="without the drawn noise input 2"):
        vm.job(np.zeros((2, 1)), [[1.0], [0.0, 0.0]], [0.0], [0.0], 3, seeds=[1, 2], noise=np.zeros(6))
    with pytest.raises(ParameterError, match="noise must have shape"):
        vm.job(np.zeros((2, 1)), [[1.0]], [0.0], [0.0], 3, seeds=[1, 2], noise=np.zeros(4))
    plain = batch_loop.batch_in_process(step, mon)
    with pytest.raises(ParameterError, match="has none"):
        plain.job(np.zeros((2, 1)), [[1.0], [0.0, 0.0]], [0.0], [0.0], 3, seeds=[1, 2], noise=np.zeros(6))
    with pytest.raises(ParameterError, match="noise_input"):
        batch_loop.batch_in_process(step, mon, noise_input=0)
