"""Controller design: margin constraints, LQR, tuning on the nonlinear flight, designs compared.

Modules
-------
constraints
    Margin constraints of the sampled loops as CasADi expressions of the gains.
lqr
    LQR with integral action from the exact linearisation, and its input margins.
cost
    The tuning cost over seeded flights and its exact gradient in the gains.
tuning
    IPOPT under margin constraints; the finite-difference baseline.
compare
    The paper's PID, a tuned PID and LQR side by side.
noise_tuning
    Rotor-noise RMS through the Lyapunov solve as a CasADi function of gains and gyro cutoff; a bounded tuner.
cascade_tuning
    The cascade's outer loops (position, velocity) tuned on its exact linearisation under margins at their break points.
"""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        **dict.fromkeys(
            ("MarginBounds", "margin_constraints", "margin_values", "sampled_attitude_loops"), "constraints"
        ),
        **dict.fromkeys(("LQRDesign", "lqr_design", "input_margins", "bryson_weights"), "lqr"),
        **dict.fromkeys(("TuningCost", "tuning_cost", "tuning_cases"), "cost"),
        **dict.fromkeys(("tune", "TuningResult", "load_tuned"), "tuning"),
        **dict.fromkeys(("DesignComparison", "compare_designs"), "compare"),
        **dict.fromkeys(("NoiseRms", "noise_rms", "NoiseTuning", "tune_noise_bounded"), "noise_tuning"),
        **dict.fromkeys(("tune_cascade", "CascadeTuning", "CascadeBounds", "cascade_cost"), "cascade_tuning"),
    },
)
