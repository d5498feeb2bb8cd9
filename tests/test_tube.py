"""Tests of wdrmpc.tube: gain, errors, bounds, tightening, stage 1, plot."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wdrmpc.config import Method, Reformulation
from wdrmpc.errors import TubeError
from wdrmpc.tube import (
    TUBE_METHODS,
    Stage1Result,
    TightenedSets,
    compute_stage1,
    design_gain,
    error_support,
    plot_tube,
    propagate_errors,
    stabilising_gain_range,
    tighten,
    tube_bounds,
    validate_gain,
)

BETA = 0.95
EPS = 0.001
SOC_MIN, SOC_MAX, P_CH, P_DCH = 0.0, 0.3, 0.1, 0.1


def paper_demand(t: int, s: int) -> np.ndarray:
    """A smooth charging-demand profile (MW), one column per station."""
    h = np.arange(t)[:, None]
    return 0.05 + 0.03 * np.sin(2 * np.pi * (h + 3 * np.arange(s)[None, :]) / 24.0)


def paper_w(n: int, t: int, s: int, seed: int, dt: float = 1.0) -> tuple[np.ndarray, tuple]:
    """w = dt (pred - actual), actual uniform within +-20 % of the prediction."""
    d = paper_demand(t, s)
    rng = np.random.default_rng(seed)
    actual = d * (1.0 + rng.uniform(-0.2, 0.2, size=(n, t, s)))
    w = dt * (d - actual)
    return w, (-0.2 * dt * d, 0.2 * dt * d)


# ----------------------------------------------------------------------------- gain


@pytest.mark.parametrize("dt", [0.25, 0.5, 1.0, 2.0])
def test_design_gain_is_schur_and_deadbeat(dt: float) -> None:
    k = design_gain(dt)
    assert abs(1.0 + dt * k) < 1.0
    # closed-form optimum of the scalar invariant-interval LMI: K = -1/dt
    assert k == pytest.approx(-1.0 / dt, abs=1e-5 / dt)


def test_design_gain_scs_and_scale_invariance() -> None:
    k_scs = design_gain(1.0, solver="SCS")
    assert abs(1.0 + k_scs) < 1e-3
    assert design_gain(1.0, w_max=0.01) == pytest.approx(design_gain(1.0, w_max=1.0), abs=1e-6)


def test_design_gain_solves_each_design_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Repeated designs come from the cache: the LMI is solved once per distinct design.

    The cache key is the design scaled by ``w_max`` (``K`` does not depend on the scale),
    so ``(w_max, u_max) = (2, 4)`` reuses ``(1, 2)``, while another ``dt`` or bound does not.
    """
    from wdrmpc.tube import _gain

    calls: list[tuple[float, float | None]] = []
    real = _gain._design_lmi

    def counting(a: np.ndarray, b: np.ndarray, w: np.ndarray,
                 **kw: object) -> tuple[np.ndarray, float]:
        calls.append((float(b[0, 0]), kw["u_max"]))  # type: ignore[arg-type]
        return real(a, b, w, **kw)  # type: ignore[arg-type]

    _gain._design_scalar_cached.cache_clear()
    monkeypatch.setattr(_gain, "_design_lmi", counting)
    k1 = design_gain(1.0, solver="CLARABEL")
    assert design_gain(1.0, solver="CLARABEL") == k1
    assert design_gain(1.0, w_max=0.01, solver="CLARABEL") == k1
    assert calls == [(1.0, None)]
    assert design_gain(1.0, w_max=1.0, u_max=2.0, solver="CLARABEL") == design_gain(
        1.0, w_max=2.0, u_max=4.0, solver="CLARABEL")
    design_gain(0.5, solver="CLARABEL")
    assert calls == [(1.0, None), (1.0, 2.0), (0.5, None)]
    design_gain(0.5)  # the closed form never builds the LMI
    assert calls == [(1.0, None), (1.0, 2.0), (0.5, None)]
    _gain._design_scalar_cached.cache_clear()  # later tests design with the real solver


def test_design_gain_default_needs_no_cvxpy() -> None:
    """The default design is the closed form: a fresh interpreter never imports cvxpy."""
    import subprocess
    import sys

    code = ("import sys; from wdrmpc.tube import design_gain; "
            "k = design_gain(0.5, w_max=0.2, u_max=1.0, e_max=0.5); "
            "print(k, 'cvxpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["-2.0", "False"]


@pytest.mark.parametrize(("dt", "u_ratio", "e_max", "n_lambda"), [
    (1.0, None, None, 49),
    (1.0, 1.002, None, 49),   # the input bound excludes deadbeat on the whole grid
    (0.25, 1.0007, None, 49),
    (1.0, 1.0005, None, 5),
    (2.0, None, 1.2, 49),     # the error bound leaves only small lambda
    (1.0, 1.05, 1.05, 49),
    (0.5, 1.15, None, 1),     # lambda = 0.5 only
    (3.0, 2.0, 1.5, 2),
])
def test_closed_form_gain_equals_cvxpy_lmi(dt: float, u_ratio: float | None,
                                           e_max: float | None, n_lambda: int) -> None:
    """The exact scalar optimum is the LMI's: same smallest trace, same gain (the gain to
    the solver's tolerance: trace(P) is flat in a_cl at the deadbeat gain), and the
    closed-form (P, Y = K P, lambda) satisfies every LMI of the design."""
    from wdrmpc.tube import _gain

    u_max = None if u_ratio is None else u_ratio / dt  # w_max = 1: u_max >= 1/dt needed
    k, p, lam = _gain._design_scalar_exact(dt, u_max=u_max, e_max=e_max, n_lambda=n_lambda)
    k_lmi, trace = _gain._design_lmi(np.array([[1.0]]), np.array([[dt]]),
                                     np.array([[-1.0], [1.0]]), u_max=u_max, e_max=e_max,
                                     n_lambda=n_lambda, solver="CLARABEL")
    assert p == pytest.approx(trace, rel=1e-6)
    assert k == pytest.approx(float(k_lmi[0, 0]), abs=1e-4 / dt)
    acl = p + dt * k * p
    for w in (-1.0, 1.0):
        blk = np.array([[lam * p, 0.0, acl], [0.0, 1.0 - lam, w], [acl, w, p]])
        assert np.linalg.eigvalsh(blk).min() >= -1e-9 * p
    if u_max is not None:
        assert (k * p) ** 2 <= u_max**2 * p * (1 + 1e-9)
    if e_max is not None:
        assert p <= e_max**2 * (1 + 1e-9)
    if u_ratio is not None and u_ratio < 1.004 and n_lambda > 1:
        assert abs(1.0 + dt * k) > 1e-3  # not the deadbeat gain: the input bound moved it


@settings(max_examples=15, deadline=None)
@given(dt=st.floats(0.1, 4.0), u_ratio=st.one_of(st.none(), st.floats(1.001, 3.0)),
       e_max=st.one_of(st.none(), st.floats(1.02, 3.0)),
       n_lambda=st.sampled_from([1, 3, 9]))
def test_closed_form_gain_equals_cvxpy_lmi_property(dt: float, u_ratio: float | None,
                                                    e_max: float | None,
                                                    n_lambda: int) -> None:
    """Both designs agree on feasibility, the smallest trace(P) and the gain."""
    from wdrmpc.tube import _gain

    u_max = None if u_ratio is None else u_ratio / dt
    try:
        _, p, _ = _gain._design_scalar_exact(dt, u_max=u_max, e_max=e_max, n_lambda=n_lambda)
    except TubeError:
        with pytest.raises(TubeError, match="infeasible"):
            _gain._design_lmi(np.array([[1.0]]), np.array([[dt]]), np.array([[-1.0], [1.0]]),
                              u_max=u_max, e_max=e_max, n_lambda=n_lambda, solver="CLARABEL")
        return
    k_lmi, trace = _gain._design_lmi(np.array([[1.0]]), np.array([[dt]]),
                                     np.array([[-1.0], [1.0]]), u_max=u_max, e_max=e_max,
                                     n_lambda=n_lambda, solver="CLARABEL")
    assert p == pytest.approx(trace, rel=1e-6)
    assert design_gain(dt, u_max=u_max, e_max=e_max, n_lambda=n_lambda) == pytest.approx(
        float(k_lmi[0, 0]), abs=1e-4 / dt)


def test_design_gain_infeasible_input_bound() -> None:
    with pytest.raises(TubeError, match="infeasible"):
        design_gain(1.0, w_max=1.0, u_max=0.5)  # needs u_max >= w_max / dt


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_design_gain_bad_dt(bad: float) -> None:
    with pytest.raises(ValueError, match="dt_h"):
        design_gain(bad)


def test_validate_gain_accepts_stabilising() -> None:
    np.testing.assert_array_equal(validate_gain([-0.5, -1.5], 1.0), [-0.5, -1.5])
    assert stabilising_gain_range(0.5) == (-4.0, 0.0)


@pytest.mark.parametrize("k", [0.5, 0.0, -2.0, -3.0])
def test_validate_gain_rejects_unstable(k: float) -> None:
    with pytest.raises(TubeError, match=r"\|1 \+ dt\*K\|") as info:
        validate_gain(k, 1.0)
    assert ">= 1" in str(info.value)
    assert "-2 < K < 0" in str(info.value)


# ----------------------------------------------------------------------------- errors


def test_propagate_errors_equals_loop() -> None:
    rng = np.random.default_rng(1)
    w = rng.normal(size=(7, 5, 3))
    a = np.array([0.5, -0.7, 0.0])
    e = propagate_errors(w, a)
    ref = np.zeros((7, 6, 3))
    for i in range(7):
        for j in range(3):
            for k in range(1, 6):
                ref[i, k, j] = sum(a[j] ** (k - 1 - m) * w[i, m, j] for m in range(k))
    np.testing.assert_allclose(e, ref, atol=1e-12)
    assert np.all(e[:, 0] == 0)


def test_error_support_contains_samples_and_is_tight() -> None:
    t, s = 6, 3
    rng = np.random.default_rng(2)
    w_lo = -rng.uniform(0.1, 1.0, size=(t, s))
    w_hi = rng.uniform(0.0, 1.0, size=(t, s))
    a = np.array([0.6, -0.6, 0.0])
    w = w_lo + (w_hi - w_lo) * rng.uniform(size=(2000, t, s))
    e = propagate_errors(w, a)
    e_lo, e_hi = error_support(w_lo, w_hi, a)
    assert np.all(e >= e_lo - 1e-12)
    assert np.all(e <= e_hi + 1e-12)
    # tightness: the vertex sequence w(m) = hi if a^(k-1-m) >= 0 else lo attains e_hi(k)
    for j in range(s):
        for k in range(1, t + 1):
            coef = a[j] ** (k - 1 - np.arange(k))
            best = np.where(coef >= 0, w_hi[:k, j], w_lo[:k, j])
            assert float(coef @ best) == pytest.approx(e_hi[k, j], abs=1e-12)


def test_errors_bad_input() -> None:
    with pytest.raises(ValueError, match="w must"):
        propagate_errors(np.zeros((3, 4)), [0.5])
    with pytest.raises(ValueError, match="a_cl"):
        propagate_errors(np.zeros((3, 4, 2)), [0.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="w_lo > w_hi"):
        error_support([[1.0]], [[0.0]], [0.5])


# ----------------------------------------------------------------------------- bounds


@pytest.mark.parametrize("method", TUBE_METHODS)
@pytest.mark.parametrize("reformulation", [Reformulation.EXACT, Reformulation.LIPSCHITZ])
def test_zero_disturbance_gives_zero_tube(method: Method, reformulation: Reformulation) -> None:
    w = np.zeros((50, 8, 2))
    sup = (np.zeros((8, 2)), np.zeros((8, 2)))
    lo, hi = tube_bounds(w, BETA, EPS, sup, method, reformulation)
    assert np.all(lo == 0)
    assert np.all(hi == 0)
    res = compute_stage1(
        w,
        sup,
        dt_h=1.0,
        beta=BETA,
        epsilon=EPS,
        method=method,
        reformulation=reformulation,
        soc_min=SOC_MIN,
        soc_max=SOC_MAX,
        p_ch_max=P_CH,
        p_dch_max=P_DCH,
    )
    assert np.all(res.lo == 0)
    assert np.all(res.hi == 0)
    np.testing.assert_array_equal(res.sets.z_hi, SOC_MAX)
    np.testing.assert_array_equal(res.sets.v_lo, -P_DCH)


@pytest.mark.parametrize("reformulation", [Reformulation.EXACT, Reformulation.LIPSCHITZ])
def test_wdr_tube_widens_with_epsilon_and_beta(reformulation: Reformulation) -> None:
    rng = np.random.default_rng(3)
    e = rng.uniform(-1.0, 1.0, size=(400, 5)).cumsum(axis=1)
    k = np.arange(1, 6)
    sup = (-k.astype(float), k.astype(float))
    widths = []
    for eps in [0.0, 0.001, 0.01, 0.05]:
        lo, hi = tube_bounds(e, BETA, eps, sup, Method.WDR_MPC, reformulation)
        widths.append(hi - lo)
    assert np.all(np.diff(widths, axis=0) >= -1e-12)
    assert np.all(widths[-1] > widths[0])
    widths_b = []
    for beta in [0.6, 0.8, 0.9, 0.95, 0.99]:
        lo, hi = tube_bounds(e, beta, 0.001, sup, Method.WDR_MPC, reformulation)
        widths_b.append(hi - lo)
    assert np.all(np.diff(widths_b, axis=0) >= -1e-12)
    assert np.all(widths_b[-1] > widths_b[0])


def test_lipschitz_bounds_exact_and_support_clip() -> None:
    rng = np.random.default_rng(4)
    e = rng.uniform(-1.0, 1.0, size=(300, 4))
    sup = (-np.ones(4), np.ones(4))
    lo_x, hi_x = tube_bounds(e, BETA, 0.01, sup, Method.WDR_MPC, Reformulation.EXACT)
    lo_l, hi_l = tube_bounds(e, BETA, 0.01, sup, Method.WDR_MPC, Reformulation.LIPSCHITZ)
    assert np.all(hi_l >= hi_x - 1e-12)
    assert np.all(lo_l <= lo_x + 1e-12)
    # a huge radius
    lo_h, hi_h = tube_bounds(e, BETA, 10.0, sup, Method.WDR_MPC, Reformulation.LIPSCHITZ)
    np.testing.assert_array_equal(hi_h, 1.0)
    np.testing.assert_array_equal(lo_h, -1.0)


def test_saa_matches_true_quantile_of_uniform() -> None:
    # U(0, 1): the beta-quantile is beta. DKW: P(sup |F_N - F| > t) <= 2 exp(-2 N t^2);
    # for N = 4000 and failure probability 1e-6, t = sqrt(ln(2e6) / 8000) = 0.0426; the
    # density is 1, so each empirical quantile is within t (+ 1/N discreteness).
    n = 4000
    tol = np.sqrt(np.log(2e6) / (2 * n)) + 1.0 / n
    rng = np.random.default_rng(5)
    u = rng.uniform(size=(n, 10))
    for beta in [0.9, 0.95, 0.99]:
        lo, hi = tube_bounds(u, beta, 0.0, method=Method.SAA_MPC)
        np.testing.assert_allclose(hi, beta, atol=tol)
        np.testing.assert_allclose(lo, 1.0 - beta, atol=tol)


def test_constant_columns_with_zero_radius() -> None:
    x = np.full((20, 3), 0.7)
    for method, ref in [(Method.WDR_MPC, Reformulation.EXACT),
                        (Method.WDR_MPC, Reformulation.LIPSCHITZ),
                        (Method.SAA_MPC, Reformulation.EXACT)]:
        lo, hi = tube_bounds(x, BETA, 0.0, None, method, ref)
        np.testing.assert_allclose(lo, 0.7, atol=1e-12)
        np.testing.assert_allclose(hi, 0.7, atol=1e-12)


def test_static_is_wdr_on_w_shifted_by_one_step() -> None:
    w, sup = paper_w(200, 6, 2, seed=6)
    lo_s, hi_s = tube_bounds(w, BETA, EPS, sup, Method.STATIC)
    lo_w, hi_w = tube_bounds(w, BETA, EPS, sup, Method.WDR_MPC)
    assert lo_s.shape == (7, 2)
    np.testing.assert_array_equal(lo_s[0], 0.0)
    np.testing.assert_array_equal(hi_s[1:], hi_w)
    np.testing.assert_array_equal(lo_s[1:], lo_w)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"beta": 1.0}, "beta"),
        ({"beta": 0.0}, "beta"),
        ({"epsilon": -0.1}, "epsilon"),
        ({"method": "magic"}, "method"),
        ({"method": "wdr-mpc"}, "method"),  # the choice travels as the enum, not its value
        ({"reformulation": "approx"}, "reformulation"),
        ({"reformulation": "exact"}, "reformulation"),
        ({"support": (np.zeros(3), np.ones(3))}, "support"),
        ({"errors": np.array([[np.nan, 0.0, 0.0, 0.0]])}, "errors"),
        ({"errors": np.zeros(4)}, "errors"),
        ({"method": Method.SAA_MPC, "beta": 0.4}, "beta"),
    ],
)
def test_tube_bounds_bad_input(kwargs: dict, word: str) -> None:
    args = {"errors": np.zeros((5, 4)), "beta": BETA, "epsilon": EPS} | kwargs
    with pytest.raises(ValueError, match=word):
        tube_bounds(**args)


def test_samples_outside_support_rejected() -> None:
    with pytest.raises(ValueError, match="support"):
        tube_bounds(np.ones((5, 2)), BETA, EPS, (np.zeros(2), 0.5 * np.ones(2)))


# ----------------------------------------------------------------------------- coverage


@pytest.mark.parametrize("gain", [None, -0.5])
@pytest.mark.parametrize("reformulation", [Reformulation.EXACT, Reformulation.LIPSCHITZ])
def test_wdr_tube_coverage_on_fresh_samples(gain: float | None,
                                            reformulation: Reformulation) -> None:
    """Per-step, per-side coverage >= beta on fresh samples of the paper's uniform model.

    For one uniform step (deadbeat gain) the CVaR_0.95 bound is 0.95 r, whose true
    coverage is 0.975; with accumulation (K = -0.5) the margin is larger. With
    M = 20000 fresh samples the empirical coverage has sd <= 0.0011, so the 0.025 margin
    is > 20 sd and the test (seeded) is not flaky.
    """
    t, s = 12, 2
    w, sup = paper_w(500, t, s, seed=7)
    res = compute_stage1(
        w,
        sup,
        dt_h=1.0,
        beta=BETA,
        epsilon=EPS,
        method=Method.WDR_MPC,
        reformulation=reformulation,
        soc_min=SOC_MIN,
        soc_max=SOC_MAX,
        p_ch_max=P_CH,
        p_dch_max=P_DCH,
        gain=gain,
    )
    w_test, _ = paper_w(20000, t, s, seed=8)
    e = propagate_errors(w_test, res.a_cl)
    cover_hi = (e <= res.hi + 1e-15).mean(axis=0)[1:]
    cover_lo = (e >= res.lo - 1e-15).mean(axis=0)[1:]
    joint = ((e <= res.hi + 1e-15) & (e >= res.lo - 1e-15)).mean(axis=0)[1:]
    assert np.all(cover_hi >= BETA)
    assert np.all(cover_lo >= BETA)
    assert np.all(joint >= 2 * BETA - 1)


def test_saa_tube_coverage_is_near_beta() -> None:
    t, s = 12, 1
    w, sup = paper_w(2000, t, s, seed=9)
    res = compute_stage1(
        w, sup, dt_h=1.0, beta=BETA, epsilon=0.0, method=Method.SAA_MPC, soc_min=SOC_MIN,
        soc_max=SOC_MAX, p_ch_max=P_CH, p_dch_max=P_DCH, gain=-0.5,
    )  # fmt: skip
    w_test, _ = paper_w(20000, t, s, seed=10)
    e = propagate_errors(w_test, res.a_cl)
    cover_hi = (e <= res.hi).mean(axis=0)[1:]
    # DKW with N = 2000 (t = 0.04 at failure prob. 1e-6) plus test noise (0.005)
    assert np.all(np.abs(cover_hi - BETA) < 0.045)


# ----------------------------------------------------------------------------- sets


def test_tighten_is_the_pontryagin_difference_by_brute_force() -> None:
    """Each tightened set, checked point by point against every error of its tube.

    ``Z(k)`` must be the largest set with ``z + e`` in ``[C_lo, C_hi]`` for every ``e`` of
    the tube at step ``k``, and ``V(k)`` the largest with ``v + K e`` in
    ``[-P_dch, P_ch]`` for every ``e`` of the tube at step ``k`` (the error the feedback
    acts on when ``v(k)`` is applied): sampled nominal values inside must stay in the
    limits for all sampled errors (a grid of each interval, its ends included), and
    values just outside must leave them for some error. Tubes differ per step (so an
    off-by-one step shows), one is all positive, and the gains include 0 and a positive one.
    """
    rng = np.random.default_rng(21)
    t, s = 5, 4
    lo = -rng.uniform(0.0, 0.04, (t + 1, s))
    hi = rng.uniform(0.0, 0.04, (t + 1, s))
    lo[:, 3], hi[:, 3] = 0.01 + 0.002 * np.arange(t + 1), 0.03 + 0.004 * np.arange(t + 1)
    k = np.array([-1.0, -0.5, 0.0, 0.7])
    c_lo, c_hi = np.array([0.0, 0.05, 0.0, 0.02]), np.array([0.3, 0.25, 0.3, 0.28])
    p_dch, p_ch = np.array([0.1, 0.08, 0.1, 0.12]), np.array([0.1, 0.12, 0.1, 0.09])
    sets = tighten(lo, hi, k, soc_min=c_lo, soc_max=c_hi, p_dch_max=p_dch, p_ch_max=p_ch,
                   station_names=["a", "b", "c", "d"])
    assert isinstance(sets, TightenedSets)
    assert sets.station_names == ("a", "b", "c", "d")
    assert sets.z_lo.shape == (t + 1, s)
    assert sets.v_lo.shape == (t, s)
    delta = 1e-6
    for step in range(t + 1):
        for j in range(s):
            errors = np.linspace(lo[step, j], hi[step, j], 101)

            def holds(x: float, lim_lo: float, lim_hi: float, gain: float = 1.0) -> bool:
                y = x + gain * errors  # noqa: B023 - the errors of this step and station
                return bool(np.all((y >= lim_lo - 1e-12) & (y <= lim_hi + 1e-12)))

            z_in = np.linspace(sets.z_lo[step, j], sets.z_hi[step, j], 21)
            assert all(holds(z, c_lo[j], c_hi[j]) for z in z_in), (step, j)
            assert not holds(sets.z_lo[step, j] - delta, c_lo[j], c_hi[j]), (step, j)
            assert not holds(sets.z_hi[step, j] + delta, c_lo[j], c_hi[j]), (step, j)
            if step == t:
                continue
            v_in = np.linspace(sets.v_lo[step, j], sets.v_hi[step, j], 21)
            assert all(holds(v, -p_dch[j], p_ch[j], k[j]) for v in v_in), (step, j)
            assert not holds(sets.v_lo[step, j] - delta, -p_dch[j], p_ch[j], k[j]), (step, j)
            assert not holds(sets.v_hi[step, j] + delta, -p_dch[j], p_ch[j], k[j]), (step, j)


def test_too_wide_tube_names_station_and_step() -> None:
    w, sup = paper_w(200, 8, 2, seed=11)
    with pytest.raises(TubeError, match="bus 6") as info:
        compute_stage1(
            w, sup, dt_h=1.0, beta=BETA, epsilon=EPS, method=Method.WDR_MPC, soc_min=[0.0, 0.0],
            soc_max=[0.3, 0.005], p_ch_max=P_CH, p_dch_max=P_DCH, gain=-0.2,
            station_names=["bus 2", "bus 6"],
        )  # fmt: skip
    msg = str(info.value)
    assert "step" in msg
    assert "width" in msg
    assert "lower beta" in msg
    assert "epsilon" in msg


def test_too_wide_power_tube() -> None:
    lo = np.array([[0.0], [-0.3], [-0.3]])  # V(k) uses the tube at k = 0..T-1
    hi = np.array([[0.0], [0.3], [0.3]])
    tighten(lo, hi, -0.1, 0.0, 1.0, 0.1, 0.1)  # |K| width 0.06 <= 0.2: fine
    with pytest.raises(TubeError, match="power tube of station 0 at step 1"):
        tighten(lo, hi, -1.0, 0.0, 1.0, 0.1, 0.1)


# ----------------------------------------------------------------------------- stage 1


def test_stage1_result_and_parallel_equals_serial() -> None:
    w, sup = paper_w(300, 24, 3, seed=12)
    kw = {
        "dt_h": 1.0, "beta": BETA, "epsilon": EPS, "method": Method.WDR_MPC, "soc_min": SOC_MIN,
        "soc_max": SOC_MAX, "p_ch_max": P_CH, "p_dch_max": P_DCH,
    }  # fmt: skip
    serial = compute_stage1(w, sup, **kw)
    parallel = compute_stage1(w, sup, n_jobs=2, **kw)
    assert isinstance(serial, Stage1Result)
    assert serial.lo.shape == (25, 3)
    assert serial.sets.v_lo.shape == (24, 3)
    assert serial.time_s_per_station.shape == (3,)
    assert serial.time_s >= serial.time_s_per_station.sum() * 0.5
    np.testing.assert_array_equal(serial.lo, parallel.lo)
    np.testing.assert_array_equal(serial.hi, parallel.hi)
    np.testing.assert_allclose(serial.gain, -1.0, atol=1e-5)
    assert np.all(np.abs(serial.a_cl) < 1)
    assert np.all(serial.lo <= 0)
    assert np.all(serial.hi >= 0)


def test_stage1_bad_input() -> None:
    w, sup = paper_w(20, 4, 1, seed=13)
    kw = {"dt_h": 1.0, "beta": BETA, "epsilon": EPS, "soc_min": 0.0, "soc_max": 0.3,
          "p_ch_max": 0.1, "p_dch_max": 0.1}  # fmt: skip
    with pytest.raises(ValueError, match="method"):
        compute_stage1(w, sup, method="bogus", **kw)
    with pytest.raises(ValueError, match="w_train"):
        compute_stage1(w[0], sup, method=Method.WDR_MPC, **kw)
    with pytest.raises(TubeError, match="does not stabilise"):
        compute_stage1(w, sup, method=Method.WDR_MPC, gain=1.0, **kw)


# ----------------------------------------------------------------------------- plot


def test_plot_tube_returns_figure() -> None:
    from matplotlib.figure import Figure

    w, sup = paper_w(100, 12, 2, seed=14)
    res = compute_stage1(
        w, sup, dt_h=1.0, beta=BETA, epsilon=EPS, method=Method.WDR_MPC, soc_min=SOC_MIN,
        soc_max=SOC_MAX, p_ch_max=P_CH, p_dch_max=P_DCH, gain=-0.5,
    )  # fmt: skip
    z = np.full(13, 0.15)
    x = z + propagate_errors(w[:5], res.a_cl)[:, :, 1]
    fig = plot_tube(res, SOC_MIN, SOC_MAX, nominal=z, realised=x, station=1)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 1
    assert len(fig.axes[0].lines) >= 3
    with pytest.raises(ValueError, match="station"):
        plot_tube(res, SOC_MIN, SOC_MAX, station=5)


def test_partly_given_gains_design_only_the_missing_station() -> None:
    # station 0 has a configured gain, station 1 (NaN) gets the LMI design with its own
    # disturbance bound: the same as designing it alone
    rng = np.random.default_rng(5)
    w = rng.uniform(-0.05, 0.05, size=(60, 6, 2))
    sup = (np.full((6, 2), -0.05), np.full((6, 2), 0.05))
    kw = dict(dt_h=1.0, beta=BETA, epsilon=EPS, method=Method.WDR_MPC, soc_min=SOC_MIN,
              soc_max=SOC_MAX, p_ch_max=P_CH, p_dch_max=P_DCH)
    mixed = compute_stage1(w, sup, gain=[-0.5, np.nan], **kw)
    designed = compute_stage1(w, sup, gain=None, **kw)
    assert mixed.gain[0] == -0.5
    assert mixed.gain[1] == designed.gain[1]
    with pytest.raises(TubeError, match=r"gain\[0\]"):
        compute_stage1(w, sup, gain=[-3.0, np.nan], **kw)


def test_gain_message_shows_a_plain_number() -> None:
    with pytest.raises(TubeError) as info:
        validate_gain(np.array([5.0]), 1.0)
    assert "gain[0] = 5.0 does not stabilise" in str(info.value)
