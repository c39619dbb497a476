"""One sweep task on a worker (:func:`run_chunk`) and the finished parts on disk
(``OUT/partial/``: resume, manifest, the assembled table)."""

from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smms.sweep.spec import (
    CERT_COLUMNS,
    MANIFEST,
    PARTIAL,
    Sweep,
    SweepError,
    _build,
    _pandas,
)


# --------------------------------------------------------------------------- one task
def _cell(v: Any) -> Any:
    """A table cell: scalars as they are, lists and tables as JSON text."""
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return json.dumps(v, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


def flatten_summary(summary: dict) -> dict:
    """Flatten a run summary into table columns.

    Nested tables become dotted columns (``transmissions.forward``,
    ``min_inter_event.backward``); lists (``control_updates``, ``tod_picks``,
    ``min_inter_event.control``, ``Q``…) are kept whole as JSON text in one column, so the
    table's columns do not depend on the number of slaves; the ``certified`` block becomes the
    columns ``certified``, ``certificate_status``, ``certificate_margin``,
    ``certificate_theorem`` and ``certificate_reason``.
    """
    out: dict[str, Any] = {}

    def walk(prefix: str, d: dict) -> None:
        for k, v in d.items():
            key = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                walk(key, v)
            else:
                out[key] = _cell(v)

    cert = summary.get("certified")
    walk("", {k: v for k, v in summary.items() if k != "certified"})
    cert = cert if isinstance(cert, dict) else {}
    out["certified"] = cert.get("certified")
    out["certificate_status"] = cert.get("status")
    out["certificate_margin"] = cert.get("margin")
    out["certificate_theorem"] = cert.get("theorem")
    out["certificate_reason"] = cert.get("reason")
    wall = out.pop("wall_time_s", None)
    out["wall_time_s"] = wall
    return out


def run_chunk(task: dict) -> list[dict]:
    """Run one chunk (a Dask task, or in-process): rebuild the scenarios, call
    :func:`smms.batch.run_many`, return one flat row per run.

    Parameters
    ----------
    task : dict
        ``base`` (scenario data), ``source``, ``base_dir``, ``fixed`` (``[set]``), ``points``
        (point index → its varied values), ``runs`` (list of ``(point, seed)``), ``certify``.

    Returns
    -------
    list of dict
        Rows with ``point``, ``seed``, the varied values, and :func:`flatten_summary`.
    """
    from smms.batch import run_many

    scenarios, heads = [], []
    for point, seed in task["runs"]:
        values = task["points"][point]
        ov = {**task["fixed"], **values, "seed": int(seed)}
        scenarios.append(_build(task["base"], task["source"], task["base_dir"], ov))
        heads.append({"point": int(point), "seed": int(seed),
                      **{k: _cell(v) for k, v in values.items()}})
    try:
        summaries = run_many(scenarios, certify=task["certify"])
    except Exception:  # one bad run must not lose the chunk: retry one at a time
        summaries = []
        for sc in scenarios:
            try:
                summaries.extend(run_many([sc], certify=task["certify"]))
            except Exception as exc:
                summaries.append({"status": "error", "error": f"{type(exc).__name__}: {exc}"})
    rows = []
    for head, s in zip(heads, summaries, strict=True):
        row = dict(head)
        for k, v in flatten_summary(s).items():
            row.setdefault(k, v)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- parts on disk
def _partial_dir(out: Path) -> Path:
    return out / PARTIAL


def _part_files(out: Path) -> list[Path]:
    return sorted(_partial_dir(out).glob("runs-*.jsonl"))


def _check_manifest(out: Path, sw: Sweep) -> bool:
    """Create ``OUT/partial/manifest.json``, or refuse if ``OUT`` holds finished runs of
    another sweep. A manifest without finished runs (a sweep that failed to start) is simply
    replaced. Returns whether the manifest was (re)written.

    Raises
    ------
    SweepError
        ``--out``: a corrupt manifest beside finished runs, or finished runs of another
        definition (both hashes named).
    """
    part = _partial_dir(out)
    man = part / MANIFEST
    if man.exists():
        try:
            old = json.loads(man.read_text(encoding="utf-8"))
            if not isinstance(old, dict) or not isinstance(old.get("digest"), str):
                raise ValueError("no 'digest' string")
        except (OSError, ValueError) as exc:
            if _part_files(out):
                raise SweepError("sweep", f"{man} is not a valid sweep manifest ({exc}); the "
                                 f"finished runs beside it cannot be matched to a sweep "
                                 f"definition. Delete {part} to start fresh, or use another "
                                 "--out") from None
            old = {}
        if old.get("digest") == sw.digest:
            return False
        theirs = [f for f in _part_files(out)
                  if not f.name.startswith(f"runs-{sw.digest[:16]}-")]
        if theirs:
            raise SweepError("sweep", f"{out} holds {len(theirs)} finished chunk(s) of a "
                             f"different sweep definition (hash {old.get('digest', '?')[:12]}, "
                             f"this file {sw.digest[:12]}; the definition includes the files "
                             f"the scenario refers to): they would be stale. Use another "
                             f"--out, or delete {part} to start fresh")
    part.mkdir(parents=True, exist_ok=True)
    _atomic_text(man, json.dumps({"digest": sw.digest, "name": sw.name, "runs": sw.n_runs,
                                  "points": sw.n_points, "seeds": sw.seeds,
                                  "vary": list(sw.vary)}, indent=1))
    return True


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _read_parts(out: Path, digest: str) -> dict[tuple[int, int], dict]:
    """Finished rows by ``(point, seed)`` from every part of this sweep's digest."""
    rows: dict[tuple[int, int], dict] = {}
    for f in sorted(_partial_dir(out).glob(f"runs-{digest[:16]}-*.jsonl")):
        for line in f.read_text().splitlines():
            if not line.strip():
                continue
            try:
                r = json.loads(line)
            except ValueError:  # a torn last line: that run is simply redone
                continue
            if r.pop("_sweep", None) != digest:
                continue
            rows.setdefault((int(r["point"]), int(r["seed"])), r)
    return rows


def _write_part(out: Path, digest: str, rows: Sequence[dict]) -> Path:
    """Write one finished chunk atomically (temporary name, then rename)."""
    part = _partial_dir(out)
    name = f"runs-{digest[:16]}-{time.time_ns()}-{uuid.uuid4().hex[:8]}.jsonl"
    tmp = part / (name + ".tmp")
    try:
        with tmp.open("w") as fh:
            for r in rows:
                fh.write(json.dumps({"_sweep": digest, **r}) + "\n")
        tmp.replace(part / name)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return part / name


def _table(sw: Sweep, rows: Iterable[dict]):
    """The runs table: rows sorted by (point, seed); columns point, seed, varied keys, then
    the summary columns in order of first appearance; all-empty columns as NaN."""
    pd = _pandas()
    rows = sorted(rows, key=lambda r: (r["point"], r["seed"]))
    cols: dict[str, None] = dict.fromkeys(["point", "seed", *sw.vary])
    for r in rows:
        cols.update(dict.fromkeys(r))
    # keep the certificate and timing columns last
    for k in (*CERT_COLUMNS, "wall_time_s"):
        if k in cols:
            cols.pop(k)
            cols[k] = None
    df = pd.DataFrame.from_records(rows, columns=list(cols))
    for c in df.columns:
        if df[c].dtype == object and df[c].isna().all():
            df[c] = df[c].astype(float)
    return df


def load_runs(out: str | Path):
    """Read the final ``OUT/runs.parquet`` of a sweep as a DataFrame."""
    return _pandas().read_parquet(Path(out) / "runs.parquet")


def read_runs_csv(path: str | Path):
    """Read a sweep's ``runs.csv`` back exactly: round-trip float precision, missing values
    are the text ``NaN``, an empty cell is an empty string."""
    pd = _pandas()
    kw = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    return pd.read_csv(path, keep_default_na=False, na_values=["NaN"], **kw)
