"""The tables the commands print, as rich renderables (``cli.py`` prints them).

Each function takes a command's result (its JSON document, or the library's result object) and
returns what the command shows on stdout: a list of rich tables, texts and plain strings, in
order. Plain strings are printed as rich markup, as the commands always did.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Union

from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:
    from excitation.design import Design
    from ident.frame.poses import PoseDesign
    from ident.use.sizing import AxisSizing

#: What a command prints: a table, a text, or a string (rich markup).
Shown = Union[Table, Text, str]

_TERM_SYMBOL = {"viscous": "Fv", "coulomb": "Fc", "coulomb_positive": "Fcp", "coulomb_negative": "Fcn", "offset": "Fo",
                "stribeck": "Fst"}


def _term(name: str, joint: dict) -> str:
    """A friction term's symbol; the Stribeck term with its speed (``auto``: chosen by ``ident fit``) and exponent."""
    st = joint.get("stribeck")
    if name != "stribeck" or st is None:
        return _TERM_SYMBOL[name]
    speed = "auto" if st["speed"] is None else f"{st['speed']:g} {'rad/s' if joint['type'] == 'revolute' else 'm/s'}"
    return f"Fst (vs {speed}, δ {st['exponent']:g})"


def _fmt(value: float | None, unit: str = "") -> str:
    if value is None:
        return "–"
    return f"{value:.6g}" + (f" {unit}" if unit else "")


def _finite(value: float) -> str:
    return f"{value:.4g}" if math.isfinite(value) else "–"


def _percent(share: float) -> str:
    """A share as a percentage: whole percents, or 3 significant digits beyond ±10⁵ %."""
    return f"{100 * share:.0f} %" if abs(share) < 1e3 else f"{100 * share:.3g} %"


def model_tables(doc: dict[str, Any]) -> list[Shown]:
    """``ident model``: the name, joints, loop closures, standard and base parameters of an
    ``ident.model/1`` document, and the rank decision."""
    model = doc["model"]
    shown: list[Shown] = [Text.assemble((model["name"], "bold"), f"  ({model['path']})")]
    joints = Table(title="Joints", title_justify="left")
    geared = any(j["gear_ratio"] != 1.0 for j in doc["joints"])
    for col in ("#", "joint", "type", "antecedent", "range", "max speed", "max torque") + (("gear",) if geared else ()) + ("drive terms",):
        joints.add_column(col, no_wrap=col in ("joint", "antecedent"), overflow="fold")
    for j in doc["joints"]:
        lim = j["limits"]
        rev = j["type"] == "revolute"
        pos = "–" if lim["position"] is None else f"[{lim['position'][0]:.4g}, {lim['position'][1]:.4g}] {'rad' if rev else 'm'}"
        terms = ((["Ia"] if j["rotor_inertia"] else []) + [_term(t, j) for t in j["friction"]] + (["K"] if j["spring"] else [])
                 + ([f"Mcomp ({j['compensator']['mass']:g} kg)"] if j.get("compensator") else []))
        if "coupled" in j:
            coupled = " + ".join(f"{v:g}·{k}" for k, v in j["coupled"]["to"].items())
            terms = [f"coupled: q = {coupled}" + (f" + {j['coupled']['offset']:g}" if j["coupled"]["offset"] else "")] + terms
        elif j["passive"]:
            terms = [f"passive (loops), home {j['home']:.4g}"] + terms
        row = [
            str(j["index"]), j["name"], j["type"], j["antecedent"], pos,
            _fmt(lim["velocity"], "rad/s" if rev else "m/s"), _fmt(lim["torque"], "N·m" if rev else "N"),
        ]
        cells = [*row, *([_fmt(j["gear_ratio"])] if geared else []), ", ".join(terms) or "–"]
        joints.add_row(*(Text(c) for c in cells))
    shown.append(joints)
    if doc["loops"]:
        loops = Table(title=f"Loop closures ({doc['degrees_of_freedom']} degrees of freedom, actuated joints only)",
                      title_justify="left")
        for col in ("loop", "type", "equations", "frame a (joint, xyz m)", "frame b (joint, xyz m)"):
            loops.add_column(col)
        for loop in doc["loops"]:
            ends = [f"{loop[side]['joint']}, [{', '.join(f'{x:.4g}' for x in loop[side]['xyz'])}]" for side in ("a", "b")]
            kind = loop["type"] + (f", cone {loop['cone']['angle']:.4g} rad" if "cone" in loop else "")
            loops.add_row(Text(loop["name"]), kind, str(loop["equations"]), Text(ends[0]), Text(ends[1]))
        shown.append(loops)
    std = Table(title=f"Standard parameters ({len(doc['standard'])})", title_justify="left")
    for col in ("parameter", "nominal", "unit"):
        std.add_column(col, justify="right" if col == "nominal" else "left")
    unid = set(doc["unidentifiable"])
    for p in doc["standard"]:
        shared = f" (also {', '.join(p['shared_with'])})" if p.get("shared_with") else ""  # share: identical legs
        std.add_row(Text(p["name"] + shared + (" (no effect)" if p["name"] in unid else "")), _fmt(p["nominal"]), p["unit"])
    shown.append(std)
    base = Table(title=f"Base parameters ({len(doc['base'])})", title_justify="left")
    for col in ("base parameter", "nominal", "unit", "regrouping"):
        base.add_column(col, justify="right" if col == "nominal" else "left", overflow="fold")
    for b in doc["base"]:
        base.add_row(Text(b["name"]), _fmt(b["nominal"]), b["unit"], Text(b["expression"]))
    shown.append(base)
    s = doc["settings"]
    shown.append(Text(
        f"{len(doc['base'])} base parameters of {len(doc['standard'])} standard; "
        f"{len(unid)} have no effect on the torques: {', '.join(doc['unidentifiable']) or 'none'}.\n"
        f"Rank from {s['samples']} random states within the limits (seed {s['seed']}, rtol {s['rtol']:g})."
    ))
    return shown


def validation_tables(doc: dict[str, Any], log: str) -> list[Shown]:
    """``ident validate``: errors per joint of an ``ident.validation/1`` document, and over all joints."""
    table = Table(title=f"Validation on {log} ({doc['samples']} samples)", title_justify="left")
    for col in ("joint", "RMS error", "relative error %", "NRMS %"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for name, m in doc["joints"].items():
        table.add_row(Text(name), f"{m['rms']:.4g}", f"{m['relative_error_percent']:.3g}", f"{m['nrms_percent']:.3g}")
    return [table, f"relative error over all joints: {doc['relative_error_percent']:.3g} % (100·‖τ − τ̂‖/‖τ‖, filtered torque)"]


def design_table(result: Design, base_count: int) -> Table:
    """``ident design``: the design's condition number, predicted σ and worst constraint margins."""
    table = Table(title=f"Design: condition number {result.cond:.4g} ({base_count} base parameters), "
                        f"predicted mean σ {result.predicted_rsd:.3g} % at 1 % torque noise, {result.solve_time:.0f} s; "
                        f"{result.status}",
                  title_justify="left")
    table.add_column("constraint")
    table.add_column("worst margin on the 1 kHz grid", justify="right")
    for name, value in result.margins.values.items():
        table.add_row(name, f"{value:.4g}")
    return table


def export_table(output: str, margins: dict[str, float], masses: dict[str, float]) -> Table:
    """``ident export``: each identified body's mass and pseudo-inertia margin."""
    table = Table(title=f"Identified bodies written to {output}", title_justify="left")
    for col in ("joint", "mass", "smallest pseudo-inertia eigenvalue / largest"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for joint, margin in margins.items():
        table.add_row(Text(joint), f"{masses[joint]:.6g} kg", f"{margin:.3g}")
    return table


def sizing_tables(axes: Sequence[AxisSizing], checked: bool) -> list[Shown]:
    """``ident size``: peak and RMS values per axis, motor side, and the datasheet checks."""
    table = Table(title="Motor sizing (motor side: speed rad/s, torque N·m, power W)", title_justify="left")
    for col in ("axis", "gear ratio", "peak speed", "peak torque", "RMS torque", "peak power", "mean power"):
        table.add_column(col, justify="left" if col == "axis" else "right")
    if checked:
        table.add_column("checks (margin = 1 - value/limit)")
    for a in axes:
        st = a.stats()
        row = [Text(a.joint), f"{a.gear_ratio:g}", f"{st['speed']['peak']:.4g}", f"{st['torque']['peak']:.4g}",
               f"{st['torque']['rms']:.4g}", f"{st['power']['peak']:.4g}", f"{st['power']['mean']:.4g}"]
        if checked:
            row.append(Text("; ".join(f"{c.name} {'pass' if c.passed else 'FAIL'} " + (f"({c.note})" if c.note else _percent(c.margin))
                                      for c in a.checks), style=None if a.passed else "bold red"))
        table.add_row(*row)
    shown: list[Shown] = [table]
    if checked:
        failed = [f"{a.joint} ({', '.join(c.name for c in a.checks if not c.passed)})" for a in axes if not a.passed]
        shown.append(Text("every axis passes" if not failed else "FAILS: " + "; ".join(failed),
                          style="bold green" if not failed else "bold red"))
    return shown


def frame_tables(doc: dict[str, Any]) -> list[Shown]:
    """``ident frame``: the 12 elements of H_c0 of an ``ident.frame/1`` document with their σ,
    the residuals, the rotation's checks and the scatter of four-point solutions."""
    lin, rig, spread = doc["linear"], doc["rigid"], doc["four_point_subsets"]
    table = Table(title=f"H_c0 from {doc['points']} point pairs (P0 = H_c0 Pc): linear least squares, cond "
                        f"{lin['cond']:.4g}, and rigid motion (rotation orthonormal)", title_justify="left")
    cols = ["element", "linear", "σ", "σ %", "rigid", "σ rigid", "rigid − linear (σ)"]
    if spread is not None:
        cols += ["4-point mean", "4-point std", "std / σ"]
    for col in cols:
        table.add_column(col, justify="left" if col == "element" else "right")
    for k, e in enumerate(doc["elements"]):
        diff = (e["rigid"] - e["linear"]) / e["std"] if e["std"] else math.nan
        row = [e["name"], f"{e['linear']:.6g}", *map(_finite, (e["std"], e["rsd_percent"])), f"{e['rigid']:.6g}",
               _finite(e["rigid_std"]), _finite(diff)]
        if spread is not None:
            row += [f"{spread['mean'][k]:.6g}", *map(_finite, (spread["std"][k], spread["std_over_sigma"][k]))]
        table.add_row(*row)
    mm = [f"{1000 * v:.3g}" for v in lin["residual_rms"]], [f"{1000 * v:.3g}" for v in rig["residual_rms"]]
    shown: list[Shown] = [
        table,
        Text(f"residual RMS x, y, z: linear {', '.join(mm[0])} mm (largest {1000 * lin['residual_max']:.3g} mm); "
             f"rigid {', '.join(mm[1])} mm (largest {1000 * rig['residual_max']:.3g} mm)"),
        Text(f"rigid rotation: det {rig['det']:.12f}, ‖RᵀR − 1‖ {rig['orthonormality_error']:.2g}; linear 3x3 "
             f"block singular values {', '.join(f'{v:.5g}' for v in lin['block_singular_values'])} (1 for a rotation)"),
    ]
    if spread is None:
        return [*shown, Text("4 points determine the 12 elements exactly: no residual, so no σ; measure at least 5 poses.")]
    ratio = sorted(r for r in spread["std_over_sigma"] if math.isfinite(r))
    drawn = (f"{spread['drawn']} random four-point subsets of the C({doc['points']}, 4) = {spread['total']}"
             if spread["sampled"] else f"all C({doc['points']}, 4) = {spread['total']} four-point subsets")
    return [*shown, Text(f"exact solutions of {drawn} ({spread['degenerate']} coplanar, skipped) scatter "
                         f"{ratio[0]:.3g} to {ratio[-1]:.3g} times the σ of the fit over all points (median "
                         f"{ratio[len(ratio) // 2]:.3g}): fit all the points at once (Teodorescu et al. 2016, Fig. 9)")]


def frame_design_table(result: PoseDesign, count: int) -> Table:
    """``ident frame --design N``: the chosen poses, the marker's positions and the camera's predicted view."""
    import numpy as np

    table = Table(title=f"{count} poses for H_c0: cond {result.cond:.4g}; best of 200 random sets of {count} visible "
                        f"poses {result.random_cond:.4g} (ratio {result.random_cond / result.cond:.3g}); "
                        f"the camera sees {result.visible} of {result.candidates} candidates", title_justify="left")
    for col in ("pose", *result.joints, "x0", "y0", "z0", "xc predicted", "yc predicted", "zc predicted"):
        table.add_column(col, justify="right")
    for k, row in enumerate(np.hstack([result.q, result.p0, result.pc])):
        table.add_row(str(k + 1), *(f"{v:.4f}" for v in row))
    return table


def outliers_table(doc: dict[str, Any]) -> Shown:
    """``ident fleet``: the robots outside their fleet's spread, from an ``ident.fleet/1`` document."""
    if not doc["outliers"]:
        return f"No robot outside its fleet's spread by more than k = {doc['k']:g} (|z| > k)."
    table = Table(title=f"Outliers: |z| > {doc['k']:g}, z = (x − median) / √(s² + σ²)", title_justify="left")
    for col in ("robot", "date", "parameter", "value", "σ", "fleet median", "spread s", "unit", "z"):
        table.add_column(col, justify="left" if col in ("robot", "date", "parameter", "unit") else "right")
    for o in doc["outliers"]:
        table.add_row(Text(o["robot"]), o["date"] or "–", o["parameter"], _fmt(o["value"]), _fmt(o["std"]),
                      _fmt(o["median"]), _fmt(o["spread"]), o["unit"], f"{o['z']:+.3g}")
    return table
