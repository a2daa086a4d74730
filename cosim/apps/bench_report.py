"""The bench's reports: one self-contained HTML file and the same content as Markdown."""

from __future__ import annotations

import base64
import hashlib
import html
import json
import zipfile
from datetime import datetime, timezone
from pathlib import Path

from .bench_tables import fmt, report_tables

__all__ = ["controller_identity", "write_reports", "grouped_checks", "fmt", "summary_line"]

_CSS = """
body{font:14px/1.45 system-ui,sans-serif;margin:0 auto;max-width:1100px;padding:0 18px 40px;
color:#222}
h1{margin:0;font-size:24px} h2{margin-top:34px;border-bottom:1px solid #ddd;padding-bottom:4px}
h3{margin:18px 0 6px}
.banner{padding:16px 20px;margin:18px 0;border-radius:6px;color:#fff}
.banner.pass{background:#2e7d32} .banner.fail{background:#c62828}
.banner.not{background:#6d4c41} .notes{background:#fff3e0;padding:8px 14px;border-radius:4px}
.banner p{margin:4px 0 0}
table{border-collapse:collapse;margin:6px 0 10px;width:100%}
th,td{border:1px solid #ccc;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#f3f3f3} td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.fail td{background:#fdecea} tr.na td{color:#777}
.verdict{font-weight:600} .pass .verdict{color:#2e7d32} .fail .verdict{color:#c62828}
.na .verdict{color:#777}
img{max-width:100%;border:1px solid #eee;margin:8px 0}
.ident td:first-child{width:220px;color:#555}
pre{background:#f7f7f7;padding:8px;overflow-x:auto;font-size:12px}
"""


def controller_identity(path) -> dict:
    """What identifies the controller under test: file, model name, GUID, generation
    tool and, where the FMU bakes gains (``resources/baked.json``), their hash.

    Parameters
    ----------
    path : str or Path
        The controller FMU.
    """
    from fmpy import read_model_description
    path = Path(path)
    out = {"file": path.name}
    try:
        md = read_model_description(str(path))
        out.update({"model": md.modelName, "GUID": md.guid,
                    "generation tool": md.generationTool or "(not stated)"})
    except Exception:   # noqa: BLE001 - the identity is informative only
        pass
    try:
        with zipfile.ZipFile(path) as z:
            baked = json.loads(z.read("resources/baked.json"))
        gains = {k: baked[k] for k in ("F", "G", "Kff") if k in baked}
        if gains:
            text = json.dumps(gains, sort_keys=True, separators=(",", ":"))
            out["gains (sha256 of F, G, Kff)"] = hashlib.sha256(text.encode()).hexdigest()[:16]
            if "gain_set" in baked:
                out["gain set"] = baked["gain_set"]
    except (KeyError, OSError, ValueError, zipfile.BadZipFile):
        pass
    return out


def _version() -> str:
    try:
        from importlib.metadata import version
        return version("avis-cosim")
    except Exception:   # noqa: BLE001 - not installed: a checkout on sys.path
        return "unknown"


def grouped_checks(checks) -> list[tuple[str, list]]:
    """Checks by scenario, in the order the scenarios ran; failing rows first in each,
    then passing, then not applicable.

    Parameters
    ----------
    checks : list of Check
        The verdicts.
    """
    order = {"FAIL": 0, "pass": 1, "n/a": 2}
    groups: dict = {}
    for c in checks:
        groups.setdefault(c.scenario, []).append(c)
    return [(s, sorted(cs, key=lambda c: order[c.verdict])) for s, cs in groups.items()]


def summary_line(rep) -> str:
    """The verdict's counts in one sentence.

    Parameters
    ----------
    rep : BenchReport
        What the bench found.
    """
    applicable = rep.applicable
    n_pass = sum(bool(c.passed) for c in applicable)
    n_na = len(rep.checks) - len(applicable)
    if not applicable:
        return (f"No applicable requirement: nothing was judged ({n_na} of {len(rep.checks)} "
                "not applicable). This is not a pass.")
    return (f"{n_pass} of {len(applicable)} requirements met"
            + (f", {len(applicable) - n_pass} failed" if n_pass < len(applicable) else "")
            + (f"; {n_na} not applicable" if n_na else "") + ".")


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'


def write_reports(rep, out: Path, req: dict) -> tuple[Path, Path]:
    """Write ``report.md`` and the self-contained ``report.html`` for ``rep``.

    Parameters
    ----------
    rep : BenchReport
        What the bench found.
    out : Path
        The report folder.
    req : dict
        The requirements used.
    """
    out = Path(out)
    verdict = rep.verdict
    summary = summary_line(rep)
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    ident = dict(rep.identity)
    ident.update({"bench run": when, "project version": _version()})
    if rep.interface is not None:
        ident["interface"] = rep.interface.variant + (
            f", mapping {rep.interface.mapping_file}" if rep.interface.mapping_file else "")
    groups = grouped_checks(rep.checks)

    # --- Markdown: the same content, tables instead of pictures --------------------
    md = [f"# Controller bench: {rep.controller} — {verdict}", "", summary, ""]
    md += [f"- **{n}**" for n in rep.notes] + ([""] if rep.notes else [])
    md += ["| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in ident.items()]
    for scen, cs in groups:
        md += ["", f"## {scen}", "", "| requirement | value | limit | result |",
               "|---|---|---|---|"]
        md += [f"| {c.requirement} | {c.value} | {c.limit} | {c.verdict} |" for c in cs]
    md += _tables_md(rep)
    md += ["", "## Requirements used", "", "```", json.dumps(req, indent=1), "```", ""]
    (out / "report.md").write_text("\n".join(md))

    # --- HTML -----------------------------------------------------------------------
    e = html.escape
    banner = {"PASS": "pass", "FAIL": "fail"}.get(verdict, "not")
    body = [f'<header class="banner {banner}"><h1>{verdict} — {e(rep.controller)}'
            f'</h1><p>{e(summary)}</p></header>']
    if rep.notes:
        body.append('<div class="notes">' + "".join(f"<p><b>{e(n)}</b></p>" for n in rep.notes)
                    + "</div>")
    body += [
            '<table class="ident">' + "".join(f"<tr><td>{e(k)}</td><td>{e(str(v))}</td></tr>"
                                              for k, v in ident.items()) + "</table>",
            "<h2>Requirements</h2>"]
    for scen, cs in groups:
        rows = "".join(
            f'<tr class="{ {"FAIL": "fail", "pass": "pass", "n/a": "na"}[c.verdict] }">'
            f"<td>{e(c.requirement)}</td><td>{e(c.value)}</td><td>{e(c.limit)}</td>"
            f'<td class="verdict">{c.verdict}</td></tr>' for c in cs)
        body.append(f"<h3>{e(scen)}</h3><table><tr><th>requirement</th><th>value</th>"
                    f"<th>limit</th><th>result</th></tr>{rows}</table>")
    if rep.figures:
        body.append("<h2>Pictures</h2>")
        body += [f"<h3>{e(caption)}</h3>{_img(p, caption)}" for caption, p in rep.figures]
    body += _tables_html(rep)
    body.append(f"<h2>Requirements used</h2><pre>{e(json.dumps(req, indent=1))}</pre>")
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>{e(rep.controller)} bench: {verdict}</title><style>{_CSS}</style>"
            f"</head><body>{''.join(body)}</body></html>\n")
    (out / "report.html").write_text(page)
    return out / "report.md", out / "report.html"


def _tables_md(rep) -> list[str]:
    md = []
    for title, header, rows, note in report_tables(rep):
        md += ["", f"## {title}", ""] + ([note, ""] if note else [])
        md += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        md += ["| " + " | ".join(r) + " |" for r in rows]
    return md


def _tables_html(rep) -> list[str]:
    e = html.escape
    out = []
    for title, header, rows, note in report_tables(rep):
        head = "".join(f"<th>{e(h)}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows)
        out.append(f"<h2>{e(title)}</h2>" + (f"<p>{e(note)}</p>" if note else "")
                   + f"<table><tr>{head}</tr>{body}</table>")
    return out
