"""A sweep's tables: runs.csv, runs.parquet with units and meanings, and the summary."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from .columns import COLUMNS, LEFT_OUT, metric_columns

__all__ = ["table_columns", "read_done", "write_table", "write_outputs", "summarise",
           "TABLE_COLUMNS", "WORST", "columns_markdown"]

#: The columns every table has, before the parameters and after them.
TABLE_COLUMNS = {
    "run_id": ("", "index of the run, in the order of the sweep's definition (controllers, "
                   "then grid points, then draws); `cosim sweep --rerun DIR RUN_ID` runs "
                   "it again"),
    "key": ("", "the run's identity for --resume: its controller and parameter values, "
                "as JSON"),
    "controller": ("", "the controller: one of the project's by name, or a controller "
                       "FMU's path"),
    "status": ("", "ok, or failed (the reason in error)"),
    "error": ("", "why the run failed: the FMU's message, 'run diverged', or 'lost: ...' "
                  "for a chunk whose worker died three times; empty when ok"),
}
#: Which end of a metric is the worst run: most motion, least attenuation.
WORST = {"attenuation_dB": "min"}


def table_columns(sweep) -> list[str]:
    """The columns of a sweep's table, in order.

    Parameters
    ----------
    sweep : SweepSpec
        The sweep.
    """
    return (["run_id", "key", "controller"] + sorted(set(sweep.vary) | set(sweep.sample))
            + ["status", "error"] + metric_columns(sweep.scenario))


def columns_markdown() -> str:
    """The columns table of docs/sweeps.md: every column, its unit, the scenarios that
    have it and its meaning (a test keeps the page equal to it)."""
    lines = ["| column | unit | scenarios | meaning |", "|---|---|---|---|"]
    for name, (unit, meaning) in TABLE_COLUMNS.items():
        if name == "status":
            lines.append("| `plant.m`, ... (each varied start value) | the FMU's unit | all | "
                         "the start value as the FMU took it (an Integer shows the integer "
                         "it took); the Parquet metadata carries the FMU's unit and "
                         "description |")
        lines.append(f"| `{name}` | {unit or '-'} | all | {meaning} |")
    for name, (unit, meaning, where) in COLUMNS.items():
        scen = "all" if len(where) == 5 else ", ".join(where)
        lines.append(f"| `{name}` | {unit or '-'} | {scen} | {meaning} |")
    return "\n".join(lines) + "\n"


def read_done(path: Path) -> dict[str, dict]:
    """Finished runs by key; a row that a kill or a full disk tore is dropped (rerun).

    Parameters
    ----------
    path : Path
        A runs.csv.
    """
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        n = len(reader.fieldnames or [])
        out = {}
        for r in reader:
            if None in r or len(r) != n or any(v is None for v in r.values()) \
                    or r.get("status") not in ("ok", "failed"):
                continue
            out[r["key"]] = r
        return out


def write_table(path: Path, cols, rows) -> None:
    """Write ``runs.csv`` through a temporary file and an atomic rename: a failure while
    writing leaves the previous table as it was.

    Parameters
    ----------
    path : Path
        The table.
    cols : list of str
        Its columns.
    rows : list of dict
        Its rows.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def _doc(name: str, params: dict) -> tuple[str, str]:
    if name in TABLE_COLUMNS:
        return TABLE_COLUMNS[name]
    if name in COLUMNS:
        return COLUMNS[name][:2]
    unit, meaning = params.get(name, ("", ""))
    return unit, (f"parameter (start value) {name}, as the FMU took it"
                  + (f": {meaning}" if meaning else ""))


def _write_parquet(rows, cols, path, sweep, params):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .sweep_spec import definition
    fields, data = [], {}
    for c in cols:
        vals = [r.get(c, "") for r in rows]
        if c in ("key", "controller", "status", "error", "vc_class"):
            typ, arr = pa.string(), [str(v) for v in vals]
        elif c == "run_id":
            typ, arr = pa.int64(), [int(v) for v in vals]
        else:
            typ, arr = pa.float64(), [float(v) if v not in ("", None) else None for v in vals]
        unit, meaning = _doc(c, params)
        fields.append(pa.field(c, typ, metadata={"unit": unit, "description": meaning}))
        data[c] = pa.array(arr, typ)
    left_out = {c: LEFT_OUT[c] for c in COLUMNS if c not in cols and c in LEFT_OUT}
    meta = {"sweep": json.dumps(definition(sweep)),
            "columns": json.dumps({c: dict(zip(("unit", "description"), _doc(c, params),
                                               strict=True)) for c in cols}),
            "left_out": json.dumps(left_out),
            "docs": "docs/sweeps.md (Batch runs and sweeps): the columns table"}
    schema = pa.schema(fields, metadata=meta)
    pq.write_table(pa.table(data, schema=schema), path)


def summarise(rows, cols) -> list[dict]:
    """Per controller and numeric metric: runs, min, median, max and the worst run
    (:data:`WORST`), over the runs that succeeded.

    Parameters
    ----------
    rows : list of dict
        The table's rows.
    cols : list of str
        Its columns.
    """
    out = []
    metrics = [c for c in cols if c in COLUMNS and c != "vc_class"]
    for ctrl in dict.fromkeys(r["controller"] for r in rows):
        ok = [r for r in rows if r["controller"] == ctrl and r["status"] == "ok"]
        for m in metrics:
            vals = np.array([float(r[m]) for r in ok]) if ok else np.zeros(0)
            finite = np.isfinite(vals)
            entry = {"controller": ctrl, "metric": m, "unit": COLUMNS[m][0],
                     "runs": int(finite.sum()), "failed": sum(1 for r in rows
                                                              if r["controller"] == ctrl
                                                              and r["status"] != "ok")}
            if finite.any():
                v = vals[finite]
                worst = int(np.argmin(np.where(finite, vals, np.inf)) if WORST.get(m) == "min"
                            else np.argmax(np.where(finite, vals, -np.inf)))
                entry.update({"min": float(v.min()), "median": float(np.median(v)),
                              "max": float(v.max()), "worst_run_id": int(ok[worst]["run_id"]),
                              "worst": float(vals[worst])})
            out.append(entry)
    return out


def _summary_md(summary, out: Path, sweep) -> str:
    lines = ["# Sweep summary", "",
             f"Scenario {sweep.scenario}, {len({s['controller'] for s in summary})} "
             "controller(s). Over the runs that succeeded: min, median and max of each "
             "metric, and the worst run (most motion; least attenuation for "
             "attenuation_dB). Units and meanings: docs/sweeps.md, and the Parquet "
             "metadata of runs.parquet.", "",
             "| controller | metric | unit | runs | failed | min | median | max | worst run |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        if "min" in s:
            lines.append(f"| {s['controller']} | {s['metric']} | {s['unit']} | {s['runs']} | "
                         f"{s['failed']} | {s['min']:.6g} | {s['median']:.6g} | "
                         f"{s['max']:.6g} | {s['worst_run_id']} ({s['worst']:.6g}) |")
        else:
            lines.append(f"| {s['controller']} | {s['metric']} | {s['unit']} | 0 | "
                         f"{s['failed']} | n/a | n/a | n/a | n/a |")
    worst = sorted({s["worst_run_id"] for s in summary if "worst_run_id" in s})
    if worst:
        lines += ["", "Run a row again, bit for bit, with its trajectory: "
                  "`cosim sweep --rerun DIR RUN_ID`, DIR this folder (the worst runs: "
                  f"{', '.join(map(str, worst))})."]
    return "\n".join(lines) + "\n"


def write_outputs(out: Path, sweep, cols, rows, params: dict, plot: bool = False) -> list:
    """The sweep's final files: runs.csv sorted by run id, runs.parquet, summary.csv,
    summary.md and (``plot``) spread.png. Returns their paths.

    Parameters
    ----------
    out : Path
        The sweep's folder.
    sweep : SweepSpec
        The sweep.
    cols : list of str
        The table's columns.
    rows : list of dict
        Its rows, sorted by run id.
    params : dict
        ``{column: (unit, meaning)}`` of the parameter columns.
    plot : bool
        Also draw the spread figure.
    """
    # sorted by run id, so that a sweep's table does not depend on the scheduling
    write_table(out / "runs.csv", cols, rows)
    _write_parquet(rows, cols, out / "runs.parquet", sweep, params)
    summary = summarise(rows, cols)
    keys = ["controller", "metric", "unit", "runs", "failed", "min", "median", "max",
            "worst_run_id", "worst"]
    write_table(out / "summary.csv", keys, summary)
    (out / "summary.md").write_text(_summary_md(summary, out, sweep))
    paths = [out / n for n in ("runs.csv", "runs.parquet", "summary.csv", "summary.md")]
    if plot:
        from .plotting.runs import sweep_spread
        paths.append(sweep_spread(rows, cols, params, out / "spread.png",
                                  f"sweep of {sweep.scenario}: {len(rows)} runs"))
    return paths
