"""The quiet test fused with a control law: ``quiet_region`` as the compiled kernels test it, and
``check_quiet`` on the cycles it proves quiet, give bit for bit the verdicts of ``check`` alone."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from numba import njit

from hilctl.config.profile import WatchdogsConfig
from hilctl.control.base import RECORD_FIELDS
from hilctl.control.compiled import kernels as K
from hilctl.watchdogs import Verdict, Watchdogs
from hilctl_drivers.base import JointSample
from tests.watchdogs import scenario
from tests.watchdogs.test_golden import GOLDEN

Arr = npt.NDArray[np.float64]


@njit(cache=False)
def _kernel_quiet(q: Arr, qdot: Arr, e: Arr, tau: Arr, qz: Arr, prev: Arr) -> bool:
    """The kernels' own test (``_bound_cycle``), compiled, on inputs placed where a compute leaves them."""
    work = np.zeros((K.WORK_ROWS, q.shape[0]))
    work[K.W_XH + 1] = qdot
    work[K.W_E] = e
    at = np.full(len(RECORD_FIELDS), -1, np.int64)  # no record: the test alone
    return K._bound_cycle(q, work, tau, 0.0, np.zeros(0), at, qz, prev)  # type: ignore[no-any-return]


class FusedDogs:
    """``Watchdogs`` driven as the loop drives it: the kernel's test first, then check_quiet or check."""

    def __init__(self, cfg: WatchdogsConfig) -> None:
        self.dogs = Watchdogs(cfg, scenario.JOINTS, scenario.PERIOD_S)
        self.quiet_cycles = 0

    def check(
        self, q: Arr, tau_cmd: Arr, qdot_est: Arr, error: Arr, sample: JointSample, overruns_in_a_row: int
    ) -> Verdict:
        bounds, prev = self.dogs.quiet_region()
        if _kernel_quiet(q, qdot_est, error, tau_cmd, bounds, prev):
            self.quiet_cycles += 1
            return self.dogs.check_quiet(tau_cmd, sample=sample, overruns_in_a_row=overruns_in_a_row)
        return self.dogs.check(
            q=q, tau_cmd=tau_cmd, qdot_est=qdot_est, error=error, sample=sample, overruns_in_a_row=overruns_in_a_row
        )

    def __getattr__(self, name: str) -> Any:
        return getattr(self.dogs, name)


@pytest.mark.parametrize("policies", sorted(scenario.POLICIES))
def test_fused_quiet_test_gives_the_recorded_verdicts(policies: str) -> None:
    made: list[FusedDogs] = []

    def make(cfg: WatchdogsConfig) -> FusedDogs:
        made.append(FusedDogs(cfg))
        return made[-1]

    got = scenario.digest(scenario.trace(make, policies))
    assert got == GOLDEN[policies]
    assert made[0].quiet_cycles > scenario.CYCLES // 4  # the fast path ran, and often


def _dogs(**sections: dict[str, Any]) -> Watchdogs:
    return Watchdogs(WatchdogsConfig.model_validate(sections), scenario.JOINTS, scenario.PERIOD_S)


def test_quiet_region_lays_the_inputs_end_to_end_with_the_slew_only_when_bounded() -> None:
    n = len(scenario.JOINTS)
    with_slew, _ = _dogs(torque_slew={"policy": "warn", "torque_slew_nm_per_s": 1000.0}).quiet_region()
    without, _ = _dogs(torque_slew={"policy": "off"}).quiet_region()
    assert with_slew.shape == (2, 5 * n) and without.shape == (2, 4 * n)
    limits = [j.torque_limit_nm for j in scenario.JOINTS]
    assert without[1, 3 * n :].tolist() == limits and without[0, 3 * n :].tolist() == [-x for x in limits]
    assert with_slew[1, 4 * n :].tolist() == [1.0] * n  # 1000 Nm/s over 1 ms


def test_prev_is_the_last_verdicts_torque_through_quiet_cycles_trips_and_resets() -> None:
    dogs = _dogs(tracking_error={"policy": "trip", "tracking_error_rad": 0.5})
    _, prev = dogs.quiet_region()
    z = np.zeros(len(scenario.JOINTS))
    tau = np.array([1.0, -2.0, 3.0])
    v = dogs.check_quiet(tau)
    assert prev.tolist() == v.tau_nm.tolist() == tau.tolist() and v.tau_nm is not tau
    v = dogs.check(q=z, tau_cmd=tau * 100, qdot_est=z, error=z)  # saturated
    assert prev.tolist() == v.tau_nm.tolist() == [40.0, -10.0, 25.0]
    v = dogs.check(q=z, tau_cmd=tau, qdot_est=z, error=np.array([0.0, 0.9, 0.0]))
    assert v.tripped and prev.tolist() == [0.0] * 3
    assert dogs.check_quiet(tau).tau_nm.tolist() == [0.0] * 3  # a latched trip sends zero here too
    dogs.reset(np.array([0.5, 0.5, 0.5]))
    assert prev.tolist() == [0.5] * 3 and dogs.quiet_region()[1] is prev
