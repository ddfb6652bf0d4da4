"""``hilctl info``, ``compare`` and ``identify`` on real lock-step logs of the shipped sim profiles,
and ``/tf`` in those logs read back by rosbags and checked against the arm's kinematics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

from hilctl.analysis.identify import identify
from hilctl.cli import main
from hilctl.config.loader import load_profile, shipped_names
from hilctl.recorder.reader import read_log
from hilctl.recorder.tf import TF_RATE_HZ

SIM_PROFILES = [n for n in shipped_names() if n.startswith("sim-")]


#: the non-ideal case as written cannot track (validate says so): its run ends in a watchdog trip
FAULTING = {"sim-uncertain"}


def _run(profile: str, out: Path, duration: float, *overrides: str) -> Path:
    sets = [x for o in overrides for x in ("--set", o)]
    rc = main(["run", profile, "--lockstep", "--duration", str(duration), "--out", str(out), "--json", *sets])
    assert rc == (3 if profile in FAULTING and not overrides else 0)
    (log,) = out.glob("*.mcap")
    return log


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 2 s lock-step log of every shipped sim profile."""
    root = tmp_path_factory.mktemp("sims")
    return {name: _run(name, root / name, 2.0) for name in SIM_PROFILES}


@pytest.fixture(scope="module")
def fits(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Longer runs for the identification bounds: 5 s, with and without 1 mrad encoder noise."""
    root = tmp_path_factory.mktemp("fits")
    return {
        "sim-uncertain-mass": _run("sim-uncertain-mass", root / "m", 5.0),
        "sim-nominal": _run("sim-nominal", root / "n", 5.0),
        "noisy": _run("sim-uncertain-mass", root / "z", 5.0, "sim.sensor_noise.position_std_rad=0.001", "sim.seed=3"),
    }


@pytest.mark.parametrize("name", SIM_PROFILES)
def test_info_compare_identify_work_on_every_sim_profile(
    name: str, logs: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    log = logs[name]
    info = _json(capsys, ["info", str(log), "--json"])
    assert info["profile"] == name and len(info["profile_sha256"]) == 64
    assert info["cycles"] == info["channels"]["/hil/cycle"]["messages"] == len(read_log(log).cycles)
    assert info["channels"]["/tf"]["schema"] == "tf2_msgs/msg/TFMessage"
    assert info["exit"]["reason"] == "finished" and info["records_dropped"] == 0 and not info["recovered"]
    if name in FAULTING:
        assert info["faults"] and info["exit"]["final_state"] in ("fault", "safe")
    else:
        assert info["faults"] == [] and info["exit"]["final_state"] == "disabled"
    assert {"profile.yaml", "robot.urdf"} <= set(info["attachments"])
    assert main(["info", str(log)]) == 0
    assert "Channels:" in capsys.readouterr().out

    cmp = _json(capsys, ["compare", str(logs["sim-nominal"]), str(log), "--json", "--plots", str(tmp_path)])
    rows = {r["metric"]: r for r in cmp["metrics"]}
    assert rows["rmse_rad[shoulder]"]["ratios"][0] == 1.0
    assert all(Path(p).stat().st_size > 0 for p in cmp["plots"]) and len(cmp["plots"]) == 3
    assert ("deployment.name" in cmp["profile_diff"]) == (name != "sim-nominal")

    report = _json(capsys, ["identify", str(log), "--json", "--window", "0:"])
    assert set(report["physical"]) == {"m1_kg", "m2_kg", "viscous_nms"}
    assert report["condition_number"] > 1 and report["filter"]["causal"] is False


def test_info_of_a_cut_log_says_it_was_recovered(logs: dict[str, Path], tmp_path: Path) -> None:
    """A file cut short has no summary: info falls back to the recovering reader and says so."""
    data = logs["sim-nominal"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    from hilctl.analysis.info import log_info

    info = log_info(cut)
    assert info["recovered"] and "without a footer" in info["recovery"] and info["cycles"] < 2000


def test_compare_window_and_bad_window(logs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    a, b = str(logs["sim-nominal"]), str(logs["sim-pid"])
    cmp = _json(capsys, ["compare", a, b, "--window", "0.5:1", "--json"])
    assert cmp["window_s"] == [0.5, 1.0]
    assert "controller.kind" in cmp["profile_diff"]
    assert main(["compare", a, b, "--window", "2:1"]) == 1
    assert "--window" in capsys.readouterr().err


def test_identify_recovers_the_plant_masses_within_2_percent(fits: dict[str, Path]) -> None:
    heavy = identify(read_log(fits["sim-uncertain-mass"]))
    assert heavy["truth"]["m1_kg"] == pytest.approx(1.7 * 1.5) and heavy["truth"]["m2_kg"] == pytest.approx(3.0)
    for name in ("m1_kg", "m2_kg"):
        assert abs(heavy["error_pct"][name]) < 2.0, heavy["physical"]
    nominal = identify(read_log(fits["sim-nominal"]))
    assert nominal["physical"]["m1_kg"]["value"] == pytest.approx(1.7, rel=0.02)
    assert nominal["physical"]["m2_kg"]["value"] == pytest.approx(2.0, rel=0.02)
    assert nominal["physical"]["viscous_nms"]["value"] == pytest.approx(0.5, rel=0.1)
    assert heavy["warnings"] == [] and nominal["warnings"] == []


def test_identify_intervals_cover_the_truth_with_encoder_noise(fits: dict[str, Path]) -> None:
    report = identify(read_log(fits["noisy"]))
    truth = report["truth"]
    for name, est in report["physical"].items():
        lo, hi = est["ci95"]
        assert lo <= truth[name] <= hi, (name, est, truth[name])
    for name in ("g1", "g2", "viscous"):
        lo, hi = report["base"][name]["ci95"]
        assert lo <= truth[name] <= hi, (name, report["base"][name], truth[name])


def test_identify_warns_when_the_arm_holds_still(tmp_path: Path) -> None:
    """A trajectory with no motion excites no inertia: the estimates say so."""
    log = _run(
        "sim-nominal",
        tmp_path,
        2.5,
        "trajectory.amplitude_rad=[0.0, 0.0]",
        "sim.q0_rad=[0.0, 1.0]",
        "trajectory.offset_rad=[0.0, 1.0]",
    )
    report = identify(read_log(log))
    assert any(w.startswith("a is not excited") for w in report["warnings"]), report["warnings"]


def test_identify_out_is_an_arm_model_the_loader_accepts(
    fits: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "model.yaml"
    report = _json(capsys, ["identify", str(fits["sim-uncertain-mass"]), "--out", str(out), "--json"])
    section = yaml.safe_load(out.read_text())["arm"]["model"]
    profile = yaml.safe_load((Path(load_profile("sim-uncertain-mass").source_path)).read_text())
    profile.setdefault("arm", {})["model"] = section  # a profile that extends another holds only what differs
    path = tmp_path / "identified.yaml"
    path.write_text(yaml.safe_dump(profile))
    model = load_profile(str(path)).profile.arm.model
    assert model.m1_kg == pytest.approx(report["physical"]["m1_kg"]["value"])
    assert model.m2_kg == pytest.approx(2.0 * 1.5, rel=0.02)


def test_identify_refuses_a_log_too_short(logs: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", str(logs["sim-nominal"]), "--filter-window", "1.0"]) == 1
    assert "cycles" in capsys.readouterr().err


def _compose(chain: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Position of the last child frame's origin in the first parent frame."""
    pos, rot = np.zeros(3), Rotation.identity()
    for t, r in chain:
        pos = pos + rot.apply(t)
        rot = rot * Rotation.from_quat(r)
    return pos


def test_tf_moves_with_q_as_the_urdf_says(logs: dict[str, Path]) -> None:
    """/tf read back by rosbags: 50 Hz of log time, base_link -> link1 -> link2, and the elbow's
    origin where the two-link kinematics puts it for that cycle's q."""
    log = logs["sim-nominal"]
    cycles = read_log(log).cycles
    by_time = {int(t): q for t, q in zip(cycles["t_ns"], cycles["q"])}
    params = load_profile("sim-nominal").profile.arm.model
    tips = []
    with AnyReader([log]) as reader:
        conns = [c for c in reader.connections if c.topic == "/tf"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    duration = (cycles["t_ns"][-1] - cycles["t_ns"][0]) / 1e9
    assert abs(len(msgs) - duration * TF_RATE_HZ) <= 2
    for msg in msgs:
        names = [(tf.header.frame_id, tf.child_frame_id) for tf in msg.transforms]
        assert names == [("base_link", "link1"), ("link1", "link2")]
        stamp = msg.transforms[0].header.stamp
        q = by_time[stamp.sec * 1_000_000_000 + stamp.nanosec]
        chain = [
            (
                np.array([v.translation.x, v.translation.y, v.translation.z]),
                np.array([v.rotation.x, v.rotation.y, v.rotation.z, v.rotation.w]),
            )
            for v in (tf.transform for tf in msg.transforms)
        ]
        tip = _compose([*chain, (np.array([params.l2_m, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))])
        expected_x = params.l1_m * np.cos(q[0]) + params.l2_m * np.cos(q[0] + q[1])
        expected_z = params.l1_m * np.sin(q[0]) + params.l2_m * np.sin(q[0] + q[1])
        assert tip == pytest.approx([expected_x, 0.0, expected_z], abs=1e-9)
        tips.append(tip)
    assert np.ptp(np.array(tips)[:, 0]) > 0.05  # the arm moves


def test_tf_follows_urdf_origins_axes_and_prismatic_joints() -> None:
    """The forward kinematics against scipy's rotations for a URDF with turned origins, an oblique
    axis, a fixed and a prismatic joint."""
    from hilctl.recorder.tf import TfEncoder

    urdf = """<robot name="t">
      <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
        <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 1.1"/><axis xyz="0 0.6 0.8"/></joint>
      <joint name="fix" type="fixed"><parent link="b"/><child link="c"/><origin xyz="0 0 0.5"/></joint>
      <joint name="j2" type="prismatic"><parent link="c"/><child link="d"/>
        <origin xyz="1 0 0" rpy="0 0.5 0"/><axis xyz="1 0 0"/></joint>
    </robot>"""
    enc = TfEncoder(urdf, ["j2", "j1"])
    q = np.array([[0.25, 0.7], [-0.1, -1.3]])  # columns in the profile's order: j2, j1
    (t1, r1), (t2, r2), (t3, r3) = enc.transforms(q)
    origin = Rotation.from_euler("xyz", [0.3, -0.2, 1.1])
    for k in range(2):
        want = origin * Rotation.from_rotvec(np.array([0, 0.6, 0.8]) * q[k, 1])
        assert Rotation.from_quat(r1[k]).approx_equal(want, atol=1e-12)
        assert t1[k] == pytest.approx([0.1, 0.2, 0.3])
        assert t2[k] == pytest.approx([0, 0, 0.5]) and r2[k] == pytest.approx([0, 0, 0, 1])
        slide = Rotation.from_euler("xyz", [0, 0.5, 0]).apply([q[k, 0], 0, 0])
        assert t3[k] == pytest.approx(np.array([1.0, 0, 0]) + slide)
        assert Rotation.from_quat(r3[k]).approx_equal(Rotation.from_euler("xyz", [0, 0.5, 0]), atol=1e-12)
    payloads = enc.encode(np.array([1_000_000_123, 2_000_000_456]), q)
    assert len({len(p) for p in payloads}) == 1
    with pytest.raises(ValueError, match="j1"):
        TfEncoder(urdf, ["j2"])


def test_regressor_is_the_model_linear_in_its_parameters() -> None:
    """Y(q, qd, qdd) theta and T(l, g) (m1, m2, viscous) reproduce ``TwoLinkModel`` exactly."""
    from hilctl.analysis.identify import mass_map, physical_to_base, regressor
    from hilctl.control.model import TwoLinkModel, TwoLinkParams

    rng = np.random.default_rng(7)
    params = TwoLinkParams(2.1, 1.3, 0.37, 0.52, 9.81, 0.4)
    model = TwoLinkModel(params)
    q, qd, qdd = (rng.normal(size=(50, 2)) for _ in range(3))
    y = regressor(q, qd, qdd)
    theta = np.array(model.coefficients)
    for k in range(50):
        tau = model.M(q[k]) @ qdd[k] + model.C(q[k], qd[k]) @ qd[k] + model.F(qd[k]) + model.G(q[k])
        assert y[k] @ theta == pytest.approx(tau, abs=1e-12)
    mapped = mass_map(params.l1_m, params.l2_m, params.g_m_s2) @ [params.m1_kg, params.m2_kg, params.viscous_nms]
    assert mapped == pytest.approx(physical_to_base(2.1, 1.3, 0.37, 0.52, 0.4, 9.81))
