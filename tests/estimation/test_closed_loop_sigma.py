"""σ of the closed-loop estimators and of TLS by HAC and the moving-block bootstrap.

* **IV with the regressors as instruments is least squares, σ too**: the IV estimating
  equation ``Zᵀ W² (τ − Y β) = 0`` with ``Z = Y`` is the normal equations, so its HAC sandwich
  ``(ZᵀW²Y)^{-1} Ω (YᵀW²Z)^{-1}`` is WLS's, and its bootstrap draws (same seed: the same blocks)
  are WLS's draws with the Jacobian held at the whole fit's (IV's draws hold it; WLS's own
  bootstrap re-solves, so IV's bootstrap σ is not WLS's default σ here), to round-off: a few hundred ulps times the condition number of the weighted rows
  (the IV factors go through two QR factorisations where WLS has one).
* **A bootstrap draw is what the estimator makes of the draw's rows**: the draw's one-step IV
  estimate ``β + (ZᵀW²Y)^{-1} Z_dᵀ W² (τ_d − Y_d β)`` (the whole fit's Jacobian: a re-solved
  just-identified IV has no finite moments) and its total least squares, both of the rows the
  draw takes (repeated as often as it takes them), equal what the bootstrap computes from its
  segment sums, to round-off.
* **Calibrated**: on an errors-in-variables problem with known truth, the IV estimate's HAC and
  bootstrap σ cover the truth at the normal rates (binomial bands, as ``test_calibration.py``).
* **A diverging loop**: an estimate whose closed loop diverges is moved halfway back towards
  the last one that ran until it runs (at most ``MAX_HALVINGS`` times, then that one is kept),
  and the start also until its loop runs at the asked rate (else it is integrated faster);
  a start that diverges all the way is an error that says what to check (the step rule checked
  with a stand-in for the simulation).
* End to end, the default ``--uncertainty`` (bootstrap) and ``hac`` run for ``iv`` and
  ``didim`` on a closed-loop log written by ``ident simulate --closed-loop``, the bootstrap
  for ``tls``; ``tls`` with ``hac`` is a one-line error.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.stats

from cli_checks import one_line_error, run, simulated_logs
from ident.estimation import bootstrap as boot
from ident.estimation import tls
from ident.estimation.closed_loop import MAX_HALVINGS, _Loop, solve
from ident.estimation.controller import MAX_RATE_FACTOR, ControllerSpec, DivergenceError, RateError
from ident.estimation.least_squares import Estimate
from ident.estimation.passes import Passes
from ident.estimation.uncertainty import Equation, Fitted, InstrumentedRows, JointWeights, UncertaintySettings, hac
from ident.logs.processing import Rows
from test_closed_loop import MODEL, closed_loop_log

EPS = np.finfo(float).eps
N, DOF, P = 600, 2, 4


def rows_of(seed: int, noise: float = 0.1) -> tuple[list[Rows], np.ndarray]:
    """A log's rows in chunks: random regressor rows, AR(1) torque noise (ρ = 0.8) per joint."""
    rng = np.random.default_rng(seed)
    yb = rng.standard_normal((N, DOF, P)) * np.array([1.0, 3.0, 0.5, 2.0])
    e = np.zeros((N, DOF))
    for t in range(1, N):
        e[t] = 0.8 * e[t - 1] + rng.standard_normal(DOF)
    tau = yb @ np.array([1.0, -2.0, 0.5, 3.0]) + noise * e * np.array([1.0, 5.0])
    keep = np.ones((N, DOF), dtype=bool)
    keep[::7, 1] = False
    index = np.arange(N)
    chunks = [Rows(index[s:s + 100], index[s:s + 100] / 50.0, yb[s:s + 100], tau[s:s + 100], tau[s:s + 100],
                   keep[s:s + 100], False) for s in range(0, N, 100)]
    return chunks, yb


def estimate(beta: np.ndarray, r_inv: np.ndarray) -> Estimate:
    """An :class:`Estimate` with the fields the σ methods read (values and ``R^{-1}``)."""
    nan = np.full(len(beta), np.nan)
    return Estimate(tuple(f"b{i}" for i in range(len(beta))), beta, nan, nan, np.eye(len(beta)), 1.0, N, {}, 0.0, 0.0,
                    "wls", {}, r_inv)


def passes(chunks: list[Rows]) -> Passes:
    return Passes([chunks], lambda i, push: None, 1, (N,), (50.0,), ("log",))


def factors(chunks: list[Rows], instruments: bool) -> list[np.ndarray]:
    """Per joint, the triangular factor of ``[Z | Y | τ]`` (``Z = Y``) or ``[Y | τ]``."""
    out = []
    for j in range(DOF):
        parts = [np.column_stack([*([c.yb[c.keep[:, j], j]] * (2 if instruments else 1)), c.tau[c.keep[:, j], j]])
                 for c in chunks]
        out.append(np.linalg.qr(np.vstack(parts), mode="r"))
    return out


@pytest.mark.parametrize("method", ["hac", "bootstrap"])
def test_iv_with_the_regressors_as_instruments_has_the_wls_sigma(method: str) -> None:
    chunks, _ = rows_of(1)
    scales = np.array([0.2, 1.5])
    beta_ls, r_ls, _, cond = solve("didim", factors(chunks, False), scales, P)  # DIDIM's solve: WLS of [Y | τ]
    beta_iv, r_iv, left, _ = solve("iv", factors(chunks, True), scales, P)
    instrumented = [InstrumentedRows(**{f.name: getattr(c, f.name) for f in dataclasses.fields(c)}, zb=c.yb) for c in chunks]
    settings = UncertaintySettings(method, draws=300, seed=7)
    rows = int(sum(c.keep.sum() for c in chunks))
    compute = hac if method == "hac" else boot.bootstrap
    # the bootstrap holds IV's Jacobian at the whole fit's (boot.solve_draws): least squares' draws alike
    same = Equation(None, functools.partial(boot.solve_draws, instrumented=True)) if method == "bootstrap" else Equation()
    wls = compute(settings, Fitted(estimate(beta_ls, r_ls), JointWeights(scales), rows, same), passes(chunks))
    iv = compute(settings, Fitted(estimate(beta_iv, r_iv), JointWeights(scales), rows, Equation(left)), passes(instrumented))
    tol = 500 * EPS * cond
    assert not np.allclose(r_iv @ r_iv.T, r_ls @ r_ls.T, rtol=0, atol=0)  # two different computations
    np.testing.assert_allclose(np.sqrt(np.diag(iv.covariance)), np.sqrt(np.diag(wls.covariance)), rtol=tol)
    assert iv.details == wls.details


def draw_rows(chunks: list[Rows], counts: np.ndarray, instruments: np.ndarray | None, w: np.ndarray):
    """The draw's weighted rows (each sample repeated ``counts[t]`` times): ``Z``, ``Y``, ``τ`` stacked over joints."""
    yb = np.concatenate([c.yb for c in chunks])
    tau = np.concatenate([c.tau for c in chunks])
    zb = yb if instruments is None else instruments
    keep = np.concatenate([c.keep for c in chunks])
    take = np.repeat(np.arange(N), counts.astype(int))
    ww = (keep / w)[take]
    flat = lambda a: (a[take] * ww[..., None]).reshape(-1, P)  # noqa: E731
    return flat(zb), flat(yb), (tau[take] * ww).ravel()


def test_a_bootstrap_draw_is_the_one_step_iv_and_the_tls_of_its_rows() -> None:
    chunks, yb = rows_of(2, noise=0.3)
    rng = np.random.default_rng(3)
    zb = yb + 0.2 * rng.standard_normal(yb.shape)  # instruments: correlated with the regressors
    scales = np.array([0.2, 1.5])
    weights = JointWeights(scales)
    instrumented = [InstrumentedRows(**{f.name: getattr(c, f.name) for f in dataclasses.fields(c)}, zb=zb[c.index])
                    for c in chunks]
    counts = boot.draw_counts(np.random.default_rng(4), [N], [25])
    limit = 1e12

    # IV: the draw's estimating equation solved with the whole fit's Jacobian, β + (Zᵀ Y)^{-1} Z_dᵀ (τ_d − Y_d β)
    z_all, y_all, t_all = draw_rows(chunks, np.ones(N), zb, scales)
    f_iv = [np.linalg.qr(np.column_stack([z_all[j::DOF], y_all[j::DOF], t_all[j::DOF]]), mode="r") for j in range(DOF)]
    beta, r_inv, left, cond = solve("iv", f_iv, np.ones(DOF), P)  # the rows are weighted already
    seg = boot.log_segments(passes(instrumented).replay(0), weights, 1, beta, r_inv, left)
    good, step = boot.solve_draws((counts @ seg.grams.reshape(N, -1)).reshape(1, P, P), (counts @ seg.whitened)[None],
                                  np.array([counts @ seg.residual_sq]), limit, instrumented=True)
    z_d, y_d, t_d = draw_rows(chunks, counts, zb, scales)
    direct = beta + np.linalg.solve(z_all.T @ y_all, z_d.T @ (t_d - y_d @ beta))  # a p × p check
    assert good.all()
    np.testing.assert_allclose(beta + r_inv @ step[0], direct, rtol=1e4 * EPS * cond ** 2)

    # TLS: the scaled total least squares of the draw's rows
    _, y_all, t_all = draw_rows(chunks, np.ones(N), None, scales)
    c_all = np.column_stack([y_all, t_all])
    beta_t, root, _, cond_t = tls.scaled(np.linalg.qr(c_all, mode="r"), len(c_all))
    seg = boot.log_segments(passes(chunks).replay(0), weights, 1, beta_t, root)
    good, step = tls.refit_draws((counts @ seg.grams.reshape(N, -1)).reshape(1, P, P), (counts @ seg.whitened)[None],
                                 np.array([counts @ seg.residual_sq]), limit, beta=beta_t, r_inv=root, rows=len(c_all))
    _, y_d, t_d = draw_rows(chunks, counts, None, scales)
    direct_t = tls.scaled(np.linalg.qr(np.column_stack([y_d, t_d]), mode="r"), len(c_all))[0]
    assert good.all()
    np.testing.assert_allclose(beta_t + root @ step[0], direct_t, rtol=1e4 * EPS * cond_t ** 2)
    assert not np.allclose(direct_t, beta_t, rtol=1e-6)  # the draw moved the estimate


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    return closed_loop_log(tmp_path_factory.mktemp("noisy"), ("--torque-noise", "0.02", "--position-noise", "1e-4"))


@pytest.mark.parametrize("estimator", ["iv", "didim"])
def test_the_default_sigma_runs_for_the_closed_loop_estimators(noisy, tmp_path, estimator: str) -> None:
    log, controller = noisy
    out = tmp_path / "fit.json"
    res = run("fit", log, "--model", MODEL, "--estimator", estimator, "--controller", controller, "--out", out)
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["uncertainty"]["method"] == "bootstrap" and doc["uncertainty"]["failed_draws"] == 0
    assert doc["robust"]["method"] == estimator and doc["robust"]["start"] == "wls"
    assert all(np.isfinite(p["std"]) and p["std"] > 0 for p in doc["parameters"])


def test_the_command_line_fits_tls_with_the_bootstrap_and_refuses_hac(tmp_path) -> None:
    (log,) = simulated_logs(tmp_path, MODEL, (6,), 15)
    res = run("fit", log, "--model", MODEL, "--estimator", "tls")
    assert res.exit_code == 0, res.output
    assert "estimator TLS" in res.stdout and "moving-block bootstrap" in res.stdout
    one_line_error(run("fit", log, "--model", MODEL, "--estimator", "tls", "--uncertainty", "hac"),
                   "--estimator tls", "not hac")


class _DivergingPasses:
    """Passes whose closed loop 'diverges' (raises) for parameters farther than ``radius`` from 0:
    stands in for the simulation to check the step rule alone; returns one joint's factor."""

    def __init__(self, radius: float) -> None:
        self.radius, self.tried = radius, []

    def per_log(self, works):
        params = works[0].keywords["params"]
        self.tried.append(params.copy())
        if np.linalg.norm(params) > self.radius:
            raise DivergenceError("the closed loop simulated with the current estimate diverged (test)")
        return [[np.eye(3)]]


def loop_with(passes, start: str = "wls") -> _Loop:
    spec = ControllerSpec("c.yaml", "pd_feedforward", {}, "full", "ref.csv", start=start)
    problem = SimpleNamespace(regressor=SimpleNamespace(columns=("a", "b")), base=SimpleNamespace(independent=(0, 1)),
                              settings=None, partials=[SimpleNamespace(info={"start_s": 0.0, "duration_s": 1, "rate_hz": 1, "path": "x"})])
    closed = SimpleNamespace(model=SimpleNamespace(spec=spec))
    return _Loop("iv", problem, passes, closed)


def test_a_diverging_estimate_is_moved_halfway_back_until_its_loop_runs() -> None:
    passes = _DivergingPasses(0.3)
    target = np.array([1.0, 0.0])
    _, beta, step, reason = loop_with(passes).factors(target, np.zeros(2), "x")
    assert step == 0.25 and np.array_equal(beta, 0.25 * target) and reason == "diverged"  # 1 and 0.5 diverge, 0.25 runs
    assert [float(np.linalg.norm(p)) for p in passes.tried] == [1.0, 0.5, 0.25]


class _SlowPasses(_DivergingPasses):
    """Passes whose loop needs a raised rate (a :class:`RateError` with ``max_factor`` 1) farther than
    ``radius`` from 0 and diverges at any rate farther than ``diverges``."""

    def __init__(self, radius: float, diverges: float) -> None:
        super().__init__(radius)
        self.diverges, self.factors = diverges, []

    def per_log(self, works):
        factor, params = works[0].keywords["max_factor"], works[0].keywords["params"]
        self.factors.append(factor)
        self.tried.append(params.copy())
        if np.linalg.norm(params) > self.diverges:
            raise DivergenceError("the closed loop simulated with the current estimate diverged (test)")
        if factor == 1 and np.linalg.norm(params) > self.radius:
            raise RateError("the closed loop with the current estimate needs a faster integration (test)")
        return [[np.eye(3)]]


def test_the_start_is_moved_back_until_its_loop_runs_at_the_asked_rate() -> None:
    passes = _SlowPasses(0.3, 2.0)
    _, beta, step, reason = loop_with(passes).start(np.array([1.0, 0.0]), np.zeros(2), "the WLS estimate")
    assert step == 0.25 and passes.factors == [1.0, 1.0, 1.0]  # 1 and 0.5 would need a faster integration
    assert reason == "rate"
    # not even the anchor runs at the asked rate: the start itself, integrated faster
    passes = _SlowPasses(-1.0, 2.0)
    _, beta, step, reason = loop_with(passes).start(np.array([1.0, 0.0]), np.zeros(2), "the WLS estimate")
    assert step == 1.0 and np.array_equal(beta, [1.0, 0.0]) and reason is None
    assert passes.factors == [1.0] * (MAX_HALVINGS + 2) + [MAX_RATE_FACTOR]


def test_a_loop_that_diverges_on_the_whole_way_back_keeps_the_last_one_or_says_what_to_check() -> None:
    ran = [np.eye(3)]
    passes = _DivergingPasses(1e-6)
    factors, beta, step, _ = loop_with(passes).factors(np.array([1.0, 0.0]), np.zeros(2), "x", ran)
    assert factors is ran and step == 0.0 and np.array_equal(beta, np.zeros(2))  # the last estimate whose loop ran
    assert len(passes.tried) == MAX_HALVINGS + 1
    passes = _DivergingPasses(-1.0)  # every loop diverges, the start's CAD anchor too
    with pytest.raises(DivergenceError, match="towards the model's nominal .CAD. parameters and with them"):
        loop_with(passes).factors(np.array([1.0, 0.0]), np.full(2, 0.1), "the WLS estimate")
    assert len(passes.tried) == MAX_HALVINGS + 2 and np.allclose(passes.tried[-1], 0.1)
    with pytest.raises(DivergenceError, match="nominal .CAD. parameters diverged.*start: wls"):
        loop_with(_DivergingPasses(0.1), "cad").factors(np.array([1.0, 0.0]), None, "the model's nominal (CAD) parameters")


def iv_replica(rng: np.random.Generator, n: int = 400) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One errors-in-variables problem (module-level check below): the IV estimate with noise-free
    instruments and its HAC and bootstrap covariances."""
    truth = np.array([1.0, -0.5, 2.0])
    z = rng.standard_normal((n, 1, 3))
    u = 0.5 * rng.standard_normal((n, 1, 3))  # the regressor's noise, in the torque through -u β
    e = np.zeros(n)
    white = rng.standard_normal(n)
    for t in range(n):
        e[t] = (0.5 * e[t - 1] if t else 0.0) + 0.3 * white[t]  # AR(1) torque noise
    tau = (z @ truth)[:, 0] + e
    yb = z + u
    index = np.arange(n)
    keep = np.ones((n, 1), dtype=bool)
    chunks = [InstrumentedRows(index[s:s + 100], index[s:s + 100] / 100.0, yb[s:s + 100], tau[s:s + 100, None],
                               tau[s:s + 100, None], keep[s:s + 100], False, zb=z[s:s + 100]) for s in range(0, n, 100)]
    f = [np.linalg.qr(np.column_stack([z[:, 0], yb[:, 0], tau]), mode="r")]
    beta, r_inv, left, _ = solve("iv", f, np.ones(1), 3)
    fitted = Fitted(estimate(beta, r_inv), JointWeights(np.ones(1)), n, Equation(left))
    many = Passes([chunks], lambda i, push: None, 1, (n,), (100.0,), ("log",))
    seed = int(rng.integers(2**31))
    return beta - truth, {"hac": hac(UncertaintySettings("hac"), fitted, many).covariance,
                          "bootstrap": boot.bootstrap(UncertaintySettings("bootstrap", draws=200, seed=seed), fitted,
                                                      many).covariance}


def test_iv_hac_and_bootstrap_sigma_cover_the_truth_at_the_normal_rates() -> None:
    """Errors in variables with known truth: ``Y = Z + U``, ``τ = Z β + e`` (AR(1) ``e``, ρ = 0.5):
    least squares is biased towards 0 and IV with the noise-free ``Z`` is not. Over 300 replicas the
    whitened errors ``L⁻¹(β̂ − β)`` of each σ method (900 per method) fall within ±1/±2σ at the normal
    rates, inside the central binomial interval (``coverage_bands.ALPHA``, Bonferroni over the 2
    methods and 2 levels; the bootstrap's own Monte Carlo error from 200 draws widens the spread
    of its z by about 1/(4·200) in variance, far inside the band)."""
    from coverage_bands import ALPHA, NORMAL_RATE, whitened

    rng = np.random.default_rng(11)
    errors, covs = [], {"hac": [], "bootstrap": []}
    for _ in range(300):
        err, cov = iv_replica(rng)
        errors.append(err)
        for k in covs:
            covs[k].append(cov[k])
    for method, matrices in covs.items():
        w = np.abs(np.concatenate([whitened(e, np.zeros(3), c) for e, c in zip(errors, matrices)]))
        for level in (1.0, 2.0):
            lo, hi = scipy.stats.binom.interval(1.0 - ALPHA / 4, len(w), NORMAL_RATE[level])
            assert lo <= np.sum(w <= level) <= hi, (method, level, np.mean(w <= level))
            # the band rejects σ 0.8 and 1.25 times the reported one (premise of the check)
            assert not lo <= np.sum(w / 0.8 <= level) <= hi and not lo <= np.sum(w / 1.25 <= level) <= hi
