"""The drives' firmware kernels against the protocol's Python codec, and compiled against interpreted.

The kernels (``hilctl_sim.firmware``) encode and decode frames themselves: every byte they write
must be what ``hilctl_drivers.codec`` writes, every COMMAND they accept or reject what its
``Decoder`` accepts or rejects. A lock-step run with the kernels interpreted (``NUMBA_DISABLE_JIT=1``,
the plain Python of their source) must give the records of the compiled run, value for value.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import can
import numpy as np

from hilctl.recorder.reader import read_log
from hilctl_drivers import codec
from hilctl_drivers.base import DriveState
from hilctl_drivers.unix_bus import pack
from hilctl_sim import firmware as fw
from hilctl_sim.drive import DriveBank, DriveConfig

NODES = (1, 2)


def _bank() -> DriveBank:
    return DriveBank(NODES, (DriveConfig(),) * 2, [np.random.default_rng(s) for s in range(2)])


def _out(bank: DriveBank) -> list[tuple[int, bytes]]:
    return [(m.arbitration_id, bytes(m.data)) for m in bank.take_out()]


def _handle(bank: DriveBank, msgs: list[can.Message], t_s: float = 0.0) -> None:
    q = np.zeros(len(NODES))
    n = bank.rows_in(msgs)
    assert fw.handle_frames(bank.rows, n, 0, t_s, q, q, q, bank.I, bank.F, False) == n
    assert bank.cnt[fw.CNT_STOP] == fw.STOP_DONE


def test_feedback_and_position_bytes_are_the_codecs() -> None:
    rng = np.random.default_rng(1)
    rows = np.zeros((2, fw.ROW), dtype=np.uint8)
    states = list(DriveState)
    for _ in range(3000):
        node, echo = int(rng.integers(1, 8)), int(rng.integers(0, 32))
        state = states[int(rng.integers(len(states)))]
        q = float(rng.uniform(-100.0, 100.0)) if rng.random() < 0.9 else float(rng.normal(0.0, 1e-5))
        qd = float(rng.uniform(-codec.VELOCITY_LIMIT_RAD_S, codec.VELOCITY_LIMIT_RAD_S))
        tau = float(rng.uniform(-327.0, 327.0))
        fw._feedback(rows, 0, node, int(state), echo, q, qd, tau)
        fw._position(rows, 1, node, q)
        assert rows[0, fw.DATA :].tobytes() == codec.Feedback(node, state, echo, q, qd, tau).encode()
        assert rows[1, fw.DATA :].tobytes() == codec.Position(node, q).encode()
        msgs = [codec.message(codec.Feedback(node, state, echo, q, qd, tau)), codec.message(codec.Position(node, q))]
        assert rows.tobytes() == pack(msgs)  # struct can_frame, as the kernel-socket bus sends them


def test_status_heartbeat_and_emcy_bytes_are_the_codecs() -> None:
    bank = _bank()
    q = np.zeros(2)
    fw.step_torques(0.0, q, bank.I, bank.F, bank.rows, np.zeros(2))
    status = codec.Status(1, 0, 0, 35, 30, 48.0)
    assert _out(bank)[:2] == [(0x281, status.encode()), (0x701, codec.Heartbeat(1, DriveState.DISABLED).encode())]
    bank.drives[1].inject_fault(codec.EmcyCode.OVERTEMP, 70.1234)
    fw.step_torques(0.001, q, bank.I, bank.F, bank.rows, np.zeros(2))
    emcy = codec.Emcy(2, int(codec.EmcyCode.OVERTEMP), 1, DriveState.FAULT, 4, 70123)
    assert _out(bank) == [(0x82, emcy.encode())]
    assert bank.drives[1].state is DriveState.FAULT and bank.drives[1].fault_bits == 4


def test_commands_are_accepted_and_rejected_as_the_codec_decides() -> None:
    """A random stream of COMMANDs (new, repeated and old seqs, flipped bits, wrong lengths) to
    enabled drives: the kernel stores what ``Decoder.command`` returns and counts what it rejects."""
    rng = np.random.default_rng(2)
    bank, ref = _bank(), codec.Decoder(NODES)
    bank.I[: len(NODES), fw.I_STATE] = int(DriveState.ENABLED)  # the seq window holds only while enabled
    seq = [0, 0]
    for _ in range(4000):
        k = int(rng.integers(2))
        seq[k] = (seq[k] + int(rng.choice([1, 1, 1, 0, -3, 100, 200]))) & 0xFF
        cmd = codec.Command(NODES[k], float(rng.uniform(-327, 327)), bool(rng.random() < 0.5), False, seq[k])
        cmd = codec.Command(cmd.node, cmd.torque_nm, cmd.enable, bool(rng.random() < 0.1), cmd.seq, rng.uniform(0, 5))
        data = bytearray(cmd.encode())
        if rng.random() < 0.05:
            data[int(rng.integers(8))] ^= 1 << int(rng.integers(8))
        if rng.random() < 0.03:
            data = data[: int(rng.integers(8))]
        expected = ref.command(NODES[k], data)
        _handle(bank, [codec.DataFrame(cmd.arbitration_id, data)])
        if expected is None:
            assert not bank.I[k, fw.I_PENDING]
            continue
        torque, enable, fault_reset, s, damping, _mode = expected
        assert bank.I[k, fw.I_PENDING] and bank.I[k, fw.I_P_SEQ] == s
        assert (bank.F[k, fw.F_P_TORQUE], bank.F[k, fw.F_P_DAMPING]) == (torque, damping)
        assert (bool(bank.I[k, fw.I_P_ENABLE]), bool(bank.I[k, fw.I_P_RESET])) == (enable, fault_reset)
        bank.I[k, fw.I_PENDING] = 0
    counts = {
        codec.RejectReason.BAD_CRC: fw.CNT_BAD_CRC,
        codec.RejectReason.STALE_SEQ: fw.CNT_STALE_SEQ,
        codec.RejectReason.WRONG_LENGTH: fw.CNT_WRONG_LENGTH,
    }
    assert {r: int(bank.cnt[slot]) for r, slot in counts.items()} == {r: ref.rejected[r] for r in counts}
    assert all(ref.rejected[r] > 20 for r in counts) and bank.cnt[fw.CNT_ACCEPTED] == ref.accepted


def _lockstep_records(tmp: Path, env: dict[str, str]) -> np.ndarray:
    """A short lock-step sim-nominal run with encoder noise, outliers and frame faults (every path of
    the kernels and of the Python around them), its records without the wall-clock fields. The
    controller runs its reference core, so that only the firmware kernels differ between runs."""
    sets = [
        "controller.core=reference",  # the controller's own kernels stay out of this comparison
        "sim.sensor_noise.position_std_rad=0.0002",
        "sim.faults.outliers=[{node: 1, start_s: 0.05, rate: 0.05, magnitude_rad: 0.01}]",
        "sim.faults.frames=[{action: corrupt, direction: rx, rate: 0.03}, {action: drop, direction: tx, "
        "frame: feedback, rate: 0.02}]",
        "sim.faults.drive_faults=[{node: 2, at_s: 0.2}]",
    ]
    argv = [sys.executable, "-m", "hilctl", "run", "sim-nominal", "--lockstep", "--duration", "0.25", "--json"]
    argv += ["--out", str(tmp)]
    for s in sets:
        argv += ["--set", s]
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300, check=False)
    assert done.returncode == 3, done.stderr[-2000:]  # the injected overcurrent ends the run
    summary = json.loads(done.stdout)
    assert "overcurrent" in summary["exit_reason"]
    cycles = read_log(summary["log"]).cycles
    wall = {"t_ns", "wall_ns", "compute_s", "sync_s", "advance_s", "collect_s", "write_s", "record_s"}
    return cycles[[n for n in cycles.dtype.names if n not in wall]]


def test_lockstep_records_are_the_same_with_the_kernels_interpreted(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    compiled = _lockstep_records(tmp_path / "compiled", env)
    interpreted = _lockstep_records(tmp_path / "interpreted", {**env, "NUMBA_DISABLE_JIT": "1"})
    assert len(compiled) == len(interpreted) > 190  # to the injected fault at 0.2 s
    for name in compiled.dtype.names:
        np.testing.assert_array_equal(compiled[name], interpreted[name], err_msg=name)
