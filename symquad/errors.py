"""Exception hierarchy of symquad.

Every error the package raises on purpose derives from :class:`SymquadError`, so the
command-line interface can turn it into one line on stderr and exit status 2.
"""

__all__ = ["SymquadError", "ParameterError", "TrimError", "CodegenError", "SimulationError"]


class SymquadError(Exception):
    """Base class of every error symquad raises on purpose."""


class ParameterError(SymquadError, ValueError):
    """A parameter has a value outside what is allowed.

    The message names the parameter, the value given and what is allowed.
    """


class TrimError(SymquadError):
    """No feasible operating point exists for the requested trim condition."""


class CodegenError(SymquadError):
    """Generating, compiling or loading C code failed."""


class SimulationError(SymquadError):
    """A simulation could not be set up or run."""
