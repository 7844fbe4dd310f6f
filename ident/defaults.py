"""Default settings and vocabularies shared by the library and the command line.

This module imports nothing beyond the standard library, so that ``ident --help`` and option
parsing start without loading numpy, scipy or casadi. The modules that use a value re-export it
(``ident.dynamics.base.RTOL``, ``ident.models.robot.FRICTION_TERMS``, ``ident.reports.parameter_table.FORMATS``,
``ident.logs.processing.Processing``, ``excitation.design.DesignSettings``).
"""

from __future__ import annotations

#: Friction / drive terms that can be modelled per joint, in column order.
FRICTION_TERMS: tuple[str, ...] = ("viscous", "coulomb", "coulomb_positive", "coulomb_negative", "offset", "stribeck")
#: Stribeck term (``Fst·exp(−|dq/vs|^δ)·sign(dq)``, :mod:`ident.models.terms`): the exponent δ when
#: the model file gives none (Armstrong-Hélouvry, Dupont, Canudas de Wit 1994 use δ = 2).
STRIBECK_EXPONENT = 2.0
#: The Stribeck speed vs (rad/s or m/s) a model with ``speed: auto`` is evaluated at wherever no
#: fit chooses it (``ident model``, ``ident design``, ``ident simulate``).
STRIBECK_SPEED = 0.05
#: ``ident fit``'s search for an ``auto`` Stribeck speed: bounds of vs (rad/s or m/s, searched on
#: log vs) and the tolerance on log vs (a relative tolerance on vs of about 1 %).
STRIBECK_SPEED_RANGE: tuple[float, float] = (1e-3, 1.0)
STRIBECK_LOG_TOLERANCE = 0.01
#: Relative rank tolerance on unit-norm regressor columns (see :mod:`ident.dynamics.base`).
RTOL = 1e-6
#: Parameter-table formats of ``ident fit`` and ``ident report``.
FORMATS: tuple[str, ...] = ("text", "md", "csv", "tex", "html")
#: The default σ method of ``ident fit --uncertainty`` (the methods: the table of
#: :mod:`ident.estimation.covariances`; the estimators: the registry of
#: :mod:`ident.estimation.estimators`), the one whose σ cover the truth on real data (the Panda
#: log's halves, ``tests/estimation/test_sigma_panda.py``) and in simulations
#: (``tests/estimation/test_uncertainty.py``, ``tests/estimation/test_calibration.py``): ``bench/calibration.py``.
UNCERTAINTY = "bootstrap"
#: Draws of the moving-block bootstrap.
BOOTSTRAP_DRAWS = 200
#: Block-length rules of the moving-block bootstrap (:mod:`ident.estimation.uncertainty`) and the default.
BOOTSTRAP_BLOCK_RULES: tuple[str, ...] = ("politis-white", "cube-root")
BOOTSTRAP_BLOCK_RULE = "politis-white"
#: Low-pass cut-off (Hz) and Butterworth order of ``ident fit``'s signal processing (chosen by
#: ``bench/defaults.py``, see :mod:`ident.logs.processing`).
CUTOFF_HZ = 10.0
FILTER_ORDER = 4
#: Joint rows slower than this (rad/s or m/s) are excluded from ``ident fit``'s estimation (see
#: :mod:`ident.logs.processing`: a stopping joint sticks; chosen by ``bench/defaults.py``).
MIN_SPEED = 0.02
#: Cut-off periods excluded on each side of a joint row slower than ``--min-speed``, for a tree
#: (serial arm) and for a closed chain; ``--min-speed-guard`` overrides both. Chosen by
#: ``bench/defaults.py`` and ``bench/calibration.py``: any guard costs the real Panda log held-out
#: accuracy, so trees have none; on the simulated Delta with 20-bit encoders the reversals of the
#: arms, filtered into neighbouring rows, bias the fit by 1.3σ RMS without a guard and 0.3σ with 0.25
#: periods (the σ then cover the truth), and no real closed-chain log is at hand to say otherwise.
MIN_SPEED_GUARD = 0.0
MIN_SPEED_GUARD_CLOSED = 0.25
#: Weight of the predicted mean relative σ in ``ident design``'s objective.
SIGMA_WEIGHT = 0.25
#: ``ident design --singularity``: closed chains keep the singularity measure above this share of
#: its value at the reference configuration (:class:`excitation.design.DesignSettings`).
SINGULARITY = 0.3
#: ``ident export`` accepts pseudo-inertia eigenvalues down to minus this times the body's largest
#: (round-off and the SDP solver's tolerance), and rotor inertias and friction coefficients down
#: to minus this times the largest of their kind.
PHYSICAL_TOLERANCE = 1e-6
#: ``ident fleet --k``: a robot is an outlier on a base parameter when its deviation from the fleet
#: median exceeds this many robust spreads (:mod:`ident.fleet.report`).
FLEET_K = 3.5
#: ``ident fit --clock`` (:mod:`ident.logs.clock`): rebuild a log's time stamps from its controller's
#: ticks when the log shows receive-time stamps (``auto``), never (``logged``) or always (``ticks``);
#: the default chosen by ``bench/defaults.py``.
CLOCKS: tuple[str, ...] = ("auto", "logged", "ticks")
CLOCK = "auto"
