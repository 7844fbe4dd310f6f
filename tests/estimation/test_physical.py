"""Physically consistent fits (``--estimator physical``, :mod:`ident.estimation.physical`) on bundled robots.

Checks are independent of the SDP's own formulation:

* consistency through a different criterion than the pseudo-inertia the solver constrains: mass
  > 0 and the principal moments about the centre of mass non-negative and satisfying the
  triangle inequalities (equivalent for a body with mass, Wensing et al. 2017), and the
  reported smallest eigenvalues recomputed with numpy from ``standard_parameters``;
* the base parameters in fit.json are ``K p`` of the standard ones;
* optimality: the objective, evaluated from the per-joint QR factors (not the stacked, scaled
  problem the solver sees), does not decrease along segments towards other feasible points, and
  SCS (a first-order conic solver) reaches the objective Clarabel (interior point) does;
* the bundled models (serial KR15; five-bar and Delta: loops, passive-joint friction, massless
  links; Isoglide4: gravity compensators) on simulated logs: residual increase over WLS small,
  validation on a second log no more than 0.2 points worse than WLS's;
* poor excitation (4 s logs, 2 % torque noise, KR15): the physical fit predicts the torques of a
  held-out noise-free trajectory better than OLS, seed by seed;
* model-file bounds (mass ± %, COM box) are obeyed, and bad ones give one-line errors;
* acceptance: a solution a round-off short of the margin on a large scaled
  pseudo-inertia (constructed: −5.9e-10 of its largest eigenvalue, as on the Panda) is polished
  and accepted, one −1e-2 short is refused in one line naming the body; both solvers under 1
  and 2 BLAS threads in-process (threadpoolctl) and as subprocesses (``cli.py`` and the library,
  ``OPENBLAS_NUM_THREADS``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from threadpoolctl import threadpool_limits

from cli_checks import run
from ident import base_parameters, build_regressor, load_model
from ident.errors import ModelError
from ident.estimation.first_pass import LogData
from ident.estimation.fit import fit
from ident.estimation.result import FitResult
import ident.estimation.physical as physical
from ident.estimation.physical import PhysicalFitError, PhysicalOptions
from ident.models.robot import InertialBounds
from ident.logs.processing import Processing
from ident.motion.simulate import Noise, simulate
from ident.motion.trajectory import Multisine
from ident.use.validate import validate
from physical_checks import check_document, consistent, min_pseudo_eigenvalue

ROOT = Path(__file__).resolve().parents[2]
KR15 = ROOT / "datasets" / "kuka_kr15" / "model.yaml"
NOISE = Noise(encoder_counts=2**20, position_std=1e-5, torque_relative=0.01)




# -- bundled robots through the command line ---------------------------------------------------
BUNDLED = [("kuka_kr15", ()), ("pick_and_place_4dof", ()), ("five_bar", ()), ("delta", ()),
           ("isoglide4_t3r1", ("--min-speed", "0"))]


@pytest.mark.parametrize(("name", "options"), BUNDLED, ids=[b[0] for b in BUNDLED])
def test_bundled_robot_physical_fit(name: str, options: tuple[str, ...], tmp_path: Path) -> None:
    model = ROOT / "datasets" / name / "model.yaml"
    for log, seed in (("fit.csv", 1), ("val.csv", 2)):
        res = run("simulate", model, "--trajectory", "multisine", "--base-frequency", "0.25", "--duration", "20",
                  "--seed", seed, "--torque-noise", "0.01", "--out", tmp_path / log)
        assert res.exit_code == 0, res.output
    errors = {}
    for estimator in ("wls", "physical"):
        out = tmp_path / f"{estimator}.json"
        res = run("fit", tmp_path / "fit.csv", "--model", model, "--estimator", estimator, *options, "--out", out)
        assert res.exit_code == 0, res.output
        assert ("smallest pseudo-inertia eigenvalue per body" in res.output) == (estimator == "physical")
        res = run("validate", out, tmp_path / "val.csv", "--out", tmp_path / f"{estimator}_val.json")
        assert res.exit_code == 0, res.output
        errors[estimator] = json.loads((tmp_path / f"{estimator}_val.json").read_text())["relative_error_percent"]
    doc = json.loads((tmp_path / "physical.json").read_text())
    robot = load_model(model)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds(), rng=np.random.default_rng(0))
    check_document(doc, base.kb)
    wls = json.loads((tmp_path / "wls.json").read_text())
    increase = doc["relative_error_percent"] - wls["relative_error_percent"]
    assert doc["physical"]["residual_increase_percent"] == pytest.approx(increase, abs=1e-12)
    assert -0.01 <= increase <= 0.3
    assert errors["physical"] <= errors["wls"] + 0.2, errors
    report = run("report", tmp_path / "physical.json")
    assert report.exit_code == 0 and "smallest pseudo-inertia eigenvalue per body" in report.output
    assert "status optimal" in report.output and "residual increase" in report.output
    urdf = model.parent / "model.urdf"
    if urdf.is_file():  # the consistent fit is what ident export takes (ident/use/export.py checks it again)
        res = run("export", tmp_path / "physical.json", "--urdf", urdf, "--out", tmp_path / "identified.urdf")
        assert res.exit_code == 0, res.output


# -- KR15 in memory: poor excitation, optimality, bounds ----------------------------------------
@pytest.fixture(scope="module")
def kr15():
    robot = load_model(KR15)
    reg = build_regressor(robot)
    base = base_parameters(reg, robot.sampling_bounds())
    return robot, reg, base


def _log(robot, reg, seed: int, duration: float, noise: Noise, rng_seed: int) -> LogData:
    """A KR15 multisine log (trajectory seed ``seed``), the nominal parameters as the truth."""
    traj = Multisine.random_within(robot.actuated_names, *robot.sampling_bounds(), 0.1, 5, np.random.default_rng(seed))
    t, q, _, tau = simulate(reg, reg.nominal, traj.evaluate, duration, 1000.0, np.random.default_rng(rng_seed), noise)
    return LogData(f"seed{seed}", t, q, None, tau)


def test_poor_excitation_physical_beats_ols(kr15) -> None:
    """4 s logs, 2 % torque noise: held-out (noise-free, 20 s) torque error, physical < OLS."""
    robot, reg, base = kr15
    held = _log(robot, reg, 99, 20.0, Noise(), 0)
    noisy = Noise(encoder_counts=2**20, position_std=1e-5, torque_relative=0.02)
    for seed in range(3):  # measured: OLS 0.38 / 1.21 / 0.93 %, physical 0.13 / 0.28 / 0.34 %
        logs = [_log(robot, reg, seed, 4.0, noisy, 10 + seed)]
        ols = fit(reg, base, logs, Processing(min_speed=0), "ols")
        phys = fit(reg, base, logs, Processing(min_speed=0), "physical")
        e_ols = validate(reg, base, ols, held).relative_error_percent
        e_phys = validate(reg, base, phys, held).relative_error_percent
        assert phys.physical["active_constraints"], seed  # the constraints did something
        assert e_phys < 0.8 * e_ols, (seed, e_ols, e_phys)


@pytest.fixture(scope="module")
def captured(kr15):
    """A poorly excited KR15 fit's observations and reference estimate (the SDP's inputs)."""
    robot, reg, base = kr15
    logs = [_log(robot, reg, 1, 4.0, Noise(encoder_counts=2**20, position_std=1e-5, torque_relative=0.02), 11)]
    seen = {}
    original = physical.solve_physical

    def spy(acc, est, columns, base_, options):
        seen.update(acc=acc, est=est)
        return original(acc, est, columns, base_, options)

    physical.solve_physical = spy
    try:
        fit(reg, base, logs, Processing(min_speed=0), "physical")
    finally:
        physical.solve_physical = original
    return seen["acc"], seen["est"]


def _objective(acc, est, kb: np.ndarray, p: np.ndarray, nominal: np.ndarray, weight: float) -> float:
    """The physical fit's objective from the per-joint factors (module docstring of ident.estimation.physical)."""
    w = [est.weights[j] for j in acc.joints]
    beta = kb @ p
    rows = sum(f.rows for f in acc.factors)
    sigma_sq = sum(f.residual_sq(est.values) / s**2 for f, s in zip(acc.factors, w)) / (rows - len(beta))
    chi = sum(f.residual_sq(beta) / s**2 for f, s in zip(acc.factors, w)) / sigma_sq
    chi_ref = sum(f.residual_sq(est.values) / s**2 for f, s in zip(acc.factors, w)) / sigma_sq
    effect_sq = sum(np.sum((f.r @ kb) ** 2, axis=0) / s**2 for f, s in zip(acc.factors, w))  # ||R K e_k||²
    return chi - chi_ref + weight / rows * float(np.sum(effect_sq / sigma_sq * (p - nominal) ** 2))


def _random_body(rng: np.random.Generator) -> np.ndarray:
    """Standard parameters of a random physical body (point masses inside a box)."""
    points = rng.uniform(-0.3, 0.3, (5, 3))
    masses = rng.uniform(0.5, 5.0, 5)
    inertia = sum(m * (np.dot(r, r) * np.eye(3) - np.outer(r, r)) for m, r in zip(masses, points))
    ms = masses @ points
    return np.array([inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1], inertia[1, 2], inertia[2, 2],
                     *ms, masses.sum()])


def test_sdp_solution_is_optimal_and_solvers_agree(kr15, captured) -> None:
    _, reg, base = kr15
    acc, est = captured
    weight = 1.0
    nominal = reg.nominal
    clarabel = physical.solve_physical(acc, est, reg.columns, base, PhysicalOptions(weight, solver="CLARABEL"))
    scs = physical.solve_physical(acc, est, reg.columns, base, PhysicalOptions(weight, solver="SCS"))
    p_star = clarabel.standard
    f_star = _objective(acc, est, base.kb, p_star, nominal, weight)
    assert f_star == pytest.approx(clarabel.objective, rel=1e-6)  # the solver's objective is ours
    assert _objective(acc, est, base.kb, scs.standard, nominal, weight) == pytest.approx(f_star, rel=1e-4)
    assert scs.record["solver"] == "SCS" and clarabel.record["solver"] == "CLARABEL"
    # feasible points: the nominal (consistent, friction > 0) and random physical bodies
    rng = np.random.default_rng(5)
    others = [nominal]
    for _ in range(5):
        q = nominal.copy()
        for b in physical.bodies(reg.columns):
            q[list(b.columns)] = _random_body(rng)
        others.append(q)
    for q in others:
        for t in (1e-4, 1e-2, 0.3, 1.0):
            assert _objective(acc, est, base.kb, p_star + t * (q - p_star), nominal, weight) >= f_star - 1e-6 * abs(f_star)
    # the constraints matter: the unconstrained reference is better in chi-square
    assert clarabel.record["chi_square_increase"] > 1.0


def test_no_prior_is_the_best_fit_within_one_chi_square(kr15, captured) -> None:
    _, reg, base = kr15
    acc, est = captured
    sol = physical.solve_physical(acc, est, reg.columns, base, PhysicalOptions(0.0))
    prior = physical.solve_physical(acc, est, reg.columns, base, PhysicalOptions(1.0))
    chi = _objective(acc, est, base.kb, sol.standard, reg.nominal, 0.0)
    assert chi == pytest.approx(sol.record["chi_square_increase"], rel=1e-6, abs=1e-6)
    assert chi <= prior.record["chi_square_increase"] + 1.0 + 1e-6  # a prior costs fit
    assert sol.record["prior"] == "none" and prior.record["prior"] == physical.PRIOR
    masses = [sol.standard[b.columns[9]] for b in physical.bodies(reg.columns)]
    assert max(masses) < 10 * max(reg.nominal[b.columns[9]] for b in physical.bodies(reg.columns))


def test_bounds_are_obeyed_and_reported(kr15, tmp_path) -> None:
    robot, reg, base = kr15
    data = yaml.safe_load(KR15.read_text())
    a3 = next(j for j in data["joints"] if j["name"] == "A3")
    a3["bounds"] = {"mass_percent": 2.0, "com_min": [0.13, -0.1, -0.1], "com_max": [0.2, 0.1, 0.1]}  # nominal x 0.12
    model = tmp_path / "kr15.yaml"
    model.write_text(yaml.safe_dump(data, sort_keys=False))
    bounded = load_model(model)
    assert bounded.joints[2].bounds == InertialBounds(2.0, (0.13, -0.1, -0.1), (0.2, 0.1, 0.1))
    logs = [_log(robot, reg, 3, 10.0, NOISE, 13)]
    res = fit(reg, base, logs, Processing(), "physical", physical=PhysicalOptions.from_robot(bounded))
    p = {s.name: s.value for s in res.standard_parameters}
    m0 = reg.nominal[reg.names.index("M3")]
    assert m0 * 0.98 - 1e-9 <= p["M3"] <= m0 * 1.02 + 1e-9
    com = np.array([p["MX3"], p["MY3"], p["MZ3"]]) / p["M3"]
    assert np.all(com >= np.array([0.13, -0.1, -0.1]) - 1e-7) and np.all(com <= np.array([0.2, 0.1, 0.1]) + 1e-7)
    assert "COM of A3 x ≥ 0.13 m" in res.physical["active_constraints"]
    again = FitResult.from_dict(json.loads(res.to_json()))
    assert again.standard_parameters == res.standard_parameters and again.physical == res.physical


@pytest.mark.parametrize(("bounds", "message"), [
    ({"mass_percent": -1}, "must be ≥ 0"),
    ({"com_min": [0, 0, 0]}, "needs both com_min and com_max"),
    ({"com_min": [0, 0.2, 0], "com_max": [0.1, 0.1, 0.1]}, "com_min ≤ com_max"),
    ({"mass": 3}, "unknown field"),
    ({}, "empty"),
])
def test_bad_bounds_in_model_file(bounds: dict, message: str, tmp_path: Path) -> None:
    data = yaml.safe_load(KR15.read_text())
    data["joints"][1]["bounds"] = bounds
    model = tmp_path / "bad.yaml"
    model.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ModelError, match=message) as info:
        load_model(model)
    assert "\n" not in str(info.value) and "joints[1] (A2)" in str(info.value) and "bounds" in str(info.value)


def test_bounds_on_fixed_joints_or_without_nominal_mass_are_refused(tmp_path: Path) -> None:
    data = yaml.safe_load(KR15.read_text())
    tool = {"name": "tool", "antecedent": "A6", "type": "fixed", "alpha": 0, "d": 0, "theta": 0, "r": 0.1,
            "bounds": {"mass_percent": 5}}
    data["joints"].append(tool)
    model = tmp_path / "fixed.yaml"
    model.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ModelError, match="fixed joint has no .* bounds"):
        load_model(model)
    with pytest.raises(PhysicalFitError, match="mass_percent needs a nominal mass > 0"):
        physical._check_bounds({"A1": InertialBounds(5.0)}, physical.bodies(build_regressor(load_model(KR15)).columns),
                               np.zeros(200))


# -- errors of the command line ----------------------------------------------------------------
@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pp2")
    res = run("simulate", ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml", "--trajectory", "multisine",
              "--duration", "10", "--torque-noise", "0.01", "--out", d / "log.csv")
    assert res.exit_code == 0, res.output
    return d / "log.csv"


def test_prior_weight_options(small_log: Path) -> None:
    model = ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml"
    res = run("fit", small_log, "--model", model, "--prior-weight", "1")
    assert res.exit_code == 2 and "only --estimator physical has a prior" in res.output
    res = run("fit", small_log, "--model", model, "--estimator", "physical", "--prior-weight", "-1")
    assert res.exit_code == 2 and "must be a finite number ≥ 0" in res.output
    res = run("fit", small_log, "--model", model, "--estimator", "physical", "--prior-weight", "1")
    assert res.exit_code == 0, res.output
    assert "prior weighted_euclidean, weight 1" in res.output


def test_inconsistent_cad_prior_is_refused(small_log: Path, tmp_path: Path) -> None:
    data = yaml.safe_load((ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml").read_text())
    data["joints"][1]["inertia"] = {"XX": 1.0, "YY": 0.0, "ZZ": 0.0, "MX": 3.0, "M": 8.0}  # XX > YY + ZZ
    model = tmp_path / "bad_cad.yaml"
    model.write_text(yaml.safe_dump(data, sort_keys=False))
    res = run("fit", small_log, "--model", model, "--estimator", "physical", "--prior-weight", "1")
    assert res.exit_code == 2
    lines = [line for line in res.output.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "not physically consistent: alpha" in lines[0]
    res = run("fit", small_log, "--model", model, "--estimator", "physical")  # no prior: the CAD is not used
    assert res.exit_code == 0, res.output


def test_solver_failure_is_one_line_error(small_log: Path, monkeypatch) -> None:
    import cvxpy

    def fail(self, *args, **kwargs):
        raise cvxpy.error.SolverError(f"{kwargs.get('solver')} could not solve")

    monkeypatch.setattr(cvxpy.Problem, "solve", fail)
    res = run("fit", small_log, "--model", ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml",
              "--estimator", "physical")
    assert res.exit_code == 2
    assert "error: the physically consistent fit failed (CLARABEL: CLARABEL could not solve; SCS: SCS could not solve)" \
        in " ".join(res.output.split())
    assert "Traceback" not in res.output


def test_bounds_on_a_massless_link_are_refused(tmp_path: Path) -> None:
    data = yaml.safe_load(KR15.read_text())
    data["joints"][5].pop("inertia")
    data["joints"][5].update(massless=True, bounds={"mass_percent": 5})
    model = tmp_path / "massless.yaml"
    model.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ModelError, match="massless link has no inertial parameters to bound"):
        load_model(model)



def test_damaged_physical_record_is_a_one_line_error(small_log: Path, tmp_path: Path) -> None:
    fit_json = tmp_path / "fit.json"
    res = run("fit", small_log, "--model", ROOT / "datasets" / "pick_and_place_2dof" / "model.yaml",
              "--estimator", "physical", "--out", fit_json)
    assert res.exit_code == 0, res.output
    doc = json.loads(fit_json.read_text())
    for damage, message in ((lambda d: d["physical"].pop("status"), "physical.status: missing"),
                            (lambda d: d["physical"].update(min_pseudo_inertia_eigenvalue={"z0b": "x"}),
                             "physical.min_pseudo_inertia_eigenvalue.z0b: expected a number"),
                            (lambda d: d.pop("standard_parameters"), "standard_parameters: missing")):
        broken = json.loads(json.dumps(doc))
        damage(broken)
        path = tmp_path / "broken.json"
        path.write_text(json.dumps(broken))
        res = run("report", path)
        assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output, res.output


# -- acceptance and polish (the fit never fails on round-off) ----------------------------------
def _kr15_first_solve(problem) -> np.ndarray:
    """``delta`` of the best-chi-square solve of ``problem`` (Clarabel), as the solver returns it."""
    import cvxpy as cp

    cp.Problem(cp.Minimize(cp.sum_squares(problem.a @ problem.variable)), problem.constraints).solve(
        solver="CLARABEL", **physical.SOLVER_SETTINGS["CLARABEL"])
    return np.asarray(problem.variable.value, dtype=float)


def _with_min_eigenvalue(problem, p: np.ndarray, body: int, relative: float) -> np.ndarray:
    """``p`` with body ``body``'s scaled pseudo-inertia's smallest eigenvalue set to ``relative``
    times its largest (the quantity the old check tested: ``−5.9e-10`` on the Panda)."""
    _, lmap, idx = problem.pseudo[body]
    lam, vec = np.linalg.eigh((lmap @ p[idx]).reshape(4, 4))
    lam[0] = relative * lam[-1]
    q = p.copy()
    q[idx] = np.linalg.lstsq(lmap, ((vec * lam) @ vec.T).ravel(), rcond=None)[0]
    return q


def test_round_off_below_the_margin_is_polished_and_accepted(kr15, captured) -> None:
    """The Panda's failure, constructed on KR15: a link made heavy along a direction the data cannot
    see (a point mass on joint 1's axis, as the best-chi-square solve made Panda link 3: largest
    scaled eigenvalue 7e3), its scaled smallest eigenvalue −5.9e-10 times its largest. That misses
    the imposed margin by a few 1e-9 of the matrix's size, within Clarabel's tolerance: polished
    onto the margin, accepted, the margin and the chi-square change reported."""
    _, reg, base = kr15
    acc, est = captured
    problem = physical.scaled_problem(acc, est, reg.columns, base, PhysicalOptions(0.0))
    x0 = _kr15_first_solve(problem)
    p = problem.standard(x0)
    name, lmap, idx = problem.pseudo[0]
    assert name == "A1"
    mass, z = 1000 * reg.nominal[idx[9]], 0.3  # XX1 YY1 MZ1 M1 do not act on the torques: gravity is along axis 1
    p[idx] += mass * np.array([z * z, 0, 0, z * z, 0, 0, 0, 0, z, 1])
    assert problem.chi_square((p - problem.centre) / problem.d) == pytest.approx(problem.chi_square(x0), rel=1e-9)
    p = _with_min_eigenvalue(problem, p, 0, -5.9e-10)
    x = (p - problem.centre) / problem.d
    check = problem.checks[0]
    assert check.label == "pseudo-inertia of A1 ⪰ 0" and check.size(p) > 1e3
    tolerance = physical.FEASIBILITY_TOLERANCE["CLARABEL"]
    scale = physical.solution_scale(problem, x)
    assert 0 < check.shortfall(p) <= physical.NEAR_FEASIBLE * tolerance * scale  # the premise: near-feasible
    accepted = physical.accept_solution(problem, x, tolerance, problem.chi_square)
    q = problem.standard(accepted.x)
    assert accepted.polished and accepted.shortfall == pytest.approx(check.shortfall(p), rel=1e-12)
    assert accepted.scale == pytest.approx(scale, rel=1e-12)
    lam = np.linalg.eigvalsh((lmap @ q[idx]).reshape(4, 4))
    assert lam[0] >= physical.PSD_MARGIN * (1 - 1e-6)  # on the margin, up to the eigensolver's round-off
    assert accepted.achieved_margin == pytest.approx(min(c.slack(q) for c in problem.checks if c.floor > 0), rel=1e-12)
    assert accepted.achieved_margin >= physical.PSD_MARGIN * (1 - 1e-6)
    assert min_pseudo_eigenvalue(q[idx]) > 0 and consistent(q[idx])
    change = problem.chi_square(accepted.x) - problem.chi_square(x)
    assert accepted.chi_square_change == pytest.approx(change, rel=1e-9, abs=1e-12)
    assert accepted.chi_square_change <= physical.POLISH_CHI_SQUARE  # (it may fall: the constructed point is not optimal)
    np.testing.assert_array_equal(np.delete(q, idx), np.delete(p, idx))  # only that body moved
    # already feasible: nothing to polish
    again = physical.accept_solution(problem, accepted.x, tolerance, problem.chi_square)
    assert not again.polished and again.shortfall == 0 and again.chi_square_change == 0


def test_far_from_feasible_is_refused_in_one_line(kr15, captured, monkeypatch) -> None:
    """A solver "optimal" point whose scaled pseudo-inertia has smallest eigenvalue −1e-2 times its
    largest is refused, by both solvers, with one line naming the body and the shortfall."""
    import cvxpy

    _, reg, base = kr15
    acc, est = captured
    options = PhysicalOptions(1.0)
    problem = physical.scaled_problem(acc, est, reg.columns, base, options)
    good = physical.solve_physical(acc, est, reg.columns, base, options).standard
    bad = _with_min_eigenvalue(problem, good, 1, -1e-2)
    with pytest.raises(physical.SolutionRefused, match="pseudo-inertia of A2 ⪰ 0 misses its margin"):
        physical.accept_solution(problem, (bad - problem.centre) / problem.d, 1e-7, problem.chi_square)

    def optimal_but_far(self, *args, **kwargs):  # what a solver returning that point would give
        self.variables()[0].value = (bad - problem.centre) / problem.d
        self._status = cvxpy.OPTIMAL
        return 0.0

    monkeypatch.setattr(cvxpy.Problem, "solve", optimal_but_far)
    with pytest.raises(PhysicalFitError) as info:
        physical.solve_physical(acc, est, reg.columns, base, options)
    message = str(info.value)
    assert "\n" not in message
    for solver, tol in physical.FEASIBILITY_TOLERANCE.items():
        assert f"{solver}: optimal but pseudo-inertia of A2 ⪰ 0 misses its margin" in message
        assert f"more than 12 × its feasibility tolerance {tol:g} × the solution's scale" in message
    assert "too far from feasible to polish" in message and "would change the chi-square by" in message


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("solver", physical.SOLVERS)
def test_acceptance_under_blas_threads(kr15, captured, solver: str, threads: int) -> None:
    """Both solvers, 1 and 2 BLAS threads (threadpoolctl), with and without a prior: accepted, every
    body consistent (checked independently), the reported margin, polish and chi-square hold."""
    _, reg, base = kr15
    acc, est = captured
    for weight in (0.0, 1.0):
        with threadpool_limits(threads):
            sol = physical.solve_physical(acc, est, reg.columns, base, PhysicalOptions(weight, solver=solver))
        rec = sol.record
        assert rec["solver"] == solver and rec["feasibility_tolerance"] == physical.FEASIBILITY_TOLERANCE[solver]
        tolerance = physical.NEAR_FEASIBLE * rec["feasibility_tolerance"] * rec["solution_scale"]
        assert 0 <= rec["margin_shortfall"] <= tolerance and (rec["polished"] or rec["polish_chi_square_change"] == 0)
        assert rec["achieved_margin"] >= physical.PSD_MARGIN * (1 - 1e-6)
        assert abs(rec["polish_chi_square_change"]) <= physical.POLISH_CHI_SQUARE
        for b in physical.bodies(reg.columns):
            body = sol.standard[list(b.columns)]
            assert consistent(body) and min_pseudo_eigenvalue(body) > 0
        chi = _objective(acc, est, base.kb, sol.standard, reg.nominal, 0.0)
        assert chi == pytest.approx(rec["chi_square_increase"], rel=1e-6, abs=1e-6)
        assert _objective(acc, est, base.kb, sol.standard, reg.nominal, weight) == pytest.approx(sol.objective, rel=1e-6)


@pytest.fixture(scope="module")
def kr15_short_log(tmp_path_factory) -> Path:
    """A poorly excited KR15 log (4 s, 2 % torque noise): the constraints act."""
    log = tmp_path_factory.mktemp("kr15") / "short.csv"
    res = run("simulate", KR15, "--trajectory", "multisine", "--duration", "4", "--seed", "1", "--torque-noise", "0.02",
              "--out", log)
    assert res.exit_code == 0, res.output
    return log


#: A forced solver, as a subprocess: the library (the command line has no solver option).
_FORCED = """
import json, sys
from ident.estimation.fit import fit
from ident.estimation.physical import PhysicalOptions
from ident.estimation.inputs import load_logs, setup_model
from ident.logs.processing import Processing
setup = setup_model(sys.argv[1], None, None)
logs = load_logs([sys.argv[2]], setup.robot, "/joint_states", [1.0] * setup.robot.dof)
res = fit(setup.regressor, setup.base, logs, Processing(), "physical", setup.info,
          physical=PhysicalOptions(float(sys.argv[4]), solver=sys.argv[3]))
print(res.to_json())
"""


@pytest.mark.parametrize("threads", ["1", "2"])
def test_physical_fit_as_subprocess_under_blas_threads(kr15, kr15_short_log: Path, tmp_path: Path, threads: str) -> None:
    """``cli.py fit --estimator physical`` (Clarabel, then SCS) and both solvers forced through the
    library, each in a fresh interpreter with ``OPENBLAS_NUM_THREADS`` 1 and 2: accepted and consistent."""
    _, _, base = kr15
    env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    out = tmp_path / "fit.json"
    for weight in ("0", "1"):
        done = subprocess.run([sys.executable, "cli.py", "fit", str(kr15_short_log), "--model", str(KR15), "--estimator",
                               "physical", "--prior-weight", weight, "--out", str(out), "--force"],
                              cwd=ROOT, env=env, capture_output=True, text=True, check=False)
        assert done.returncode == 0, done.stdout + done.stderr
        docs = [json.loads(out.read_text())]
        for solver in physical.SOLVERS if weight == "0" else ():  # no prior: the two solves
            forced = subprocess.run([sys.executable, "-c", _FORCED, str(KR15), str(kr15_short_log), solver, weight],
                                    cwd=ROOT, env=env, capture_output=True, text=True, check=False)
            assert forced.returncode == 0, forced.stderr
            docs.append(json.loads(forced.stdout))
            assert docs[-1]["physical"]["solver"] == solver
        for doc in docs:
            check_document(doc, base.kb)  # consistency, and the acceptance's record
