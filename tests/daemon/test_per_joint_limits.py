"""Unequal torque limits stay per joint end to end: drives, log metadata, summary, validate, campaign metrics.

The arm's elbow is limited to 6 Nm, its shoulder to 40 Nm; the shoulder needs about 28 Nm in the
first second of the nominal case. Collapsed to the smallest limit, every drive would clamp at 6 Nm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hilctl.analysis.truth import with_truth
from hilctl.campaign.metrics import windowed
from hilctl.campaign.series import from_log
from hilctl.config.loader import load_profile
from hilctl.config.validate import validate
from hilctl.recorder.reader import read_log
from hilctl_drivers.codec import FEEDBACK_TORQUE_NM_PER_LSB

from .conftest import hilctl, summary_of

ELBOW_NM = 6.0
UNEQUAL = ("--set", f"arm.joints.1.torque_limit_nm={ELBOW_NM:g}")


def test_unequal_limits_end_to_end_in_lockstep(tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl("run", "sim-nominal", "--lockstep", "--duration", "1.5", "--json", "--out", str(tmp_path), *UNEQUAL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = summary_of(proc)
    assert s["torque_limit_nm"] == [40.0, ELBOW_NM]  # the contract key, one entry per joint
    applied = s["max_abs_applied_torque_nm"]
    assert applied[1] <= ELBOW_NM and applied[0] > 2 * ELBOW_NM
    assert s["time_at_limit_s"][0] == 0.0 and s["time_at_limit_s"][1] > 0.0

    log = with_truth(read_log(s["log"]))
    measured = np.abs(log.cycles["tau_meas"]).max(axis=0)  # what each emulated drive applied
    assert measured[1] <= ELBOW_NM + FEEDBACK_TORQUE_NM_PER_LSB / 2  # feedback rounds to its grid
    assert measured[0] > 2 * ELBOW_NM, "the shoulder's drive clamped at the elbow's limit"

    series = from_log(log, (40.0, ELBOW_NM))
    whole = windowed(series)["all"]
    assert whole["time_at_limit_s"][0] == 0.0 and whole["time_at_limit_s"][1] > 0.0


def test_validate_judges_each_joint_by_its_own_limit() -> None:
    report = validate(load_profile("sim-nominal", (f"arm.joints.1.torque_limit_nm={ELBOW_NM:g}",)))
    by_name = {m.name: m for m in report.margins}
    assert by_name["controller tau_n_nm <= joint 0 torque limit"].ok
    budget = by_name["controller tau_n_nm <= joint 1 torque limit"]
    assert not budget.ok and budget.bound == ELBOW_NM and budget.path == "arm.joints.1.torque_limit_nm"
    assert by_name["nominal torque along q_d, shoulder"].bound == 40.0
    assert by_name["nominal torque along q_d, elbow"].bound == ELBOW_NM
