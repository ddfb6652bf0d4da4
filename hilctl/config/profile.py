"""The profile tree: one frozen pydantic model per section, unknown keys rejected everywhere.

A profile says everything a deployment needs: the loop (``deployment``), the arm and its nominal
model, the desired trajectory, the link behind the wire (each kind owns its options model:
``hilctl_drivers.link``), the driver's supervision, the controller and Kalman filter (each kind
owns its model: ``hilctl.control.registry``), the host watchdogs (each check owns its options:
``hilctl.checks``), the recorder (``hilctl.recorder.options``),
realtime settings and, for simulations, the virtual arm (``sim``). Schema rules live here; the
paper's conditions, feasibility and bus load are checked by ``hilctl.config.validate``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from hilctl import checks
from hilctl.bounds import FiniteFloat, NonNegativeFinite
from hilctl.checks import WatchdogsFields
from hilctl.config.plant import SimConfig, TwoLinkModelConfig, steps_per_period
from hilctl.control import registry as controllers
from hilctl.control.model import TwoLinkParams
from hilctl.control.params import KalmanParams
from hilctl.control.registry import ControllerParams
from hilctl.control.trajectory import Sinusoid
from hilctl.recorder.options import RecorderOptions
from hilctl_drivers.echo import MAX_ECHO_AGE
from hilctl_drivers.link import LinkConfig, link_kind


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DeploymentConfig(_Section):
    """The loop: how fast and for how long (the clock follows from ``link.kind``)."""

    # names the run in logs and in ``hilctl status``
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", min_length=1, max_length=64)
    # control rate; every cycle reads, computes, checks and writes once
    rate_hz: FiniteFloat = Field(gt=0, le=10_000)
    # run length; the CLI's --duration overrides it; at least one cycle
    duration_s: FiniteFloat = Field(gt=0, le=7 * 24 * 3600)
    # after a fault: how long the host keeps listening so the log shows the drives reach safe-hold
    # and torque-off (the drives hold 0.5 s before torque-off)
    safe_listen_s: FiniteFloat = Field(0.6, ge=0, le=60)

    @model_validator(mode="after")
    def _at_least_one_cycle(self) -> DeploymentConfig:
        if round(self.duration_s * self.rate_hz) < 1:
            raise ValueError(
                f"duration_s: {self.duration_s:g} s is under one period at {self.rate_hz:g} Hz: "
                "the run would have no cycle"
            )
        return self

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


class JointConfig(_Section):
    """One joint: its drive's node id and the limits the host watchdogs enforce."""

    # label in logs and plots
    name: str = Field(min_length=1, max_length=32)
    # CAN node id of the joint's drive (the protocol has 1..7)
    node_id: int = Field(ge=1, le=7)
    # tau_N: no torque above this ever reaches the bus (final saturation)
    torque_limit_nm: FiniteFloat = Field(gt=0, le=327.67)  # the COMMAND frame carries int16 at 0.01 Nm
    # joint_limit check: lower position bound
    position_min_rad: FiniteFloat = Field(ge=-100, le=100)
    # joint_limit check: upper position bound
    position_max_rad: FiniteFloat = Field(ge=-100, le=100)
    # velocity_limit check: bound on the estimated joint speed
    velocity_limit_rad_s: FiniteFloat = Field(gt=0, le=1000)

    @model_validator(mode="after")
    def _ordered(self) -> JointConfig:
        if not self.position_min_rad < self.position_max_rad:
            raise ValueError(
                f"position_min_rad ({self.position_min_rad}) must be < position_max_rad ({self.position_max_rad})"
            )
        return self


class ArmConfig(_Section):
    """The arm: its joints (in bus order) and the nominal model the controller uses."""

    # one entry per joint, in the order of every per-joint list in the profile
    joints: tuple[JointConfig, ...] = Field(min_length=1, max_length=7)
    # nominal model (M, C, F, G); the controller's h-hat and validate's feasibility use it
    model: TwoLinkModelConfig = TwoLinkModelConfig()

    @model_validator(mode="after")
    def _consistent(self) -> ArmConfig:
        problems = []
        for attr in ("name", "node_id"):
            values = [getattr(j, attr) for j in self.joints]
            if len(set(values)) != len(values):
                problems.append(f"joints: {attr} must be unique, got {values}")
        if self.model.n_joints != len(self.joints):
            problems.append(
                f"model: a {self.model.kind} model has {self.model.n_joints} joints, "
                f"arm.joints lists {len(self.joints)}"
            )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @property
    def torque_limits_nm(self) -> tuple[FiniteFloat, ...]:
        return tuple(j.torque_limit_nm for j in self.joints)


class TrajectoryConfig(_Section):
    """q_d,i(t) = offset_i + amplitude_i sin(omega_i t + phase_i), one entry per joint."""

    # discriminator for future trajectory kinds
    kind: Literal["sinusoid"] = "sinusoid"
    # sine amplitude per joint
    amplitude_rad: tuple[FiniteFloat, ...] = Field(min_length=1, max_length=7)
    # angular frequency per joint
    omega_rad_s: tuple[NonNegativeFinite, ...] = Field(min_length=1, max_length=7)
    # phase per joint (pi/2 turns the sine into the paper's cosine)
    phase_rad: tuple[FiniteFloat, ...] = Field(min_length=1, max_length=7)
    # constant offset per joint
    offset_rad: tuple[FiniteFloat, ...] = Field(min_length=1, max_length=7)

    @model_validator(mode="after")
    def _same_length(self) -> TrajectoryConfig:
        lengths = {len(self.amplitude_rad), len(self.omega_rad_s), len(self.phase_rad), len(self.offset_rad)}
        if len(lengths) != 1:
            raise ValueError("amplitude_rad, omega_rad_s, phase_rad and offset_rad need one entry per joint")
        return self

    @property
    def n_joints(self) -> int:
        return len(self.amplitude_rad)

    def sinusoid(self) -> Sinusoid:
        return Sinusoid(self.amplitude_rad, self.omega_rad_s, self.phase_rad, self.offset_rad)


#: heartbeat silence is judged only over listening time: its timeout must span several cycles
HEARTBEAT_TIMEOUT_PERIODS = 3


class DriverConfig(_Section):
    """The driver's link supervision, whatever the link (the link kind picks the driver)."""

    # comm loss after this many SYNCs in a row that a joint did not answer at all
    feedback_timeout_cycles: int = Field(3, ge=1, le=100)
    # comm loss once a joint's newest data is this many commands (cycles) old; at most 31, the
    # oldest the 5-bit seq echo (protocol 2 on) can tell
    stale_feedback_cycles: int = Field(10, ge=1, le=MAX_ECHO_AGE)
    # a seq echo lagging the last command by more than this is a sequence gap
    max_seq_lag: int = Field(2, ge=0, le=7)
    # a drive whose HEARTBEAT is silent this long is reported lost
    heartbeat_timeout_s: FiniteFloat = Field(0.35, gt=0, le=60)

    @model_validator(mode="after")
    def _stale_after_silent(self) -> DriverConfig:
        if self.stale_feedback_cycles < self.feedback_timeout_cycles:
            raise ValueError(
                f"stale_feedback_cycles ({self.stale_feedback_cycles}) must be at least "
                f"feedback_timeout_cycles ({self.feedback_timeout_cycles})"
            )
        return self


if TYPE_CHECKING:
    WatchdogsConfig = WatchdogsFields
else:
    # one entry per registered check (``hilctl.checks``), field name = the check's key
    WatchdogsConfig = checks.section_model()


class RealtimeConfig(_Section):
    """Best-effort OS settings of the control process (warned about, not fatal, when refused)."""

    # run the loop under SCHED_FIFO (needs CAP_SYS_NICE)
    sched_fifo: bool = False
    # SCHED_FIFO priority
    priority: int = Field(80, ge=1, le=99)
    # lock all pages so page faults stay out of the loop (needs CAP_IPC_LOCK or a memlock limit)
    mlockall: bool = False
    # CPUs to pin the control process to; None leaves it to the OS
    cpu_affinity: tuple[Annotated[int, Field(ge=0, le=1023)], ...] | None = None
    # the loop thread's Linux timer slack (ns): how late a sleep may wake; the default 50 us
    # stretches the bus's 20 us receive polls to about 80 us. None leaves the OS default
    timer_slack_ns: int | None = Field(1, ge=1, le=10_000_000)
    # PM QoS CPU wake-up latency (us) held while the loop runs (/dev/cpu_dma_latency): 0 keeps idle
    # CPUs polling instead of halting, which a VM's halted vCPU pays 50-150 us to leave. None: no request
    cpu_latency_us: int | None = Field(None, ge=0, le=1_000_000)

    @field_validator("cpu_affinity")
    @classmethod
    def _unique(cls, v: tuple[int, ...] | None) -> tuple[int, ...] | None:
        if v is not None and (not v or len(set(v)) != len(v)):
            raise ValueError("cpu_affinity needs distinct CPU numbers (or null for no pinning)")
        return v


class Profile(_Section):
    """A whole deployment."""

    # one line for ``hilctl profiles``
    description: str = Field(min_length=1, max_length=300)
    deployment: DeploymentConfig
    arm: ArmConfig
    trajectory: TrajectoryConfig
    # what sits behind the bus: a real CAN bus, or the virtual arm in-process or in its own process
    link: LinkConfig
    driver: DriverConfig = DriverConfig()
    controller: ControllerParams
    filter: KalmanParams = KalmanParams()
    watchdogs: WatchdogsConfig = WatchdogsConfig()
    recorder: RecorderOptions = RecorderOptions()
    realtime: RealtimeConfig = RealtimeConfig()
    # present for simulations: the virtual arm behind the bus
    sim: SimConfig | None = None

    @model_validator(mode="after")
    def _cross_checks(self) -> Profile:
        n = len(self.arm.joints)
        problems: list[str] = []
        if self.trajectory.n_joints != n:
            problems.append(f"trajectory: has {self.trajectory.n_joints} entries per list, arm.joints lists {n}")
        for field in controllers.get(self.controller.kind).per_joint:
            values = getattr(self.controller, field)
            if len(values) != n:
                problems.append(f"controller.{field}: has {len(values)} entries, arm.joints lists {n}")
        if self.sim is not None and self.sim.q0_rad is not None and len(self.sim.q0_rad) != n:
            problems.append(f"sim.q0_rad: has {len(self.sim.q0_rad)} entries, arm.joints lists {n}")
        kind = self.link.kind
        if link_kind(kind).plant and self.sim is None:
            problems.append(f"sim: link.kind {kind} needs a sim section (the plant behind the bus)")
        if not link_kind(kind).plant and self.sim is not None:
            problems.append(f"sim: link.kind {kind} is a real arm; remove the sim section")
        if self.sim is not None and steps_per_period(self.deployment.period_s, self.sim.timestep_s) is None:
            problems.append(
                f"deployment.rate_hz: {self.deployment.rate_hz:g} Hz gives a period of "
                f"{self.deployment.period_s:g} s, not a whole number of the virtual arm's "
                f"{self.sim.timestep_s:g} s physics steps (sim.timestep_s)"
            )
        if self.sim is not None:
            nodes = {j.node_id for j in self.arm.joints}
            f = self.sim.faults
            for kind, items in (
                ("frames", f.frames),
                ("silent", f.silent),
                ("stuck_encoder", f.stuck_encoder),
                ("drive_faults", f.drive_faults),
                ("outliers", f.outliers),
            ):
                for i, item in enumerate(items):
                    node = getattr(item, "node", None)
                    if node is not None and node not in nodes:
                        problems.append(
                            f"sim.faults.{kind}.{i}.node: node {node} is not one of the arm's node ids {sorted(nodes)}"
                        )
        period_s = self.deployment.period_s
        if self.driver.heartbeat_timeout_s < HEARTBEAT_TIMEOUT_PERIODS * period_s:
            problems.append(
                f"driver.heartbeat_timeout_s: {self.driver.heartbeat_timeout_s:g} s is under "
                f"{HEARTBEAT_TIMEOUT_PERIODS} periods ({HEARTBEAT_TIMEOUT_PERIODS * period_s:g} s): "
                "the host could not tell a silent drive from its own cycle"
            )
        if problems:
            raise ValueError("\n".join(problems))
        return self

    @property
    def n_joints(self) -> int:
        return len(self.arm.joints)

    @property
    def lockstep(self) -> bool:
        """Simulated time: the in-process virtual arm is stepped by the loop's timer."""
        return link_kind(self.link.kind).simulated_time

    def nominal_params(self) -> TwoLinkParams:
        """The controller's model."""
        return self.arm.model.params()

    def true_params(self) -> TwoLinkParams:
        """The virtual arm's plant: (sim.true_model or arm.model) scaled by the sim's factors."""
        if self.sim is None:
            return self.nominal_params()
        return self.sim.plant_params(self.arm.model)


LOCKSTEP_OVERRIDES: tuple[str, ...] = ("link={kind: sim-in-process}",)
"""``--set`` overrides that turn a sim profile into its lock-step twin (the CLI's ``--lockstep``)."""
