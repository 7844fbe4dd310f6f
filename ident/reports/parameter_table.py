"""Parameter tables of fit results, after Table I of "Enhancing tracking
performances of parallel kinematic machines" (Isoglide-4 identification).

Columns: parameter, nominal (CAD) value, identified value, unit, relative standard deviation
σ %; then the condition number, the number of samples, the residual RMS per joint and the
relative error; then numbered notes (large condition number, high σ %, physically implausible
values). :func:`summarize` returns a :class:`Summary` that renders as text, Markdown, CSV,
LaTeX and HTML.
"""

from __future__ import annotations

import csv
import html
import io
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ident.defaults import FORMATS

if TYPE_CHECKING:  # the table takes a fit as data: no import of the estimation stage
    from ident.estimation.result import FitResult

#: Above this condition number the observation matrix is flagged (that paper reports 24.9).
COND_WARN = 200.0
#: Above this relative standard deviation a parameter is flagged as poorly identified.
RSD_WARN = 10.0
#: Base parameters that cannot be negative for a physical robot: diagonal inertias, masses,
#: rotor inertias, viscous and Coulomb friction standing alone, and regrouped masses (sums of
#: masses). Regrouped inertias such as ``XX2R = XX2 - YY2 + ...`` may be negative.
_NON_NEGATIVE = re.compile(r"^((XX|YY|ZZ|Ia|Fv|Fc|Fcp|Fcn|Fst)\d+|M\d+R?)$")


@dataclass(frozen=True)
class Summary:
    """A fit's parameter table with footer lines and numbered notes."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    footer: tuple[str, ...]
    notes: tuple[str, ...]

    def render(self, fmt: str) -> str:
        """Render as ``text``, ``md``, ``csv``, ``tex`` or ``html``."""
        renderers = {"text": self.text, "md": self.markdown, "csv": self.csv, "tex": self.latex, "html": self.html}
        if fmt not in renderers:
            raise ValueError(f"format {fmt!r}: choose one of {', '.join(FORMATS)}")
        return renderers[fmt]()

    def _tail(self) -> list[str]:
        return list(self.footer) + [f"[{i}] {n}" for i, n in enumerate(self.notes, start=1)]

    def text(self) -> str:
        """Fixed-width plain text."""
        widths = [max(len(r[k]) for r in (self.header, *self.rows)) for k in range(len(self.header))]
        line = lambda cells: "  ".join(c.ljust(w) if k in (0, 3) else c.rjust(w) for k, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
        rule = "-" * (sum(widths) + 2 * (len(widths) - 1))
        return "\n".join([line(self.header), rule, *[line(r) for r in self.rows], rule, *self._tail()]) + "\n"

    def markdown(self) -> str:
        """GitHub Markdown table."""
        out = ["| " + " | ".join(self.header) + " |", "|" + "|".join(["---", "---:", "---:", "---", "---:"]) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in self.rows]
        return "\n".join(out + [""] + [f"{x}  " for x in self._tail()]) + "\n"

    def csv(self) -> str:
        """CSV table; footer and notes as ``# `` comment lines."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.header)
        writer.writerows(self.rows)
        return buf.getvalue() + "".join(f"# {x}\n" for x in self._tail())

    def latex(self) -> str:
        """LaTeX ``tabular`` (booktabs) with the footer as a caption-ready paragraph."""
        esc = lambda s: s.replace("\\", r"\textbackslash{}").replace("_", r"\_").replace("%", r"\%").replace("&", r"\&").replace("#", r"\#")  # noqa: E731
        out = [r"\begin{tabular}{lrrlr}", r"\toprule", " & ".join(esc(h) for h in self.header) + r" \\", r"\midrule"]
        out += [" & ".join(esc(c) for c in r) + r" \\" for r in self.rows]
        out += [r"\bottomrule", r"\end{tabular}", ""] + [esc(x) + r"\\" for x in self._tail()]
        return "\n".join(out) + "\n"

    def html(self) -> str:
        """HTML ``<table>`` followed by the footer and an ordered list of notes."""
        e = html.escape
        out = ["<table>", "<thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in self.header) + "</tr></thead>", "<tbody>"]
        out += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in self.rows]
        out += ["</tbody>", "</table>"] + [f"<p>{e(x)}</p>" for x in self.footer]
        if self.notes:
            out += ["<ol>"] + [f"<li>{e(n)}</li>" for n in self.notes] + ["</ol>"]
        return "\n".join(out) + "\n"


def _num(x: float) -> str:
    return f"{x:.4g}"


def _physical_lines(record: dict) -> tuple[str, ...]:
    """Footer lines of a physically consistent fit (see :mod:`ident.estimation.physical`)."""
    eig = ", ".join(f"{body} {value:.3g}" for body, value in record["min_pseudo_inertia_eigenvalue"].items())
    prior = "none" if not record["prior_weight"] else f"{record['prior']}, weight {record['prior_weight']:g}"
    return (
        f"physically consistent (SDP): solver {record['solver']}, status {record['status']}; prior {prior}; "
        f"residual increase {record['residual_increase_percent']:+.3g} points of torque % over "
        f"{record['reference_estimator'].upper()}; σ % are the unconstrained {record['reference_estimator'].upper()} fit's",
        f"active constraints: {', '.join(record['active_constraints']) or 'none'}",
        f"smallest pseudo-inertia eigenvalue per body (SI, ≥ 0: physically consistent): {eig or 'no bodies'}",
    )


def uncertainty_note(details: dict[str, Any]) -> str:
    """Which covariance the σ come from (``fit.json``'s ``uncertainty``; absent in older files: classical)."""
    method = details.get("method", "classical")
    calibration = f"; calibration: {details['calibration']}" if details.get("calibration") else ""
    return _method_note(method, details) + calibration


def _method_note(method: str, details: dict[str, Any]) -> str:
    """What the covariance of ``method`` is, with its details."""
    if method == "hac":
        lags = details.get("lag_s") or []
        span = f" = {lags[0]:.3g} s" if len(set(lags)) == 1 else ""
        return (f"σ from the HAC covariance (Newey–West, Bartlett weights over {details.get('lags')} lags{span} of the "
                "used samples): it allows for correlated and unequal residuals")
    if method == "bootstrap":
        blocks = details.get("block_s") or []
        span = f"{blocks[0]:.3g} s" if len(set(blocks)) == 1 else "per log " + ", ".join(f"{b:.3g} s" for b in blocks)
        rule = {"politis-white": " (Politis–White rule)", "cube-root": " (T^(1/3) rule)"}.get(details.get("block_rule", ""), "")
        return (f"σ from a moving-block bootstrap: {details.get('draws')} draws (seed {details.get('seed')}, "
                f"{details.get('failed_draws', 0)} not identifiable), blocks of {span}{rule}")
    return ("σ from the classical covariance s²(WᵀW)⁻¹: the rows are taken as uncorrelated, so σ are too small when the "
            "residuals are coloured (filtered noise, model errors); see --uncertainty")


def _weighted(result: FitResult) -> bool:
    """Whether the fit's condition number is that of weighted rows (every estimator but OLS)."""
    return result.estimator != "ols"


def _weights_label(result: FitResult) -> str:
    """What weighted the rows of the recorded condition number."""
    return "WLS-weighted (the physical fit's reference)" if result.estimator == "physical" else \
        f"{result.estimator.upper()}-weighted"


def _judged_condition(result: FitResult) -> tuple[float, str]:
    """The condition number the note judges and which matrix it is of: the unweighted rows',
    which ``ident design`` minimises and reports, so the two compare like with like (the
    weights of WLS, IRLS or a physical fit's WLS reference divide each joint's rows by its
    residual scale: the KR15 design run of the README, 26.2 in the design, gave 27.9 unweighted
    and 738 weighted). Older files without ``cond_unweighted``: the recorded one, named."""
    if not _weighted(result):
        return result.cond, "OLS rows, unweighted as in 'ident design'"
    if result.cond_unweighted is not None:
        return result.cond_unweighted, "unweighted rows, as 'ident design' reports it"
    return result.cond, f"{_weights_label(result)} rows; 'ident design' reports the unweighted one"


def _stribeck_lines(model: dict) -> tuple[str, ...]:
    """The Stribeck speed and exponent of each joint with the term, and which a search chose."""
    joints = model.get("stribeck") or {}
    search = model.get("stribeck_search") or {}
    searched, edge = search.get("speeds", {}), set(search.get("at_bound", ()))
    if not joints:
        return ()
    def shown(name: str, st: dict) -> str:
        how = ("searched" + (", at a bound of the range" if name in edge else "")) if name in searched else "given"
        speed = "auto" if st["speed"] is None else f"{st['speed']:.4g}"
        return f"{name} {speed} ({how}, δ {st['exponent']:g})"
    line = "Stribeck speed vs per joint (rad/s or m/s): " + ", ".join(shown(n, st) for n, st in joints.items())
    if searched:
        lo, hi = search["bounds"]
        line += f"; searched on the fit's residual within [{lo:g}, {hi:g}] in {search['fits']} fits"
    return (line,)


def summarize(result: FitResult) -> Summary:
    """Parameter table, footer and notes of a fit result."""
    notes: list[str] = []
    rows = []
    high = []
    negative = []
    for p in result.parameters:
        rsd = "inf" if p.rsd_percent == float("inf") else f"{p.rsd_percent:.2f}"
        if p.rsd_percent > RSD_WARN:
            high.append(p.name)
        if _NON_NEGATIVE.match(p.name) and p.value < 0:
            negative.append(p.name)
        rows.append((p.name, _num(p.nominal), _num(p.value), p.unit, rsd))
    judged, which = _judged_condition(result)
    if judged > COND_WARN:
        notes.append(f"condition number {judged:.4g} > {COND_WARN:g} ({which}): the trajectory excites some "
                     "parameters weakly; design a better one with 'ident design'")
    if high:
        notes.append(f"σ > {RSD_WARN:g} % (poorly identified): {', '.join(high)}")
    if negative:
        notes.append(f"physically implausible (negative): {', '.join(negative)}")
    notes.append(uncertainty_note(result.uncertainty))
    if result.robust:
        r = result.robust
        notes.append(r["note"] if "note" in r else  # another refine step's own note (e.g. iv, didim, tls)
                     f"IRLS with {r['weight'].capitalize()} weights (tuning constant {r['tuning_constant']:g}, scale "
                     f"{r['scale']}): {r['iterations']} iterations, {r['downweighted_percent']:.3g} % of the joint rows "
                     "down-weighted")
    res = ", ".join(f"{j} {v:.4g}" for j, v in result.residual_rms.items())
    cond = f"condition number {result.cond:.5g}"
    if _weighted(result) and result.cond_unweighted is not None:
        cond = (f"condition number {result.cond_unweighted:.5g} of the unweighted rows (as 'ident design' reports it), "
                f"{result.cond:.5g} of the {_weights_label(result)} rows")
    footer = (
        f"estimator {result.estimator.upper()}; {cond}; samples {result.samples}",
        f"relative error {result.relative_error_percent:.3g} % against the filtered torque, "
        f"{result.relative_error_unfiltered_percent:.3g} % against the unfiltered torque (‖τ − Yβ‖/‖τ‖)",
        f"residual RMS per joint (N·m or N): {res}",
        *(_physical_lines(result.physical) if result.physical is not None else ()),
        *_stribeck_lines(result.model),
    )
    header = ("parameter", "nominal", "identified", "unit", "σ %")
    return Summary(header, tuple(rows), footer, tuple(notes))
