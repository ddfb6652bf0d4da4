"""The paper-style figures (its figs. 2-7 and 13) drawn from one run's log, as PNG files."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from hilctl.recorder.reader import RunLog

_DPI = 120


def _time(log: RunLog) -> np.ndarray:
    t = log.cycles["t_s"]
    return t - t[0] if len(t) else t


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def _title(log: RunLog) -> str:
    run = log.metadata.get("hilctl", {})
    parts = [run.get("profile_name") or run.get("deployment_id") or log.path.stem, run.get("controller")]
    suffix = " (recovered log)" if log.recovered else ""
    return " / ".join(p for p in parts if p) + suffix


def _limit(log: RunLog, n: int) -> np.ndarray | None:
    try:
        value = json.loads(log.metadata.get("hilctl", {})["torque_limit_nm"])
    except (KeyError, ValueError):
        return None
    return np.broadcast_to(np.asarray(value, dtype=float), (n,))


def _tracking(log: RunLog, out: Path) -> Path:
    t, e = _time(log), log.cycles["e"]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, np.sqrt(np.mean(e**2, axis=1)), lw=1.0)
    ax.set(xlabel="time (s)", ylabel="J(t) (rad)", yscale="log", title=f"Tracking error J(t) - {_title(log)}")
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, out / "tracking_error.png")


def _per_joint(log: RunLog, out: Path, field: str, ylabel: str, name: str, title: str) -> Path:
    t, x = _time(log), log.cycles[field]
    n = x.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n + 0.6), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(t, x[:, i], lw=0.8)
        ax.set_ylabel(f"joint {i + 1}\n{ylabel}")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(f"{title} - {_title(log)}")
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, out / name)


def _torque(log: RunLog, out: Path) -> Path:
    t, cmd, app = _time(log), log.cycles["tau_cmd"], log.cycles["tau_applied"]
    n = cmd.shape[1]
    limit = _limit(log, n)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.4 * n + 0.6), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(t, cmd[:, i], lw=0.8, label="commanded")
        ax.plot(t, app[:, i], lw=0.8, ls="--", label="applied (after watchdogs)")
        if limit is not None:
            for sign in (1, -1):
                ax.axhline(sign * limit[i], color="red", lw=0.8, ls=":", label="limit" if sign > 0 else None)
        ax.set_ylabel(f"joint {i + 1}\ntorque (Nm)")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[0, 0].set_title(f"Joint torques - {_title(log)}")
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, out / "torque.png")


def _nn_norm(log: RunLog, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot(_time(log), log.cycles["nn_norm"], lw=1.0)
    ax.set(xlabel="time (s)", ylabel="||W||", title=f"NN weight norm - {_title(log)}")
    ax.grid(True, alpha=0.3)
    return _save(fig, out / "nn_norm.png")


def _velocity_error(log: RunLog, out: Path) -> Path | None:
    c = log.cycles
    n = c["q"].shape[1]
    err = c["xhat"].reshape(len(c), n, 3)[:, :, 1] - c["qdot_true"]
    if not np.isfinite(err).any():
        return None  # no ground truth (a real arm)
    t = _time(log)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n + 0.6), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(t, err[:, i], lw=0.8)
        ax.set_ylabel(f"joint {i + 1}\nx2 - qdot (rad/s)")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(f"Velocity-estimate error - {_title(log)}")
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, out / "velocity_error.png")


def _lateness(log: RunLog, out: Path) -> Path:
    late = log.cycles["lateness_s"]
    late_us = late[np.isfinite(late)] * 1e6
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if len(late_us):
        ax.hist(late_us, bins=100, log=True)
        p99 = np.percentile(late_us, 99)
        ax.axvline(p99, color="red", ls="--", lw=0.8, label=f"p99 = {p99:.1f} us")
        ax.legend()
    ax.set(xlabel="lateness (us)", ylabel="cycles", title=f"Loop lateness - {_title(log)}")
    ax.grid(True, alpha=0.3)
    return _save(fig, out / "lateness.png")


def write_plots(log: RunLog, out_dir: Path) -> list[Path]:
    """Write every figure that the log's data allows into ``out_dir``; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        _tracking(log, out),
        _per_joint(log, out, "e", "e (rad)", "joint_error.png", "Per-joint tracking error"),
        _torque(log, out),
        _nn_norm(log, out),
        _velocity_error(log, out),
        _lateness(log, out),
    ]
    return [p for p in paths if p is not None]


def _overlay(logs: list[RunLog], labels: list[str], field: str, ylabel: str, title: str, path: Path) -> Path:
    """One figure with every log's ``field`` (per joint when it is a vector) on shared axes."""
    per_joint = logs[0].cycles[field].ndim == 2
    n = logs[0].cycles[field].shape[1] if per_joint else 1
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.4 * n + 0.8), sharex=True, squeeze=False)
    for log, label in zip(logs, labels):
        x = log.cycles[field]
        for i, ax in enumerate(axes[:, 0]):
            if not per_joint or i < x.shape[1]:
                ax.plot(_time(log), x[:, i] if per_joint else x, lw=0.8, label=label)
    for i, ax in enumerate(axes[:, 0]):
        ax.set_ylabel(f"joint {i + 1}\n{ylabel}" if per_joint else ylabel)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=7)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, path)


def write_overlays(logs: list[RunLog], labels: list[str], out_dir: Path) -> list[Path]:
    """``hilctl compare --plots``: tracking error, commanded torque and ||W|| of every log overlaid."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        _overlay(logs, labels, "e", "e (rad)", "Tracking error", out / "compare_error.png"),
        _overlay(logs, labels, "tau_cmd", "torque (Nm)", "Commanded torque", out / "compare_torque.png"),
        _overlay(logs, labels, "nn_norm", "||W||", "NN weight norm", out / "compare_nn_norm.png"),
    ]
