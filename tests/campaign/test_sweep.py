"""The example campaign on a process pool and on a two-worker loopback Dask cluster: same table."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from hilctl.campaign.sweep import run_sweep
from hilctl.campaign.sweep_spec import SweepSpec, load_spec
from hilctl.exceptions import CampaignError

from .conftest import EXAMPLE_SWEEP


def test_a_spec_multiplies_grid_lists_random_draws_and_seeds() -> None:
    spec = SweepSpec.model_validate(
        {
            "name": "t",
            "profile": "sim-nominal",
            "grid": {"controller.alpha": [8, 11]},
            "lists": {"sim.mass_scale": [1.0, 1.5], "sim.length_scale": [1.0, 1.2]},
            "random": {"n": 3, "seed": 4, "params": {"controller.gamma": {"loguniform": [1, 100]}}},
            "seeds": [0, 1],
        }
    )
    combos = spec.combinations()
    assert len(combos) == 2 * 2 * 3
    assert combos == spec.combinations()  # the draws are seeded
    assert all(1 <= c["controller.gamma"] <= 100 for c in combos)
    assert {(c["sim.mass_scale"], c["sim.length_scale"]) for c in combos} == {(1.0, 1.0), (1.5, 1.2)}
    assert spec.overrides(combos[0], 1)[-1] == "sim.seed=1"


def test_a_bad_spec_names_the_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: b\nprofile: sim-nominal\nlists: {a.b: [1, 2], c.d: [1]}\n")
    with pytest.raises(CampaignError, match="equal lengths"):
        load_spec(bad)


def _table(path: Path) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = pq.read_table(path / "results.parquet").to_pylist()
    return rows


def test_pool_and_local_cluster_give_identical_tables_and_a_rerun_resumes(tmp_path: Path) -> None:
    spec = load_spec(EXAMPLE_SWEEP)
    pool = run_sweep(spec, tmp_path / "pool", jobs=2)
    assert (pool.ran, pool.reused, len(pool.rows)) == (8, 0, 8)
    rows = _table(tmp_path / "pool")
    assert all(r["exit_code"] == 0 and r["cycles"] == 2000 for r in rows)
    assert len({r["point"] for r in rows}) == 8
    assert (tmp_path / "pool" / "results.csv").is_file()
    assert any(p.suffix == ".png" for p in pool.files.values())
    # the physics shows: heavier arm and a pushing disturbance track worse than the nominal arm
    worst = {(r["sim.mass_scale"], r["sim.disturbance.mean_nm"]): r["steady_rmse_rad.max"] for r in rows}
    assert worst[(1.5, 5.0)] > worst[(1.0, 0.0)]

    cluster = run_sweep(spec, tmp_path / "cluster", cluster="local")
    assert cluster.ran == 8
    assert _table(tmp_path / "cluster") == rows  # deterministic lock-step: identical metrics

    again = subprocess.run(
        [sys.executable, "-m", "hilctl", "sweep", str(EXAMPLE_SWEEP), "--out", str(tmp_path / "pool"), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    outcome = json.loads(again.stdout)
    assert (outcome["ran"], outcome["reused"]) == (0, 8)
    assert _table(tmp_path / "pool") == rows
