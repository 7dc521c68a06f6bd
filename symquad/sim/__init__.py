"""Flying the closed loop: the runner, results with units, response metrics, scenarios, many flights.

Modules
-------
runner
    ``closed_loop`` and ``simulate``: prepare the closed loop once and run it on a backend.
results
    ``SimResult``: the signals of one run with units; CSV with a sidecar JSON, npz.
outcomes
    The one vocabulary of flight outcomes (``OUTCOMES``) and the criterion deciding each (``classify``).
metrics
    Peak, settling time, overshoot and final value of a response.
scenarios
    The named, seeded experiments (kick, step, gust, mismatch, PD vs PID).
batch
    ``simulate_batch``: many flights in one compiled driver, metrics computed as they go.
"""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        **dict.fromkeys(("ClosedLoop", "closed_loop", "simulate"), "runner"),
        **dict.fromkeys(("SimResult", "load_result"), "results"),
        **dict.fromkeys(("OUTCOMES", "OUTCOME_CRITERIA", "classify"), "outcomes"),
        **dict.fromkeys(("ResponseSummary", "summarize_response"), "metrics"),
        **dict.fromkeys(
            ("SCENARIOS", "Scenario", "make_scenario", "run_scenario", "compare_pd_pid", "pd_offset"), "scenarios"
        ),
        **dict.fromkeys(("simulate_batch", "BatchResult"), "batch"),
    },
)
