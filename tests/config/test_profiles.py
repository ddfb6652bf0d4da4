"""Profiles: every shipped one loads and validates; bad files and bad overrides fail with
``FILE: field.path: reason`` lines and no traceback text; ``--set`` reaches any field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hilctl.config import LOCKSTEP_OVERRIDES, check_profile, list_profiles, load_profile, profile_yaml, validate
from hilctl.control.params import EsoRbfParams, PidParams
from hilctl.exceptions import ProfileError
from hilctl_drivers.busload import bus_load
from hilctl_drivers.can_link import CanLinkConfig
from hilctl_sim.links import SimOwnProcessLinkConfig

SHIPPED = [
    "kinova-gen2",
    "sim-nominal",
    "sim-nominal-paper",
    "sim-pid",
    "sim-pid-100hz",
    "sim-robust",
    "sim-uncertain",
    "sim-uncertain-mass",
    "sim-uncertain-paper",
]


def test_list_profiles_names_every_shipped_file_with_a_description() -> None:
    profiles = dict(list_profiles())
    assert sorted(profiles) == SHIPPED
    assert all(len(d) > 20 for d in profiles.values())


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_profile_loads_and_validates(name: str) -> None:
    loaded, report = check_profile(name)
    assert loaded.name == name and loaded.source_path.name == f"{name}.yaml"
    assert report.ok, report.format()
    assert report.margins and all(m.level == "warning" for m in report.margins if not m.ok)


@pytest.mark.parametrize("name", SHIPPED)
def test_resolved_yaml_loads_back_to_the_same_profile(name: str, tmp_path: Path) -> None:
    profile = load_profile(name).profile
    f = tmp_path / "resolved.yaml"
    f.write_text(profile_yaml(profile))
    assert load_profile(str(f)).profile == profile


def test_no_shipped_profile_enables_multicast_or_wildcard_binds() -> None:
    for name in SHIPPED:
        text = (Path(load_profile(name).source_path)).read_text()
        assert "multicast" not in text and "0.0.0.0" not in text and "[::]" not in text


def test_default_profile_is_the_papers_nominal_case() -> None:
    p = load_profile("sim-nominal").profile
    assert (p.deployment.rate_hz, p.lockstep, p.deployment.duration_s) == (1000, False, 20)
    assert p.controller.kind == "eso-rbf" and p.link.kind == "sim-own-process" and p.sim is not None
    assert isinstance(p.link, SimOwnProcessLinkConfig) and p.link.listen is None  # a free loopback port


def test_paper_cases_carry_the_papers_numbers() -> None:
    u = load_profile("sim-uncertain").profile
    assert u.sim is not None and (u.sim.mass_scale, u.sim.length_scale) == (1.5, 1.5)
    assert u.sim.disturbance is not None
    assert (u.sim.disturbance.mean_nm, u.sim.disturbance.variance_nm2, u.sim.disturbance.start_s) == (5, 5, 15)
    assert u.true_params().m1_kg == pytest.approx(2.55) and u.nominal_params().m1_kg == 1.7
    m = load_profile("sim-uncertain-mass").profile
    assert m.sim is not None and (m.sim.mass_scale, m.sim.length_scale) == (1.5, 1.0)
    e = load_profile("sim-pid-100hz").profile
    assert e.deployment.rate_hz == 100 and e.trajectory.offset_rad == (1.5, 0.0)
    assert isinstance(e.controller, PidParams) and (e.controller.kp, e.controller.ki, e.controller.kd) == (
        3.5,
        0.5,
        4.1,
    )
    assert e.filter.enabled and e.sim is not None and e.sim.sensor_noise.position_std_rad > 0
    k = load_profile("kinova-gen2").profile
    assert isinstance(k.link, CanLinkConfig) and k.sim is None
    assert k.link.bus.interface == "socketcan" and k.link.bus.channel == "can0"
    assert isinstance(k.controller, EsoRbfParams)
    assert (k.controller.K1, k.controller.K2, k.controller.alpha, k.controller.beta, k.controller.l) == (
        (2.0, 2.0),
        (6.0, 6.0),
        3,
        9,
        200,
    )


def test_known_paper_violations_are_warnings_not_errors() -> None:
    k = validate(load_profile("kinova-gen2"))
    assert k.ok and any("(33)" in w.message and w.path == "controller.alpha" for w in k.warnings)
    n = validate(load_profile("sim-nominal"))
    assert n.ok and any("(37)" in w.message for w in n.warnings)
    u = validate(load_profile("sim-uncertain"))
    assert u.ok and any("true-plant torque" in w.message for w in u.warnings)
    assert u.to_dict()["valid"] is True and "margins:" in u.format()


def write(tmp_path: Path, data: dict[str, object], name: str = "bad.yaml") -> str:
    f = tmp_path / name
    f.write_text(yaml.safe_dump(data))
    return str(f)


def base(name: str = "sim-nominal") -> dict[str, object]:
    data: dict[str, object] = yaml.safe_load(Path(load_profile(name).source_path).read_text())
    return data


def assert_profile_error(exc: ProfileError, *lines: str) -> None:
    text = str(exc)
    assert "Traceback" not in text
    for line in lines:
        assert line in text, text


def test_unknown_key_names_field_and_file(tmp_path: Path) -> None:
    data = base()
    data["deployment"]["rat_hz"] = 10  # type: ignore[index]
    path = write(tmp_path, data)
    with pytest.raises(ProfileError) as ei:
        load_profile(path)
    assert_profile_error(ei.value, f"{path}: deployment.rat_hz: unknown field")


def test_wrong_type_and_out_of_range_listed_together(tmp_path: Path) -> None:
    data = base()
    data["deployment"]["rate_hz"] = "fast"  # type: ignore[index]
    data["arm"]["joints"][1]["node_id"] = 9  # type: ignore[index]
    data["controller"]["alpha"] = -1  # type: ignore[index]
    path = write(tmp_path, data)
    with pytest.raises(ProfileError) as ei:
        load_profile(path)
    assert_profile_error(
        ei.value,
        f"{path}: deployment.rate_hz: Input should be a valid number",
        f"{path}: arm.joints.1.node_id: Input should be less than or equal to 7",
        f"{path}: controller.alpha: Input should be greater than 0",
    )  # no 'eso-rbf' tag
    assert str(ei.value).count("\n") == 2


def test_yaml_syntax_error_names_the_line(tmp_path: Path) -> None:
    f = tmp_path / "broken.yaml"
    f.write_text("deployment:\n  rate_hz: [1000\n")
    with pytest.raises(ProfileError, match=r"broken.yaml: line \d+ column \d+: invalid YAML"):
        load_profile(str(f))


def test_unknown_profile_name_lists_the_shipped_ones() -> None:
    with pytest.raises(ProfileError, match="sim-nominal"):
        load_profile("sim-nominall")


def test_cross_section_lengths_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ProfileError) as ei:
        load_profile("sim-nominal", ["controller.K1=[1.8, 1.8, 1.8]", "sim.q0_rad=[0.5]"])
    assert_profile_error(
        ei.value, "controller.K1: has 3 entries, arm.joints lists 2", "sim.q0_rad: has 1 entries, arm.joints lists 2"
    )


def test_set_overrides_reach_nested_fields_and_list_items() -> None:
    loaded = load_profile(
        "sim-nominal",
        [
            "deployment.rate_hz=500",
            "arm.joints.0.torque_limit_nm=30",
            "controller.K1=[2.0, 2.5]",
            "watchdogs.overrun.policy=trip",
            "sim.disturbance.mean_nm=1.0",
            "sim.disturbance.variance_nm2=2",
            "recorder.can=true",
        ],
    )
    p = loaded.profile
    assert p.deployment.rate_hz == 500 and p.arm.joints[0].torque_limit_nm == 30
    assert isinstance(p.controller, EsoRbfParams)
    assert p.controller.K1 == (2.0, 2.5) and p.watchdogs.overrun.policy == "trip" and p.recorder.can
    assert p.sim is not None and p.sim.disturbance is not None and p.sim.disturbance.mean_nm == 1.0
    assert loaded.overrides[0] == "deployment.rate_hz=500"


def test_lockstep_overrides_make_a_valid_lockstep_profile() -> None:
    p = load_profile("sim-nominal", LOCKSTEP_OVERRIDES).profile
    assert p.lockstep and p.link.kind == "sim-in-process" and p.sim is not None
    with pytest.raises(ProfileError, match="sim: link.kind can is a real arm"):
        load_profile("sim-nominal", ["link={kind: can, bus: {interface: socketcan}}"])
    with pytest.raises(ProfileError, match="sim: link.kind sim-in-process needs a sim section"):
        load_profile("kinova-gen2", LOCKSTEP_OVERRIDES)


def test_a_rate_that_is_not_whole_physics_steps_is_refused_naming_the_field() -> None:
    with pytest.raises(ProfileError, match=r"deployment.rate_hz: 2000 Hz .* physics steps \(sim.timestep_s\)"):
        load_profile("sim-nominal", (*LOCKSTEP_OVERRIDES, "deployment.rate_hz=2000"))


def test_can_fd_is_refused_until_the_broadcast_command_exists() -> None:
    with pytest.raises(ProfileError, match="link.bus.fd: the broadcast CAN FD COMMAND frame is not implemented"):
        load_profile("kinova-gen2", ["link.bus.fd=true"])


@pytest.mark.parametrize(
    "override, expected",
    [
        ("arm.joints.7.name=x", "--set arm.joints.7.name=x: arm.joints has 2 entries; index 7 is out of range"),
        ("deployment.rate_hz.x=1", "--set deployment.rate_hz.x=1: deployment.rate_hz is a value (1000)"),
        ("arm.joints.first=1", "--set arm.joints.first=1: arm.joints is a list; 'first' is not an index"),
        ("rate_hz", "--set rate_hz: expected key.path=value"),
        ("deployment.rate_hz=[1", "is not a YAML scalar or list"),
        ("deployment.rate_hz=-5", "deployment.rate_hz: Input should be greater than 0"),
        ("deploymnt.rate_hz=5", "deploymnt: unknown field"),
        ("deployment.rate_hz=2", "driver.heartbeat_timeout_s: 0.35 s is under 3 periods (1.5 s)"),
        (
            "driver.stale_feedback_cycles=4",
            "driver: stale_feedback_cycles (4) must be at least feedback_timeout_cycles (15)",
        ),
    ],
)
def test_bad_overrides_name_the_path(override: str, expected: str) -> None:
    with pytest.raises(ProfileError) as ei:
        load_profile("sim-nominal", [override])
    assert_profile_error(ei.value, expected)
    assert "sim-nominal.yaml" in str(ei.value)


def test_infeasible_gains_are_an_error_naming_the_field() -> None:
    # l = 5000 with one RK4 step per 1 ms cycle: |lambda| h = 5, beyond RK4's stability limit
    with pytest.raises(ProfileError) as ei:
        check_profile("sim-nominal", ("controller.l=5000", "controller.substeps=1"))
    assert_profile_error(ei.value, "sim-nominal.yaml: controller.substeps: ESO RK4 step |lambda| h fails")


def test_infeasible_trajectory_is_an_error() -> None:
    with pytest.raises(ProfileError) as ei:
        check_profile("sim-nominal", ("arm.joints.0.torque_limit_nm=15", "arm.joints.1.torque_limit_nm=15"))
    assert_profile_error(ei.value, "arm.joints.0.torque_limit_nm: nominal torque along q_d, shoulder fails")
    assert "joints.1" not in str(ei.value)  # the elbow needs 8.3 Nm: fine


def test_bus_that_cannot_carry_the_rate_is_an_error(tmp_path: Path) -> None:
    # two joints at 2 kHz on classic CAN: about 125 % of 1 Mbit/s
    data = base("sim-nominal")
    path = write(tmp_path, data, "fast.yaml")
    with pytest.raises(ProfileError) as ei:
        check_profile(path, ("deployment.rate_hz=2000", "sim.timestep_s=0.0005"))
    assert_profile_error(ei.value, f"{path}: deployment.rate_hz: bus load fails", "the bus cannot carry the rate")


def test_bus_load_figures() -> None:
    assert bus_load(2, 1000, 1_000_000, False) == pytest.approx(0.62, abs=0.02)  # DESIGN: about 62 %
    assert bus_load(7, 1000, 1_000_000, False) > 1.0  # classic CAN cannot carry 7 joints at 1 kHz
    assert bus_load(7, 100, 1_000_000, False) < 0.8
    assert bus_load(7, 1000, 1_000_000, True) < bus_load(7, 1000, 1_000_000, False)


def test_start_far_from_the_reference_with_a_tripping_check_is_an_error() -> None:
    with pytest.raises(ProfileError, match=r"sim.q0_rad.0: the initial tracking error 2 rad exceeds"):
        check_profile("sim-nominal", ("sim.q0_rad=[2.0, 1.0]",))


def test_fault_on_a_node_the_arm_lacks_is_an_error() -> None:
    with pytest.raises(ProfileError, match=r"sim.faults.silent.0.node: node 5 is not one of"):
        load_profile("sim-nominal", ["sim.faults.silent=[{node: 5, start_s: 1.0}]"])


def test_zenoh_multicast_and_wildcard_endpoints_are_refused() -> None:
    with pytest.raises(ProfileError, match="multicast"):
        load_profile("kinova-gen2", ["link.bus.interface=zenoh", "link.bus.zenoh.connect=[udp/224.0.0.224:7446]"])
    with pytest.raises(ProfileError, match="binds every interface"):
        load_profile("sim-nominal", ["link.listen=['tcp/[::]:7447']"])
