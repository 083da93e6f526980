"""Input checks shared by specs, learners and tasks: each names the field and what is allowed."""

from __future__ import annotations

import math
import numbers
import os


def number(value, field: str, low=None, low_open: bool = False, high=None, integer: bool = False):
    """``value`` if it is a finite (integer) number within the bounds, else ValueError naming ``field``."""
    kind = "an integer" if integer else "a number"
    valid_type = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, valid_type):
        raise ValueError(f"{field}: must be {kind}, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{field}: must be finite, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{field}: must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{field}: must be <= {high}, got {value!r}")
    return value


# What this machine can hold: every estimate made before work (a network's weights, a sweep's
# configurations, a leaderboard's resamples) is compared with it, so that an input too large to run
# is refused in one line instead of hanging or ending in a MemoryError.
MEMORY = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")  # bytes
# One episode takes at least this on one core (the fastest task, reach/constant with one link:
# 1.7e-4 s measured), so a run of MAX_RUN_EPISODES takes over a day; more is a typo, not an experiment.
EPISODE_SECONDS = 1e-4
MAX_RUN_EPISODES = 10**9


def fits_memory(n_bytes, field: str, what: str, allowed: str) -> None:
    """ValueError naming ``field`` when ``what`` would take more than half of this machine's memory."""
    if n_bytes > MEMORY / 2:
        raise ValueError(f"{field}: {what} would take {n_bytes / 2**30:.3g} GiB, more than half of this machine's "
                         f"{MEMORY / 2**30:.3g} GiB; {allowed}")


def fits_time(episodes, field: str, what: str, allowed: str) -> None:
    """ValueError naming ``field`` when one run would play more than ``MAX_RUN_EPISODES`` episodes."""
    if episodes > MAX_RUN_EPISODES:
        raise ValueError(f"{field}: {what} would play {episodes:.3g} episodes, more than {MAX_RUN_EPISODES:.0e} (at "
                         f"least {episodes * EPISODE_SECONDS / 86400:.3g} days of one core); {allowed}")
