"""The drive and friction terms of a model's joints as the user names them (``--friction``).

Light on purpose: ``cli.py`` imports it while ``ident --help`` is answered.
"""

from __future__ import annotations

from collections.abc import Iterable

from ident.defaults import FRICTION_TERMS

#: Help of the ``--friction`` option of every command that builds a model.
FRICTION_HELP = (f"Friction terms at every actuated joint: 'none' or a comma list of {', '.join(FRICTION_TERMS)} "
                 "(stribeck: Fst·exp(−|dq/vs|^δ)·sign(dq), vs and δ from the model file, else δ 2 and vs chosen by "
                 "'ident fit'). Default: the model file's choice (bare URDF: viscous,coulomb).")


def parse_friction(value: str | Iterable[str] | None) -> frozenset[str] | None:
    """Friction terms from ``'none'``, a comma list (``'viscous,coulomb'``) or an iterable of names.

    Parameters
    ----------
    value
        ``None`` keeps the model file's choice; ``'none'`` or an empty iterable means no friction.

    Returns
    -------
    frozenset of str or None
        The terms, each one of :data:`ident.defaults.FRICTION_TERMS`.

    Raises
    ------
    ValueError
        An unknown term, or a text naming none.
    """
    if value is None:
        return None
    text = value if isinstance(value, str) else ",".join(value) or "none"
    if text.strip().lower() == "none":
        return frozenset()
    terms = frozenset(t.strip() for t in text.split(",") if t.strip())
    unknown = sorted(terms - set(FRICTION_TERMS))
    if unknown or not terms:
        raise ValueError(f"--friction {text!r}: unknown term(s) {unknown}; use 'none' or a comma list of "
                         f"{', '.join(FRICTION_TERMS)}")
    return terms
