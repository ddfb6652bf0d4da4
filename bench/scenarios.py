"""The issue's scenarios for every controller: prints the figures table of docs/control.md.

Run: python bench/scenarios.py [--duration S]   (takes about a minute per 30 s of simulated time)
"""

from __future__ import annotations

import argparse

from hilctl.config.plant import PAPER_TORQUE_NOISE as PAPER_NOISE
from hilctl.control.factory import build_controller
from hilctl.control.model import TwoLinkModel
from hilctl.control.params import (
    EsoRbfParams,
    KalmanParams,
    PidParams,
    RobustAdaptiveParams,
)
from hilctl.control.registry import ControllerParams
from hilctl.control.trajectory import Sinusoid
from hilctl_sim.closed_loop import Scenario, run_closed_loop

PAPER_REF = Sinusoid()
EXPERIMENT_REF = Sinusoid(phase_rad=(0.0, 0.0), offset_rad=(1.5, 0.0))
EXPERIMENT_ESO = {"K1": (2.0, 2.0), "K2": (6.0, 6.0), "beta": 9.0, "alpha": 3.0, "l": 200.0, "tau_n_nm": 10.0}


def scenarios(duration: float) -> list[tuple[str, Scenario, Sinusoid, float]]:
    """(name, scenario, reference, period) of the issue's list."""
    dist = PAPER_NOISE
    return [
        ("nominal", Scenario(duration_s=duration), PAPER_REF, 1e-3),
        (
            "non-ideal as written (m, l x1.5)",
            Scenario(duration_s=duration, mass_scale=1.5, length_scale=1.5, saturation_nm=40, disturbance=dist),
            PAPER_REF,
            1e-3,
        ),
        (
            "masses-only x1.5",
            Scenario(duration_s=duration, mass_scale=1.5, saturation_nm=40, disturbance=dist),
            PAPER_REF,
            1e-3,
        ),
        (
            "experiment 100 Hz, noise 1e-3 rad",
            Scenario(duration_s=duration, rate_hz=100, q0=(1.5, 0.0), sensor_noise_std_rad=1e-3, saturation_nm=40),
            EXPERIMENT_REF,
            1e-2,
        ),
    ]


def controllers(name: str) -> list[tuple[str, ControllerParams, KalmanParams]]:
    off, on = KalmanParams(enabled=False), KalmanParams()
    if name.startswith("experiment"):
        return [
            ("eso-rbf + KF (exp. gains)", EsoRbfParams(**EXPERIMENT_ESO), on),
            ("eso-rbf + KF (sim. gains, l=200)", EsoRbfParams(l=200.0), on),
            ("pid + KF + gravity", PidParams(), on),
            ("pid + KF, no gravity comp.", PidParams(gravity_compensation=False), on),
        ]
    b_f = 200.0 if "non-ideal" in name or "masses" in name else 50.0
    out: list[tuple[str, ControllerParams, KalmanParams]] = [
        ("eso-rbf", EsoRbfParams(b_f=b_f), off),
        ("robust-adaptive (stand-in)", RobustAdaptiveParams(b_f=b_f), off),
    ]
    if name == "nominal":
        out.insert(1, ("eso-rbf, x-hat(0)=0 (paper)", EsoRbfParams(observer_init="zero"), off))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    print(
        "| scenario | controller | RMS e after 2 s (rad) | max abs e (rad) | max abs tau cmd (Nm) "
        "| max abs tau applied (Nm) | time at limit | final NN norm | diverged |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, scen, ref, period in scenarios(args.duration):
        for cname, params, kal in controllers(name):
            ctrl = build_controller(params, TwoLinkModel(), ref, period, kal)
            res = run_closed_loop(ctrl, scen)
            m = res.metrics()

            def f(v: list[float], fmt: str = ".3g") -> str:
                return " / ".join(format(x, fmt) for x in v)

            print(
                f"| {name} | {cname} | {f(m.rmse_after_settle_rad)} | {f(m.max_abs_error_rad)} | "
                f"{f(m.max_abs_tau_cmd_nm)} | {f(m.max_abs_tau_applied_nm)} | "
                f"{f([100 * x for x in m.fraction_at_limit], '.1f')} % | {res.nn_norm[-1]:.3g} | "
                f"{m.diverged_at_s if m.diverged else 'no'} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
