r"""Option values of ``smms live`` and ``smms node`` (issue 22's one validator): argparse types
that refuse a value at parse time naming the option and the reason (numbers finite and in
range, names, tags, slave ranges bounded before they are expanded), and the checks that need
the scenario (``--slaves`` against N, ``--absent-after`` against h, the run's duration through
the ``--max-time`` estimate of ``smms run``).

==================  ===========================================================================
option              accepted
==================  ===========================================================================
``--run``           a name of letters, digits, ``_``, ``-``, starting with a letter or digit
``--tag``           the same, at most 64 characters (a file-name suffix: no ``/`` or ``..``)
``--slaves``        ``1,2`` or ``1-3``; at most :data:`MAX_SLAVES_LISTED` indices (checked
                    before the range is expanded), each in 1..N (checked on the scenario)
``--t0``            a finite epoch within :data:`T0_WINDOW` s of now (a run being joined)
``--paused-s``      finite, ≥ 0
``--slave-processes``  an integer ≥ 1
``--absent-after``  finite, > 0, and (real time) ≥ the scenario's h
==================  ===========================================================================
"""

from __future__ import annotations

import argparse
import math
import re
import time

MAX_SLAVES_LISTED = 100_000
T0_WINDOW = 7 * 86400.0  # s: a joining node's --t0 is within a week of now
#: a lower bound of one lockstep step's wall time (two loopback Zenoh messages per node and
#: the coordinator's wait; measured steps are slower), for the --max-time estimate
LOCKSTEP_STEP_S = 1e-4
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-]*$")


def name(option: str, max_len: int = 64, *, empty: bool = False):
    """An argparse type: a run name or tag (module table); ``empty``: "" is allowed (none)."""
    def parse(text: str) -> str:
        if empty and text == "":
            return text
        if not _NAME.match(text) or len(text) > max_len:
            raise argparse.ArgumentTypeError(
                f"{option} {text!r}: use letters, digits, '_' and '-' (starting with a letter "
                f"or digit, at most {max_len} characters)")
        return text
    return parse


def finite(option: str, lo: float | None = None, *, strict: bool = False):
    """An argparse type: a finite float ≥ lo (> lo if ``strict``)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} {text!r}: not a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{option} {text}: must be a finite number")
        if lo is not None and (v <= lo if strict else v < lo):
            raise argparse.ArgumentTypeError(f"{option} {text}: must be {'>' if strict else '≥'}"
                                             f" {lo:g}")
        return v
    return parse


def epoch(text: str) -> float:
    """``--t0``: a finite wall-clock epoch within :data:`T0_WINDOW` of now."""
    v = finite("--t0")(text)
    now = time.time()
    if abs(v - now) > T0_WINDOW:
        when = "before 1970" if v < 0 else "after 9999" if v > 253402300799 else \
            time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(v))
        raise argparse.ArgumentTypeError(
            f"--t0 {text}: {when} is not within 7 days of now (give the running run's start, "
            "epoch seconds)")
    return v


def slaves(text: str) -> tuple[int, ...]:
    """``--slaves``: ``1,2`` or ``1-3`` → (1, 2, 3); bounded before any range is expanded."""
    parts: list[tuple[int, int]] = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                a, b = part.split("-", 1)
                parts.append((int(a), int(b)))
            elif part.strip():
                parts.append((int(part), int(part)))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--slaves {text!r}: use 1,2,3 or 1-3") from None
    if not parts or min(a for a, _ in parts) < 1 or any(b < a for a, b in parts):
        raise argparse.ArgumentTypeError(f"--slaves {text!r}: slaves are numbered from 1, "
                                         "ranges low-high")
    count = sum(b - a + 1 for a, b in parts)
    if count > MAX_SLAVES_LISTED:
        raise argparse.ArgumentTypeError(f"--slaves {text!r}: {count:.3g} slaves listed, at "
                                         f"most {MAX_SLAVES_LISTED}")
    return tuple(sorted({i for a, b in parts for i in range(a, b + 1)}))


def check_against(sc, args) -> None:
    """The option values that need the scenario ``sc``.

    Raises
    ------
    ValueError
        ``--slaves`` beyond N, ``--absent-after`` below h (real time: every slave would be
        absent at every instant), ``--slave-processes`` above N, or the run's duration
        estimated beyond ``--max-time`` (naming ``duration``).
    """
    from smms.scenario.guards import DEFAULT_MAX_TIME, Budget, ResourceError, check_run

    sl = tuple(getattr(args, "slaves", ()) or ())
    if sl and max(sl) > sc.N:
        raise ValueError(f"--slaves: slave {max(sl)} does not exist (the scenario has N = "
                         f"{sc.N})")
    sp = getattr(args, "slave_processes", None)
    if sp is not None and not 1 <= sp <= sc.N:
        raise ValueError(f"--slave-processes {sp}: must be in 1..{sc.N} (N)")
    lockstep = bool(getattr(args, "lockstep", False))
    aa = getattr(args, "absent_after", None)
    if not lockstep and aa is not None and aa < sc.h:
        raise ValueError(f"--absent-after {aa:g}: below the reporting period network.h = "
                         f"{sc.h:g} s (every slave would be absent at every instant)")
    check_plant(sc)
    budget = Budget(max_time=getattr(args, "max_time", None) or DEFAULT_MAX_TIME)
    check_run(sc, budget, what="the live run")
    wall = 2 * sc.n_steps * LOCKSTEP_STEP_S if lockstep else sc.duration
    if wall > budget.max_time:
        how = f"lockstep: {2 * sc.n_steps:.3g} steps" if lockstep else "real time"
        raise ResourceError("duration", f"the live run takes at least {wall:.3g} s ({how}), "
                            f"more than --max-time {budget.max_time:g} s; lower duration (or "
                            "raise --max-time)", estimate=wall)


def seconds(text: str) -> float:
    """``--max-time``: a duration (``90``, ``2h``; :func:`smms.scenario.guards.parse_seconds`)."""
    from smms.scenario.guards import parse_seconds

    try:
        return parse_seconds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--max-time {text!r}: {exc}") from None


def check_node_out(out) -> None:
    """``smms node --out DIR`` before any work: an existing writable directory, or one that
    can be created now (:func:`smms.outputs.make_dirs`); a ValueError naming ``--out``."""
    import os
    from pathlib import Path

    from smms.outputs import OutputError, check_target, make_dirs

    p = Path(out)
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputError("--out", out, "is a directory this user cannot write in")
        return
    make_dirs(check_target(p, "--out"), "--out")


def check_plant(sc) -> None:
    """What ``smms run`` checks of the arms before any work (:func:`smms.scenario.stiffness
    .check_step_size`: M(q0) finite, positive definite, in range; RK4 stable at dt), and for
    ``plant.engine = "mujoco"`` the links' masses, which MuJoCo needs > 0 (its own error is
    two raw lines from inside a node). Raises a ScenarioError naming the key and link."""
    from smms.scenario import ScenarioError
    from smms.scenario.stiffness import check_step_size

    plant = sc.data.get("plant", {})
    desc = getattr(sc.model, "desc", None)
    if plant.get("engine") == "mujoco" and desc is not None:
        key = "plant.urdf" if plant.get("model") == "urdf" else "plant.dh" \
            if plant.get("model") == "dh" else "plant.model"
        for name, m in zip(desc.link_names, desc.inertia[:, 0], strict=True):
            if not m > 0:
                raise ScenarioError(key, f"link '{name}' has mass {m:g}: plant.engine = "
                                    "'mujoco' needs every moving link's mass > 0 (the smms "
                                    "model accepts it when the arm's M(q) stays regular)")
    check_step_size(sc)
