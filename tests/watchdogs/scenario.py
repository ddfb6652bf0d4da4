"""A scripted fault scenario for the host watchdogs: every check fires, clamps and trips.

Four policy sets over three joints with unequal limits, inputs drawn from one seeded generator
(positions, speeds and errors near and past their bounds, torque jumps, link and drive events,
bad drive states, overruns, a NaN now and then), a reset a few cycles after each trip. ``trace``
returns every cycle's verdict in a JSON-ready form, so a rebuilt ``Watchdogs`` can be held to the
recorded trace of the one before it bit for bit (``golden_verdicts.json``).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from hilctl.config.profile import JointConfig, WatchdogsConfig
from hilctl_drivers.base import DriveState, JointSample
from hilctl_drivers.supervision import (
    CommandMismatch,
    CommLoss,
    CommRestored,
    DriveFault,
    FaultCleared,
    ForeignCommand,
    ForeignEnable,
    ForeignFrame,
    HeartbeatLost,
    ResetRefused,
    SeqGap,
)

PERIOD_S = 0.001
CYCLES = 600
JOINTS = tuple(
    JointConfig(
        name=f"j{i}",
        node_id=i + 1,
        torque_limit_nm=lim,
        position_min_rad=-lo,
        position_max_rad=hi,
        velocity_limit_rad_s=v,
    )
    for i, (lim, lo, hi, v) in enumerate(((40.0, 1.0, 1.5, 2.0), (10.0, 2.0, 1.0, 3.0), (25.0, 0.5, 0.5, 1.0)))
)
POLICIES: dict[str, dict[str, Any]] = {
    "trip": {
        "torque_bound": {"policy": "trip"},
        "torque_slew": {"policy": "trip", "torque_slew_nm_per_s": 9000.0},
        "joint_limit": {"policy": "trip", "margin_rad": 0.05},
        "velocity_limit": {"policy": "trip"},
        "tracking_error": {"policy": "trip", "tracking_error_rad": 0.4},
        "link_loss": {"policy": "trip"},
        "overrun": {"policy": "trip", "overrun_k_in_a_row": 4},
        "drive_fault": {"policy": "trip"},
        "foreign_commander": {"policy": "trip"},
    },
    "clamp": {
        "torque_bound": {"policy": "clamp"},
        "torque_slew": {"policy": "clamp", "torque_slew_nm_per_s": 6000.0},
        "joint_limit": {"policy": "clamp"},
        "velocity_limit": {"policy": "clamp"},
        "tracking_error": {"policy": "warn", "tracking_error_rad": 0.3},
        "link_loss": {"policy": "warn"},
        "overrun": {"policy": "warn", "overrun_k_in_a_row": 3},
        "drive_fault": {"policy": "warn"},
        "foreign_commander": {"policy": "warn"},
    },
    "warn": {
        key: {"policy": "warn"}
        for key in (
            "torque_bound",
            "torque_slew",
            "joint_limit",
            "velocity_limit",
            "tracking_error",
            "link_loss",
            "overrun",
            "drive_fault",
            "foreign_commander",
        )
    },
    "mixed": {
        "torque_bound": {"policy": "off"},
        "torque_slew": {"policy": "warn", "torque_slew_nm_per_s": 5000.0},
        "joint_limit": {"policy": "trip"},
        "velocity_limit": {"policy": "clamp"},
        "tracking_error": {"policy": "off"},
        "link_loss": {"policy": "trip"},
        "overrun": {"policy": "off"},
        "drive_fault": {"policy": "warn"},
        "foreign_commander": {"policy": "off"},
    },
}

_EVENTS: tuple[Callable[[int], object], ...] = (
    lambda n: CommLoss(node=n, missed_cycles=3, t_ns=1),
    lambda n: CommLoss(node=n, missed_cycles=11, t_ns=1, late=True),
    lambda n: CommRestored(node=n, t_ns=1),
    lambda n: SeqGap(node=n, lag=3, t_ns=1),
    lambda n: HeartbeatLost(node=n, silent_s=0.4, t_ns=1),
    lambda n: DriveFault(node=n, code=0x2310, name="overcurrent", state=DriveState.FAULT, fault_bits=2, t_ns=1),
    lambda n: FaultCleared(node=n, t_ns=1),
    lambda n: ForeignFrame(node=n, arbitration_id=0x200 + n, data_hex="00ff", t_ns=1),
    lambda n: ForeignFrame(node=0, arbitration_id=0x080, data_hex="07", t_ns=1),
    lambda n: ForeignCommand(node=n, seq_echo=5, last_seq=9, t_ns=1),
    lambda n: CommandMismatch(node=n, seq_echo=4, sent_nm=1.0, applied_nm=2.5, t_ns=1),
    lambda n: ResetRefused(node=n, state=DriveState.FAULT, t_ns=1),
    lambda n: ForeignEnable(node=n, t_ns=1),
)
_BAD = (DriveState.DISABLED, DriveState.FAULT, DriveState.SAFE_HOLD, DriveState.TORQUE_OFF)


class Inputs:
    """One cycle's arguments to ``Watchdogs.check``."""

    def __init__(self, rng: np.random.Generator, n: int, tau: list[float]) -> None:
        self.q = rng.uniform(-0.45, 0.45, n) * (1.0 + 3.0 * (rng.random() < 0.05))
        self.qdot = rng.normal(0.0, 0.25, n) * (1.0 + 4.0 * (rng.random() < 0.05))
        self.error = rng.normal(0.0, 0.08, n) * (1.0 + 5.0 * (rng.random() < 0.05))
        jump = 12.0 * (rng.random() < 0.05)
        self.tau = 0.9 * np.array(tau) + rng.normal(0.0, 1.0 + jump, n)
        if rng.random() < 0.01:
            getattr(self, ("q", "qdot", "error", "tau")[int(rng.integers(4))])[int(rng.integers(n))] = (
                np.nan if rng.random() < 0.5 else -np.inf
            )
        events: list[object] = []
        while rng.random() < 0.03:
            events.append(_EVENTS[int(rng.integers(len(_EVENTS)))](int(rng.integers(1, n + 2))))
        states = [DriveState.ENABLED] * n
        if rng.random() < 0.02:
            states[int(rng.integers(n))] = _BAD[int(rng.integers(len(_BAD)))]
        self.sample = JointSample(
            t_ns=0,
            seq=0,
            q_rad=self.q,
            qdot_rad_s=self.qdot,
            tau_nm=np.zeros(n),
            states=tuple(states),
            fresh=np.ones(n, dtype=bool),
            events=events,
        )
        self.overruns = int(rng.integers(0, 6)) if rng.random() < 0.05 else 0


def config(name: str) -> WatchdogsConfig:
    return WatchdogsConfig.model_validate(POLICIES[name])


def trace(make: Callable[[WatchdogsConfig], Any], name: str, seed: int = 17) -> list[Any]:
    """Every cycle's verdict of ``make(config(name))`` on the scripted inputs, JSON-ready."""
    dogs = make(config(name))
    rng = np.random.default_rng(seed)
    out: list[Any] = []
    tripped_for = 0
    tau = [0.0] * len(JOINTS)
    for _ in range(CYCLES):
        x = Inputs(rng, len(JOINTS), tau)
        tau = [min(max(t, -30.0), 30.0) if math.isfinite(t) else 0.0 for t in x.tau.tolist()]
        v = dogs.check(
            q=x.q, tau_cmd=x.tau, qdot_est=x.qdot, error=x.error, sample=x.sample, overruns_in_a_row=x.overruns
        )
        out.append(
            {
                "tau": [float(t).hex() for t in v.tau_nm],
                "flags": int(v.flags),
                "trip": None if v.trip is None else v.trip.to_dict(),
                "messages": {_key(k): m for k, m in sorted(v.messages.items(), key=lambda km: _key(km[0]))},
            }
        )
        tripped_for = tripped_for + 1 if v.tripped else 0
        if tripped_for == 3:
            dogs.reset(rng.uniform(-5, 5, len(JOINTS)))
            tripped_for = 0
    out.append({"counts": {_key(k): c for k, c in sorted(dogs.counts.items(), key=lambda kc: _key(kc[0]))}})
    return out


def _key(check: Any) -> str:
    return check if isinstance(check, str) else str(check.key)


def digest(cycles: list[Any]) -> dict[str, Any]:
    """A trace held short: its sha-256 (bit for bit), each check's firing count and every trip."""
    text = json.dumps(cycles, sort_keys=True, separators=(",", ":"))
    fired: dict[str, int] = {}
    for c in cycles[:-1]:
        for key in c["messages"]:
            fired[key] = fired.get(key, 0) + 1
    trips = [
        [i, c["trip"]["check"], c["trip"]["joint"]]
        for i, c in enumerate(cycles[:-1])
        if c["trip"] is not None and (i == 0 or cycles[i - 1]["trip"] != c["trip"])
    ]
    return {"sha256": hashlib.sha256(text.encode()).hexdigest(), "fired": dict(sorted(fired.items())), "trips": trips}


if __name__ == "__main__":  # re-record after a deliberate change of a verdict
    from hilctl.watchdogs import Watchdogs

    def _make(cfg: WatchdogsConfig) -> Watchdogs:
        return Watchdogs(cfg, JOINTS, PERIOD_S)

    print(json.dumps({name: digest(trace(_make, name)) for name in POLICIES}, indent=1, sort_keys=True))
