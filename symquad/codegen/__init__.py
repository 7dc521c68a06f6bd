"""Code generation: CasADi Functions as C, compiled into a cache, the generated driver loop, standalone export.

Modules
-------
generate
    ``model_functions``, ``generate_source``, ``compile_functions``, ``load_functions``: the
    model's Functions as C, compiled and cached, loaded back as ``casadi.external``.
driver_loop
    ``loop_function``, ``compile_loop``: a rollout compiled into symquad's own C driver loop
    (templates in ``templates/``, shipped as package data).
standalone
    ``export_standalone``: a folder of C with a Makefile and an example, needing only cc and libm.
controller_export
    ``export_controller``: the cascaded flight controller as such a folder, ``<name>_step`` with its
    memory explicit (templates ``templates/controller_*``).
fmu
    ``export_fmu``: the model as an FMI 2.0 FMU (Model Exchange and Co-Simulation), with exact
    directional derivatives; the FMI headers come from FMPy (``pip install ".[fmu]"`` in symquad's source folder).
_build
    The compiler, its flags, the content-keyed cache and atomic installation, and
    ``load_or_rebuild`` (a cached library that fails to load is rebuilt once) (private).
batch_loop
    ``compile_batch``, ``batch_in_process``: many independent rollouts of one step in one
    generated C driver (template ``templates/batch_loop.c.in``), observed as they go.
_templates
    ``read_template``: the C templates of ``templates/*.c.in`` (package data), read when code
    is generated, so their text is part of the cache key (private).
"""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        **dict.fromkeys(("model_functions", "generate_source", "compile_functions", "load_functions"), "generate"),
        **dict.fromkeys(("loop_function", "compile_loop", "LoopFunction", "CompiledLoop"), "driver_loop"),
        **dict.fromkeys(("export_standalone",), "standalone"),
        **dict.fromkeys(("export_controller",), "controller_export"),
        **dict.fromkeys(("export_fmu",), "fmu"),  # the FMU writer (xml, zip) is not needed to import symquad
    },
)
