"""What a campaign keeps of each sampled point's MCAP (``--log``); light, so the CLI imports it."""

from __future__ import annotations

from typing import Literal

#: all of it; the log at ``DECIMATED_RATE_HZ``; nothing (metrics and series only)
LogMode = Literal["full", "decimated", "none"]
LOG_MODES: tuple[LogMode, ...] = ("full", "decimated", "none")
#: the cycle rate a ``--log decimated`` point's MCAP keeps (every cycle of a slower loop)
DECIMATED_RATE_HZ = 100.0
LOG_HELP = (
    f"what each lock-step point's MCAP keeps: full; decimated (one cycle in N, down to "
    f"{DECIMATED_RATE_HZ:g} Hz, said in its metadata); none (metrics only). Metrics use every cycle"
)


def decimation_factor(rate_hz: float) -> int:
    """The kept-one-in-N of a ``--log decimated`` point: the most cycles dropped that still keep
    ``DECIMATED_RATE_HZ`` or more (a 150 Hz loop keeps every cycle, not 75 Hz)."""
    return max(1, int(rate_hz // DECIMATED_RATE_HZ))


def log_mode(text: str) -> LogMode:
    """``--log``'s value, checked."""
    for mode in LOG_MODES:
        if text == mode:
            return mode
    raise ValueError(f"--log must be one of {', '.join(LOG_MODES)}, got {text!r}")
