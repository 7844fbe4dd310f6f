"""``share:`` in a model file: identical legs (or any repeated sub-chains) with one parameter set.

The sub-chains of a parallel robot are usually identical, which yields identical parameters
for the different chains and fewer minimal parameters (seed 000, section 3.4; seed 001 Table I
identifies the Isoglide-4 with one ``ZZR2``, ``ZZR3``, ``MXR3``, ``M3``, ``M4``, ``MR1`` for its
four legs). A model file declares it::

    share:
      - legs: [leg1, leg2, leg3, leg4]   # names of entries of legs:
        terms: [inertia]                 # default [inertia]; also drive, friction, spring, compensator
      - chains: [[a1, a2], [b1, b2]]     # or the joints of each chain, base to tip (any model)
        terms: [inertia, drive]

The ``k``-th joints of all chains of a group then share the parameters of the given terms,
each in its own link frame: the regressor sums their columns (:mod:`ident.dynamics.sharing`)
and the first chain's parameters (names, nominal values) stand for the group. Corresponding
joints must be of one type and role (actuated, passive, massless) and have equal nominal
parameters of the shared terms (within :data:`EQUAL_RTOL`), so a file whose legs are written
with different link frames (a body along x in one leg, along y in another) is refused with
the leg, joint and parameter that differ: write such legs with rotated ``origin`` s so that
corresponding bodies have the same local parameters.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ident.files.typed_yaml import Fields
from ident.models.robot import SHARE_TERMS, Joint, ShareGroup
from ident.models.spatial import INERTIAL_NAMES

#: Shared nominal values must agree to this relative precision (of the larger magnitude of the
#: joint's values of that term): far above the round-off of reading and transforming them
#: (~1e-16), far below any difference between two bodies written on purpose.
EQUAL_RTOL = 1e-9

_GROUP_KEYS = {"name", "legs", "chains", "terms"}


def read_share(top: Fields, legs: Mapping[str, Sequence[str]], joints: Sequence[Joint]) -> tuple[ShareGroup, ...]:
    """The ``share:`` groups of a model file, validated (see the module notes).

    Parameters
    ----------
    top
        The file's top-level fields.
    legs
        Each leg's joint names (from ``legs:``; empty without it).
    joints
        The model's moving joints, fixed bodies merged.

    Raises
    ------
    ModelError
        A malformed group, an unknown leg, joint or term, a joint in two groups, chains of
        different structure, or shared parameters that differ (the message names file and key).
    """
    raw = top.data.get("share")
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        top.fail("share", "expected a non-empty list of groups {legs: [leg1, leg2, ...], terms: [inertia, ...]}")
    by_name = {j.name: j for j in joints}
    seen: dict[str, str] = {}
    groups = []
    for k, item in enumerate(raw):
        f = Fields(item, top.file, f"share[{k}]")
        f.unknown(_GROUP_KEYS)
        name = f.string("name", default=f"group{k + 1}")
        chains, labels = _chains(f, legs, by_name)
        terms = _terms(f)
        for label, chain in zip(labels, chains):
            for joint in chain:
                if joint in seen:
                    f.fail(f.path("legs" if f.has("legs") else "chains"),
                           f"joint {joint!r} ({label}) is shared in {seen[joint]} already; a joint belongs to one group")
                seen[joint] = f"share[{k}]"
        _check_alike(f, labels, [[by_name[n] for n in chain] for chain in chains], terms)
        groups.append(ShareGroup(name, tuple(tuple(c) for c in chains), terms))
    return tuple(groups)


def _chains(f: Fields, legs: Mapping[str, Sequence[str]], joints: Mapping[str, Joint]
            ) -> tuple[list[list[str]], list[str]]:
    """Each chain's joint names and a label for messages (the leg's name, or ``chain k``)."""
    if f.has("legs") == f.has("chains"):
        f.fail(f.where, "give either legs: [names of legs] or chains: [[joint, ...], ...], one of them")
    key = "legs" if f.has("legs") else "chains"
    value = f.data[key]
    if not isinstance(value, list) or len(value) < 2:
        f.fail(f.path(key), f"expected a list of at least two {'leg names' if key == 'legs' else 'joint lists'}, "
                            f"got {value!r}")
    if key == "legs":
        names = [str(v) for v in value]
        unknown = [n for n in names if n not in legs]
        if unknown:
            f.fail(f.path(key), f"unknown leg {unknown[0]!r}; the legs are {list(legs)}" if legs else
                   "the model has no legs: entries; list the joints of each chain with chains: instead")
        if len(set(names)) != len(names):
            f.fail(f.path(key), f"leg {next(n for n in names if names.count(n) > 1)!r} is listed twice")
        return [list(legs[n]) for n in names], [f"leg {n!r}" for n in names]
    chains = []
    for i, chain in enumerate(value):
        if not isinstance(chain, list) or not chain:
            f.fail(f"{f.path(key)}[{i}]", f"expected a non-empty list of joint names, got {chain!r}")
        unknown = [str(n) for n in chain if str(n) not in joints]
        if unknown:
            f.fail(f"{f.path(key)}[{i}]", f"no moving joint {unknown[0]!r}; joints are {list(joints)}")
        chains.append([str(n) for n in chain])
    flat = [n for c in chains for n in c]
    if len(set(flat)) != len(flat):
        f.fail(f.path(key), f"joint {next(n for n in flat if flat.count(n) > 1)!r} is in two chains")
    return chains, [f"chain {i}" for i in range(len(chains))]


def _terms(f: Fields) -> frozenset[str]:
    value = f.data.get("terms", ["inertia"])
    if not isinstance(value, list) or not value or any(t not in SHARE_TERMS for t in value) \
            or len(set(value)) != len(value):
        f.fail(f.path("terms"), f"expected distinct names among {list(SHARE_TERMS)}, got {value!r}")
    return frozenset(value)


def _check_alike(f: Fields, labels: Sequence[str], chains: Sequence[Sequence[Joint]], terms: frozenset[str]) -> None:
    """Corresponding joints: one type and role, equal nominal parameters of the shared terms."""
    first = chains[0]
    for label, chain in zip(labels[1:], chains[1:]):
        if len(chain) != len(first):
            f.fail(f.where, f"{label} has {len(chain)} joints, {labels[0]} has {len(first)}; shared chains must "
                            "have the same structure")
        for a, b in zip(first, chain):
            for what, value in (("type", lambda j: j.type), ("role", _role)):
                if value(a) != value(b):
                    f.fail(f.where, f"{label}: joint {b.name!r} is {value(b)}, its counterpart {a.name!r} in "
                                    f"{labels[0]} is {value(a)}; shared chains must have the same structure ({what})")
            if "inertia" in terms and b.bounds is not None:
                f.fail(f.where, f"{label}: joint {b.name!r} has bounds; the body is shared, give its bounds on "
                                f"{a.name!r} ({labels[0]}) only")
            for term in sorted(terms):
                diff = _difference(term, a, b)
                if diff is not None:
                    param, va, vb = diff
                    f.fail(f.where, f"{label}: joint {b.name!r} has {param} = {vb}, {a.name!r} of {labels[0]} has {va}; "
                                    f"shared '{term}' parameters must be equal, each in its own link frame (write "
                                    "the legs with rotated origins so corresponding bodies have the same local values)")


def _role(joint: Joint) -> str:
    return "massless" if joint.massless else "actuated" if joint.actuated else "passive"


def _difference(term: str, a: Joint, b: Joint) -> tuple[str, Any, Any] | None:
    """The first parameter of ``term`` whose nominal values differ between ``a`` and ``b``, or ``None``."""
    if term == "inertia":
        va, vb = np.asarray(a.inertia), np.asarray(b.inertia)
        scale = max(float(np.abs(va).max()), float(np.abs(vb).max()))
        off = np.flatnonzero(np.abs(va - vb) > EQUAL_RTOL * scale)
        return None if not off.size else (INERTIAL_NAMES[off[0]], f"{va[off[0]]:.6g}", f"{vb[off[0]]:.6g}")
    if term == "drive":
        pa, pb = ({"rotor_inertia": j.drive.rotor_inertia} for j in (a, b))  # also when --rotor-inertia adds Ia later
    elif term == "friction":
        pa, pb = dict(a.friction.terms), dict(b.friction.terms)
    elif term == "spring":
        pa, pb = ({} if j.spring is None else {"stiffness": j.spring.stiffness, "rest": j.spring.rest} for j in (a, b))
    else:
        pa, pb = ({} if j.compensator is None else {"mass": j.compensator} for j in (a, b))
    for key in sorted(set(pa) | set(pb)):
        x, y = pa.get(key), pb.get(key)
        if x is None or y is None or abs(x - y) > EQUAL_RTOL * max(abs(x), abs(y)):
            return f"{term} {key}", "none" if x is None else f"{x:.6g}", "none" if y is None else f"{y:.6g}"
    return None
