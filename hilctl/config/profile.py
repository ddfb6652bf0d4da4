"""The profile tree: one frozen pydantic model per section, unknown keys rejected everywhere.

A profile says everything a deployment needs: the loop (``deployment``), the arm and its nominal
model, the desired trajectory, the CAN driver and bus, the controller and Kalman filter (models
owned by ``hilctl.control.params``), the host watchdogs, the recorder (``hilctl.recorder.options``),
realtime settings and, for simulations, the virtual arm (``sim``). Schema rules live here; the
paper's conditions, feasibility and bus load are checked by ``hilctl.config.validate``.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, field_validator, model_validator

from hilctl.bounds import FiniteFloat, NonNegativeFinite
from hilctl.config.plant import SimConfig, TwoLinkModelConfig, steps_per_period
from hilctl.control import registry as controllers
from hilctl.control.model import TwoLinkParams
from hilctl.control.params import KalmanParams
from hilctl.control.registry import ControllerParams
from hilctl.control.trajectory import Sinusoid
from hilctl.recorder.options import RecorderOptions
from hilctl_drivers.echo import MAX_ECHO_AGE
from hilctl_drivers.endpoints import check_endpoint
from hilctl_drivers.link import BUILTIN_LINKS

Policy = Literal["off", "warn", "clamp", "trip"]
"""off: not checked; warn: flag only; clamp: flag and limit the torque; trip: flag, latch, safe state."""
FlagPolicy = Literal["off", "warn", "trip"]
"""For checks where limiting the torque means nothing (tracking error, link, overruns, drive faults)."""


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


Endpoint = Annotated[str, Field(min_length=1)]


class ZenohTlsConfig(_Section):
    """The daemon's own mutual-TLS credentials for a gateway's bus (docs/safety.md: the bus and who drives the arm)."""

    # CA certificate (PEM) the gateway's certificate must chain to
    root_ca_certificate: str = Field(min_length=1)
    # the daemon's certificate (PEM), signed by that CA
    certificate: str = Field(min_length=1)
    # the daemon's private key (PEM); must not be readable by group or others
    private_key: str = Field(min_length=1)
    # common name of the gateway's certificate: the only identity whose feedback is accepted
    peer_common_name: str = Field("hilctl-drives", min_length=1, max_length=256)


def _check_tls_scheme(endpoints: tuple[str, ...], tls: bool) -> None:
    """A mutual-TLS bus uses only ``tls/`` endpoints, an unauthenticated one none."""
    for e in endpoints:
        if e.startswith("tls/") != tls:
            raise ValueError(f"{e!r}: " + ("give a tls/ endpoint" if tls else "tls/ endpoints need the tls section"))


class ZenohConfig(_Section):
    """Where the Zenoh CAN bus session listens and connects (multicast scouting is always off)."""

    # endpoints this side listens on (the virtual arm usually listens, the daemon connects)
    listen: tuple[Endpoint, ...] = ()
    # endpoints this side connects to; loopback by default
    connect: tuple[Endpoint, ...] = ("tcp/127.0.0.1:7447",)
    # mutual TLS + access control with these credentials; null: unauthenticated (anyone who
    # reaches the endpoints drives the arm)
    tls: ZenohTlsConfig | None = None

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(check_endpoint(e) for e in v)

    @model_validator(mode="after")
    def _tls_endpoints(self) -> ZenohConfig:
        _check_tls_scheme(self.listen + self.connect, self.tls is not None)
        return self


class BusConfig(_Section):
    """The python-can bus the driver opens."""

    # python-can interface: virtual (in-process), zenoh (across processes), socketcan (a real arm)
    interface: Literal["virtual", "zenoh", "socketcan", "socketcand"]
    # bus/channel name: "can0" for socketcan, any shared name for virtual and zenoh
    channel: str = Field("hil0", min_length=1, max_length=64)
    # nominal (arbitration) bit rate; classic CAN tops out at 1 Mbit/s
    bitrate: int = Field(1_000_000, ge=10_000, le=1_000_000)
    # CAN FD frames: refused until the broadcast COMMAND frame exists (docs/protocol.md)
    fd: bool = False
    # Zenoh session endpoints (interface zenoh only)
    zenoh: ZenohConfig = ZenohConfig()
    # socketcand daemon address (interface socketcand only)
    host: str = "127.0.0.1"
    # socketcand daemon port
    port: int = Field(29536, ge=1, le=65535)


#: heartbeat silence is judged only over listening time: its timeout must span several cycles
HEARTBEAT_TIMEOUT_PERIODS = 3


class DriverConfig(_Section):
    """The CAN arm driver and its link supervision (whatever the link)."""

    # driver kind; only the joint protocol over CAN exists
    kind: Literal["can"] = "can"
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


class CanLinkConfig(_Section):
    """A real arm (or a gateway to one) on a python-can bus."""

    kind: Literal["can"]
    # the bus under the driver
    bus: BusConfig


class SimInProcessLinkConfig(_Section):
    """The virtual arm in the daemon's process on a copy-free bus, stepped in lock-step (simulated time)."""

    kind: Literal["sim-in-process"]


_DIR_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")


class SimOwnProcessLinkConfig(_Section):
    """The virtual arm in its own process on its own clock, reached over a cross-process CAN bus."""

    kind: Literal["sim-own-process"]
    # unix: the kernel-socket virtual CAN bus (datagram sockets in a 0700 directory of the
    # deployment, sender credentials checked; tens of us a round trip). zenoh: the Zenoh CAN bus
    # with mutual TLS + ACL, the transport of a remote arm behind `hilctl gateway` (hundreds of us)
    bus: Literal["unix", "zenoh"] = "unix"
    # the bus's channel: the Zenoh key prefix, or the name of the unix bus's directory
    channel: str = Field("hil0", min_length=1, max_length=64)
    # zenoh only: tls/ endpoints the arm listens on (the daemon connects to the first); None: a
    # free loopback port chosen per deployment, so parallel deployments never meet. The bus is
    # always mutual TLS with a CA made for the deployment (hilctl_drivers.tls)
    listen: tuple[Endpoint, ...] | None = None

    @model_validator(mode="after")
    def _listen_is_zenoh(self) -> SimOwnProcessLinkConfig:
        if self.listen is not None and self.bus != "zenoh":
            raise ValueError(f"listen: endpoints are for bus zenoh; bus {self.bus} takes none (null)")
        if self.bus == "unix" and not _DIR_NAME.fullmatch(self.channel):
            raise ValueError(f"channel: {self.channel!r} must be a plain directory name for bus unix ([A-Za-z0-9_.-])")
        return self

    @field_validator("listen")
    @classmethod
    def _endpoints(cls, v: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if v is not None and not v:
            raise ValueError("give at least one endpoint, or null for a free loopback port")
        if v is None:
            return None
        checked = tuple(check_endpoint(e) for e in v)
        _check_tls_scheme(checked, tls=True)
        return checked


class PluginLinkConfig(_Section):
    """A link backend registered by another package (entry-point group ``hilctl.link``)."""

    # the backend's name in the entry-point group
    kind: str = Field(pattern=r"^[a-z0-9][a-z0-9_.-]*$", max_length=64)
    # the backend's own settings, passed through as they are
    options: dict[str, Any] = {}


BUILTIN_LINK_KINDS = tuple(BUILTIN_LINKS)  # the backends' table names them; each has its section above
SIM_LINK_KINDS = ("sim-in-process", "sim-own-process")


def _link_tag(value: Any) -> str:
    kind = value.get("kind") if isinstance(value, dict) else getattr(value, "kind", None)
    return kind if kind in BUILTIN_LINK_KINDS else "plugin"


LinkConfig = Annotated[
    Annotated[CanLinkConfig, Tag("can")]
    | Annotated[SimInProcessLinkConfig, Tag("sim-in-process")]
    | Annotated[SimOwnProcessLinkConfig, Tag("sim-own-process")]
    | Annotated[PluginLinkConfig, Tag("plugin")],
    Discriminator(_link_tag),
]
"""What sits behind the bus, picked by ``link.kind`` (``hilctl_drivers.link``)."""


class TorqueBoundCheck(_Section):
    """|tau_i| > tau_N (the final saturation to tau_N happens whatever the policy)."""

    # what a commanded torque above the joint's limit does
    policy: Policy = "clamp"


class TorqueSlewCheck(_Section):
    """|tau_i(k) - tau_i(k-1)| / T above a slew rate; clamp rate-limits the command."""

    # what a too-fast torque change does
    policy: Policy = "warn"
    # largest torque change per second
    torque_slew_nm_per_s: FiniteFloat = Field(20_000.0, gt=0)


class JointLimitCheck(_Section):
    """Measured q outside [position_min_rad - margin, position_max_rad + margin]; clamp drops outward torque."""

    # what a joint beyond its position limits does
    policy: Policy = "trip"
    # tolerance beyond the joint's limits before the check fires
    margin_rad: FiniteFloat = Field(0.0, ge=0, le=10)


class VelocityLimitCheck(_Section):
    """|qdot_est_i| > the joint's velocity_limit_rad_s; clamp drops torque along the motion."""

    # what an over-speed joint does
    policy: Policy = "warn"


class TrackingErrorCheck(_Section):
    """|e_i| = |q_i - q_d,i| above a bound: the controller has lost the reference."""

    # what a large tracking error does
    policy: FlagPolicy = "trip"
    # largest tolerated tracking error per joint
    tracking_error_rad: FiniteFloat = Field(1.0, gt=0, le=100)


class LinkLossCheck(_Section):
    """Comm loss, sequence gap or silent heartbeat reported by the driver's link supervision."""

    # what a link event does
    policy: FlagPolicy = "trip"


class OverrunCheck(_Section):
    """k loop overruns (deadline already passed) in a row."""

    # what k overruns in a row do
    policy: FlagPolicy = "warn"
    # how many consecutive overruns fire the check
    overrun_k_in_a_row: int = Field(5, ge=1, le=100_000)


class NonFiniteCheck(_Section):
    """NaN or inf in the state or the torque: always zero torque and trip."""

    # fixed: nothing sane can be sent after a NaN
    policy: Literal["trip"] = "trip"


class DriveFaultCheck(_Section):
    """A drive reported a fault (EMCY) or left the enabled state."""

    # what a drive fault does
    policy: FlagPolicy = "trip"


class ForeignCommanderCheck(_Section):
    """A COMMAND, SYNC, ESTOP or enable the host did not send: a second commander on the bus."""

    # what a foreign frame, a never-sent seq echo or an unasked re-enable does
    policy: FlagPolicy = "trip"


class WatchdogsConfig(_Section):
    """One entry per ``hilctl.checks.Check`` (field name = ``Check.key``)."""

    torque_bound: TorqueBoundCheck = TorqueBoundCheck()
    torque_slew: TorqueSlewCheck = TorqueSlewCheck()
    joint_limit: JointLimitCheck = JointLimitCheck()
    velocity_limit: VelocityLimitCheck = VelocityLimitCheck()
    tracking_error: TrackingErrorCheck = TrackingErrorCheck()
    link_loss: LinkLossCheck = LinkLossCheck()
    overrun: OverrunCheck = OverrunCheck()
    non_finite: NonFiniteCheck = NonFiniteCheck()
    drive_fault: DriveFaultCheck = DriveFaultCheck()
    foreign_commander: ForeignCommanderCheck = ForeignCommanderCheck()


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
        if kind in SIM_LINK_KINDS and self.sim is None:
            problems.append(f"sim: link.kind {kind} needs a sim section (the plant behind the bus)")
        if kind not in SIM_LINK_KINDS and self.sim is not None:
            problems.append(f"sim: link.kind {kind} is a real arm; remove the sim section")
        if isinstance(self.link, CanLinkConfig) and self.link.bus.fd:
            problems.append(
                "link.bus.fd: the broadcast CAN FD COMMAND frame is not implemented; "
                "use classic CAN (fd: false) at a rate the bus carries"
            )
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
        return self.link.kind == "sim-in-process"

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
