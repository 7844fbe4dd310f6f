"""The fleet report of ``ident fleet``: each base parameter across robots, and the outliers.

Robots are grouped by robot type (the model file's content and the base parameters). Per group
and base parameter, over the robots' latest fits (the latest date of each robot):

* the fleet ``median`` and a robust spread ``s = 1.4826 · MAD`` (median absolute deviation
  from the median, scaled to be the standard deviation for normally spread values, and not
  pulled by the outliers it is meant to find);
* per robot the deviation ``z = (x − median) / √(s² + σ²)``, with ``σ`` the robot's own
  standard deviation of ``x``: a robot whose fit is poorly determined is not called an outlier
  for its noise alone;
* a robot is an outlier on the parameter when ``|z| > k`` (default 3.5, the cut-off Iglewicz and
  Hoaglin recommend for this MAD-based "modified z-score", *How to Detect and Handle Outliers*,
  1993), given at least :data:`MIN_ROBOTS` robots in the group.

Earlier dates of a robot get their ``z`` against the same median and spread, so that a
parameter drifting away from the fleet (wear) shows over dates.

:func:`fleet_document` builds the ``ident.fleet/1`` document; :func:`write_report` writes it with
``fleet.md``, ``fleet.html`` and a plot per parameter (:func:`ident.reports.plots.plot_fleet_parameter`).
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ident import defaults
from ident.estimation.result import FitResult
from ident.files.outputs import json_text, write_atomic

SCHEMA = "ident.fleet/1"
#: Default outlier threshold on |z|.
K = defaults.FLEET_K
#: MAD to the standard deviation of normally spread values (1 / Φ⁻¹(3/4)).
MAD_TO_SD = 1.4826
#: Fewer robots than this in a group: statistics, but no outliers. The MAD's spread estimate has a
#: relative standard deviation of about 1.17/√n over n robots (efficiency 37 % for normal values):
#: 37 % at 10 robots, 48 % at 6, where a 6-robot simulated fleet without faults had two robots
#: called outliers at |z| ≈ 10 by a spread that came out 5 times too small.
MIN_ROBOTS = 10
RULE = "|z| > k, z = (x − median) / √(s² + σ²), s = 1.4826·MAD over the robots' latest fits"


@dataclass(frozen=True)
class Row:
    """One manifest row's state after a run.

    Attributes
    ----------
    robot, date, label
        The row.
    fit
        Its ``fit.json``, relative to the output directory.
    status
        ``"fitted"`` (this run), ``"up to date"`` (kept) or ``"failed"``.
    result
        The fit (``None`` when failed).
    error
        The one-line failure.
    seconds
        Time of this run's fit.
    warnings
        The library's warnings during the fit.
    """

    robot: str
    date: str | None
    label: str
    fit: str
    status: str
    result: FitResult | None = None
    error: str | None = None
    seconds: float | None = None
    warnings: tuple[str, ...] = ()


def deviations(values: NDArray[np.float64], std: NDArray[np.float64]) -> tuple[float, float, NDArray[np.float64]]:
    """Fleet median, robust spread ``s = 1.4826·MAD`` and per value ``z = (x − median) / √(s² + σ²)``
    (``±inf`` where both ``s`` and ``σ`` are 0 and ``x`` is not the median, 0 where it is)."""
    median = float(np.median(values))
    spread = MAD_TO_SD * float(np.median(np.abs(values - median)))
    return median, spread, z_scores(values, std, median, spread)


def z_scores(values: NDArray[np.float64], std: NDArray[np.float64], median: float, spread: float) -> NDArray[np.float64]:
    """``(x − median) / √(spread² + σ²)`` (see :func:`deviations`)."""
    scale = np.sqrt(spread**2 + np.nan_to_num(std, nan=0.0) ** 2)
    dev = np.asarray(values, dtype=float) - median
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(scale > 0, dev / np.where(scale > 0, scale, 1.0), np.where(dev == 0, 0.0, np.sign(dev) * np.inf))


def _latest(rows: Sequence[Row]) -> dict[str, Row]:
    """Per robot, its fit of the latest date."""
    latest: dict[str, Row] = {}
    for row in rows:
        if row.robot not in latest or (row.date or "") > (latest[row.robot].date or ""):
            latest[row.robot] = row
    return latest


def _groups(rows: Sequence[Row]) -> list[list[Row]]:
    """Successful fits by robot type (model content and base parameter names), in manifest order."""
    groups: dict[tuple[Any, ...], list[Row]] = {}
    for row in rows:
        if row.result is not None:
            key = (row.result.model.get("sha256"), tuple(row.result.model.get("friction_modelled") or ()), row.result.names)
            groups.setdefault(key, []).append(row)
    return list(groups.values())


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "model"


def _group(rows: list[Row], k: float, slug: str) -> dict[str, Any]:
    latest = _latest(rows)
    first = rows[0].result
    assert first is not None
    flagging = len(latest) >= MIN_ROBOTS
    parameters = []
    for i, name in enumerate(first.names):
        current = [r for r in latest.values() if np.isfinite(r.result.values[i])]  # type: ignore[union-attr]
        x = np.array([r.result.values[i] for r in current])  # type: ignore[union-attr]
        s = np.array([r.result.std[i] for r in current])  # type: ignore[union-attr]
        median, spread, _ = deviations(x, s) if len(x) else (float("nan"), float("nan"), x)
        values = []
        for r in rows:
            p = r.result.parameters[i]  # type: ignore[union-attr]
            z = float(z_scores(np.array([p.value]), np.array([p.std]), median, spread)[0])
            is_latest = latest[r.robot] is r
            values.append({"robot": r.robot, "date": r.date, "value": p.value, "std": p.std, "z": z, "latest": is_latest,
                           "outlier": bool(flagging and is_latest and abs(z) > k)})
        p0 = first.parameters[i]
        parameters.append({
            "name": name, "unit": p0.unit, "nominal": p0.nominal, "expression": p0.expression, "robots": len(x),
            "median": median, "spread": spread,
            "spread_percent": 100 * spread / abs(median) if median else float("nan"),
            "min": float(x.min()) if len(x) else float("nan"), "max": float(x.max()) if len(x) else float("nan"),
            "values": values, "plot": f"plots/{slug}/{name}.png",
        })
    return {"model": {key: first.model.get(key) for key in ("name", "path", "sha256", "friction_modelled")},
            "slug": slug, "robots": sorted(latest), "flagging": flagging, "parameters": parameters}


def fleet_document(rows: Sequence[Row], k: float = K, manifest: str = "", options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``ident.fleet/1`` document of a run (see the module docstring for the statistics).

    Raises
    ------
    ValueError
        ``k`` is not a finite number > 0.
    """
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"--k {k}: the outlier threshold must be a finite number > 0 (e.g. {K})")
    slugs: list[str] = []
    groups = []
    for members in _groups(rows):
        base = _slug(str(members[0].result.model.get("name") or "model"))  # type: ignore[union-attr]
        slug = base if base not in slugs else f"{base}-{len(slugs) + 1}"
        slugs.append(slug)
        groups.append(_group(members, k, slug))
    outliers = [{"robot": v["robot"], "date": v["date"], "parameter": p["name"], "unit": p["unit"], "value": v["value"],
                 "std": v["std"], "median": p["median"], "spread": p["spread"], "z": v["z"], "model": g["model"]["name"]}
                for g in groups for p in g["parameters"] for v in p["values"] if v["outlier"]]
    outliers.sort(key=lambda o: -abs(o["z"]))
    counts = {status: sum(r.status == status for r in rows) for status in ("fitted", "up to date", "failed")}
    return {
        "schema": SCHEMA, "manifest": manifest, "k": k, "rule": RULE, "min_robots": MIN_ROBOTS,
        "options": options or {}, "counts": {"rows": len(rows), **counts},
        "rows": [{"robot": r.robot, "date": r.date, "label": r.label, "fit": r.fit, "status": r.status, "error": r.error,
                  "seconds": r.seconds, "warnings": list(r.warnings)} for r in rows],
        "failed": [{"robot": r.robot, "date": r.date, "error": r.error} for r in rows if r.status == "failed"],
        "outliers": outliers, "groups": groups,
    }


# -- rendering ----------------------------------------------------------------------------------

Table = tuple[list[str], list[list[str]]]


def _g(x: Any) -> str:
    return "–" if x is None else (f"{x:.4g}" if isinstance(x, float) else str(x))


def _sections(doc: dict[str, Any]) -> list[tuple[str, list[str], Table | None, list[tuple[str, str]]]]:
    """The report as (title, paragraphs, table, images) sections, rendered as Markdown or HTML."""
    c = doc["counts"]
    intro = [f"{c['rows']} fits of {len({r['robot'] for r in doc['rows']})} robots from {doc['manifest']}: "
             f"{c['fitted']} fitted in this run, {c['up to date']} up to date, {c['failed']} failed.",
             f"Outlier rule: {doc['rule']}; k = {doc['k']:g}; needs at least {doc['min_robots']} robots of a type."]
    sections: list[tuple[str, list[str], Table | None, list[tuple[str, str]]]] = [("Fleet report", intro, None, [])]
    if doc["failed"]:
        sections.append(("Failed fits", [], (["robot", "date", "error"],
                                             [[f["robot"], f["date"] or "–", f["error"]] for f in doc["failed"]]), []))
    rows = [[o["robot"], o["date"] or "–", o["parameter"], _g(o["value"]), _g(o["std"]), _g(o["median"]), _g(o["spread"]),
             o["unit"], f"{o['z']:+.3g}"] for o in doc["outliers"]]
    sections.append(("Outliers (maintenance signals)",
                     [] if rows else [f"No robot lies outside its fleet's spread by more than k = {doc['k']:g}."],
                     (["robot", "date", "parameter", "value", "σ", "fleet median", "spread s", "unit", "z"], rows) if rows else None,
                     []))
    for g in doc["groups"]:
        header = ["parameter", "unit", "nominal", "median", "spread s", "s %", "min", "max", "robots", "outliers"]
        table = [[p["name"], p["unit"], _g(p["nominal"]), _g(p["median"]), _g(p["spread"]), _g(p["spread_percent"]),
                  _g(p["min"]), _g(p["max"]), str(p["robots"]),
                  ", ".join(v["robot"] for v in p["values"] if v["outlier"]) or "–"] for p in g["parameters"]]
        note = [] if g["flagging"] else [f"Only {len(g['robots'])} robots: no outliers are called."]
        sections.append((f"{g['model']['name']} ({len(g['robots'])} robots)", note, (header, table),
                         [(p["name"], p["plot"]) for p in g["parameters"]]))
    return sections


def render_markdown(doc: dict[str, Any]) -> str:
    """``fleet.md``."""
    out = []
    for level, (title, paragraphs, table, images) in enumerate(_sections(doc)):
        out += [("# " if level == 0 else "## ") + title, ""] + [p + "\n" for p in paragraphs]
        if table is not None:
            header, rows = table
            out += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows] + [""]
        out += [f"![{name}]({path})" for name, path in images] + ([""] if images else [])
    return "\n".join(out)


def render_html(doc: dict[str, Any]) -> str:
    """``fleet.html`` (one page; the plots are linked PNG files beside it)."""
    e = html.escape
    out = ["<!DOCTYPE html>", '<html><head><meta charset="utf-8"><title>Fleet report</title>',
           "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
           "td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}td:first-child{text-align:left}"
           "img{max-width:100%}</style></head><body>"]
    for level, (title, paragraphs, table, images) in enumerate(_sections(doc)):
        tag = "h1" if level == 0 else "h2"
        out += [f"<{tag}>{e(title)}</{tag}>"] + [f"<p>{e(p)}</p>" for p in paragraphs]
        if table is not None:
            header, rows = table
            out += ["<table><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr></thead><tbody>"]
            out += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows] + ["</tbody></table>"]
        out += [f'<p><img src="{e(path)}" alt="{e(name)}"></p>' for name, path in images]
    return "\n".join(out + ["</body></html>", ""])


def write_report(out: str | Path, doc: dict[str, Any]) -> list[Path]:
    """Write ``fleet.json``, ``fleet.md``, ``fleet.html`` and the plots into ``out`` (atomically, replacing)."""
    from ident.reports.plots import plot_fleet_parameter

    out = Path(out)
    written = [plot_fleet_parameter(p, doc["k"], out / p["plot"], force=True) for g in doc["groups"] for p in g["parameters"]]
    written += [write_atomic(out / "fleet.json", json_text(doc), force=True),
                write_atomic(out / "fleet.md", render_markdown(doc), force=True),
                write_atomic(out / "fleet.html", render_html(doc), force=True)]
    return written
