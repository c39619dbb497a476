r"""Crash-safe node records: the checkpoint journal of a node's report, and a node's death
with its parent (issue 18, item 4; issue 22, lifecycle).

Every :data:`CHECKPOINT_S` a running node flushes its MCAP chunks and rewrites its report
``<node>.json`` with ``running: true``; the report's lists that only grow (:data:`GROWING`:
log rows, event times, instants) are not rewritten but appended, as JSON lines
``{"f": field, "k": sub-key, "v": [new items]}``, to ``<node>.journal``. A node killed
mid-run thus leaves its records up to about its last second; :func:`replay_journal` puts the
lists back (``smms.live.node.read_reports`` does). The final report replaces both.

Bulk float rows (a slave group's log rows, the gateway's x̂ log) are journaled in binary
instead (:func:`append_binary`: little-endian float64 blocks appended to
``<node>.<field>.f64``; the checkpoint report's ``binary_journal`` says the layout and
:func:`replay_binary` puts them back): JSON text of ≈ 50 000 floats a second held a group's
process (and its loop, which needs the GIL) for ≈ 50–150 ms of every second.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

CHECKPOINT_S = 1.0  # s between two checkpoints of a node's report and MCAP chunks
#: the report's lists that only grow during a run: journaled (appended) at each checkpoint,
#: never rewritten (a full dump of them would hold the GIL for milliseconds in every second)
GROWING = ("log_steps", "log_rows", "control_times", "forward_times", "instants", "xhat_log",
           "events")
PR_SET_PDEATHSIG = 1


def die_with_parent(signum: int = 15) -> bool:
    """Ask Linux to send this process ``signum`` (SIGTERM) when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``); returns whether it was set (False off Linux). The node's
    SIGTERM handler then stops it cleanly: a node never outlives ``smms live``."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def journal_lines(rep: dict[str, Any], at: dict[tuple[str, str], int],
                  t: float) -> list[str]:
    """Mark ``rep`` as a checkpoint at run time ``t`` and move the new items of its growing
    lists (those past ``at``, which is updated) into JSON lines; the lists in ``rep`` are
    emptied (they live in the journal)."""
    from smms.result import json_safe

    rep["running"] = True
    rep["checkpoint_t"] = t
    lines = []
    for name in GROWING:
        v = rep.get(name)
        parts = v.items() if isinstance(v, dict) else [("", v)] if v is not None else []
        for sub, lst in parts:
            if not isinstance(lst, list):
                continue
            i = at.get((name, sub), 0)
            new = lst[i:]  # a slice is atomic; items are never changed after append
            at[(name, sub)] = i + len(new)
            if new:
                item = {"f": name, "k": sub, "v": new}
                try:  # plain finite values (the usual case): the C encoder alone, no walk
                    lines.append(json.dumps(item, allow_nan=False))
                except (TypeError, ValueError):  # numpy scalars, NaN/inf: made JSON-safe
                    lines.append(json.dumps(json_safe(item), allow_nan=False))
        if isinstance(v, dict):
            rep[name] = {k: [] for k in v}
        elif isinstance(v, list):
            rep[name] = []
    return lines


def append_binary(path: Path, block: np.ndarray) -> None:
    """Append a float block to a binary journal file (little-endian float64, row-major)."""
    with open(path, "ab") as fh:
        fh.write(np.ascontiguousarray(block, dtype="<f8").tobytes())


def replay_binary(rep: dict[str, Any], directory: Path) -> None:
    """Put a checkpoint report's binary-journaled rows back (``rep["binary_journal"]``, a
    list of ``{"field", "file", "layout", "width", …}``):

    * ``per_key``: blocks of (len(keys), width) — one row per key at each of the report's
      ``steps_field`` entries → ``rep[field][key]`` lists (both cut to the rows written in
      full, a torn tail left out);
    * ``stepped``: rows of 1 + width values, the first the step → ``rep[field]`` as
      ``[step, [values]]`` items."""
    for b in rep.get("binary_journal") or []:
        path = Path(directory) / b["file"]
        if not path.exists():
            continue
        w = int(b["width"])
        data = path.read_bytes()
        raw = np.frombuffer(data[:len(data) - len(data) % 8], dtype="<f8")  # torn tail cut
        if b["layout"] == "per_key":
            keys = list(b["keys"])
            m = raw.size // (len(keys) * w)
            steps = rep.get(b["steps_field"], [])
            m = min(m, len(steps))
            rep[b["steps_field"]] = steps[:m]
            arr = raw[:m * len(keys) * w].reshape(m, len(keys), w)
            rep[b["field"]] = {k: arr[:, i].tolist() for i, k in enumerate(keys)}
        else:
            m = raw.size // (1 + w)
            arr = raw[:m * (1 + w)].reshape(m, 1 + w)
            rep[b["field"]] = [[int(r[0]), r[1:].tolist()] for r in arr]


def replay_journal(rep: dict[str, Any], path: Path) -> None:
    """Put the journaled growing lists back into a checkpoint report (a node that ended
    without its final report); a torn last line (killed while writing) is left out. Then the
    binary-journaled rows (:func:`replay_binary`)."""
    if not path.exists():
        replay_binary(rep, path.parent)
        return
    for line in path.read_text().splitlines():
        try:
            d = json.loads(line)
        except ValueError:
            continue
        f, k, v = d["f"], d["k"], d["v"]
        if k:
            rep.setdefault(f, {}).setdefault(k, []).extend(v)
        else:
            rep.setdefault(f, [])
            rep[f].extend(v)
    replay_binary(rep, path.parent)


@dataclass
class NodeReport:
    """A node's report read back (:func:`read_reports`)."""

    name: str
    data: dict[str, Any] = field(default_factory=dict)


def read_reports(directory: str | Path) -> dict[str, dict[str, Any]]:
    """``{node name: report}`` of the ``<node>[.<tag>].json`` files in ``directory``; of
    several incarnations of one node the last tag (``r1`` < ``r2``) wins, the others are kept
    under ``"incarnations"``."""
    out: dict[str, dict[str, Any]] = {}
    for p in sorted(Path(directory).glob("*.json")):
        rep = json.loads(p.read_text())
        if rep.get("running"):
            replay_journal(rep, p.with_suffix(".journal"))
        name = rep["name"]
        prev = out.get(name)
        if prev is None or (rep.get("tag") or "") > (prev.get("tag") or ""):
            if prev is not None:
                rep.setdefault("incarnations", []).append(prev)
            out[name] = rep
        else:
            prev.setdefault("incarnations", []).append(rep)
    return out

