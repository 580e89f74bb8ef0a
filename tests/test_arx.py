"""ARX least squares, simulation fit, residual tests, order selection and bad-input errors."""

import control
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import signal

from excavator_mj.identification import arx
from excavator_mj.errors import UserError

DT = 0.05


def _stable_poly(rng, n, radius=0.9):
    """Monic polynomial (in q^-1 coefficients a_1..a_n) with roots inside |z| < radius."""
    roots = []
    while len(roots) < n:
        if n - len(roots) >= 2 and rng.random() < 0.5:
            r, ang = radius * rng.random(), np.pi * rng.random()
            roots += [r * np.exp(1j * ang), r * np.exp(-1j * ang)]
        else:
            roots.append(radius * (2 * rng.random() - 1))
    return np.real(np.poly(roots))[1:] if roots else np.zeros(0)


def _arx_data(a, b, nk, N, rng, noise=0.0):
    u = np.sign(rng.standard_normal(N))  # random binary input: persistently exciting of any order
    e = noise * rng.standard_normal(N)
    num = np.concatenate([np.zeros(nk), b])
    den = np.concatenate([[1.0], a])
    y = signal.lfilter(num, den, u) + signal.lfilter([1.0], den, e)  # equation-error noise: ARX is exact
    return u, y


@settings(max_examples=30, deadline=None)
@given(na=st.integers(0, 6), nb=st.integers(1, 6), nk=st.integers(0, 3), seed=st.integers(0, 10**6))
def test_known_discrete_arx_recovered_exactly(na, nb, nk, seed):
    rng = np.random.default_rng(seed)
    a = _stable_poly(rng, na)
    b = rng.standard_normal(nb)
    # identifiable plants only: A and B coprime with a margin (a near pole-zero cancellation makes
    # the regressors nearly dependent, e.g. na = nb = 5, seed 6: condition 1.9e10, error 3e-8)
    poles = np.roots(np.concatenate([[1.0], a])) if na else np.zeros(0)
    zeros = np.roots(b) if nb > 1 else np.zeros(0)
    assume(poles.size == 0 or zeros.size == 0 or np.min(np.abs(poles[:, None] - zeros[None, :])) > 0.05)
    u, y = _arx_data(a, b, nk, 400, rng)
    m = arx.fit_arx(u, y, DT, na, nb, nk)
    assert np.max(np.abs(m.a - a), initial=0.0) < 1e-9
    assert np.max(np.abs(m.b - b)) < 1e-9
    # the regressors' conditioning is the plant's, not the estimator's: 1.3e6 at na 6, nb 4, seed 802 (poles
    # 0.03-0.23, recovered to 3e-11); the recovery above is the claim, this only that the number is sane
    assert 1.0 <= m.cond < 1e9
    assert m.loss < 1e-20


def test_simulation_fit_is_100_on_exact_model_and_matches_compare_definition():
    rng = np.random.default_rng(3)
    a, b = _stable_poly(rng, 4), rng.standard_normal(4)
    u, y = _arx_data(a, b, 1, 500, rng)
    m = arx.fit_arx(u, y, DT, 4, 4, 1)
    fit, yhat = arx.compare(m, u, y)
    assert fit > 100 - 1e-7
    # fit definition: a prediction equal to the mean scores 0 %, a scaled copy scores 100 (1 - |1-c| |y-ybar| / ...)
    assert arx.fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)
    yc = y.mean() + 0.7 * (y - y.mean())
    assert arx.fit_percent(y, yc) == pytest.approx(70.0, abs=1e-9)


def test_simulation_is_not_one_step_prediction():
    """With a slightly wrong model, simulation error accumulates; one-step prediction hides it."""
    rng = np.random.default_rng(4)
    a = np.array([-1.6, 0.64])  # double pole at 0.8
    b = np.array([0.1, 0.05])
    u, y = _arx_data(a, b, 1, 600, rng)
    good = arx.fit_arx(u, y, DT, 2, 2, 1)
    wrong = arx.ArxModel(a=good.a * np.array([1.0, 1.02]), b=good.b, nk=1, dt=DT, cond=1.0, n_samples=600, loss=0.0)
    sim_fit, _ = arx.compare(wrong, u, y)
    e1 = arx.predict_residuals(wrong, u, y)
    pred_fit = arx.fit_percent(y[2:], y[2:] - e1)
    assert pred_fit > 97
    assert sim_fit < pred_fit - 5


def test_residual_tests_accept_true_order_and_reject_too_low_order():
    rng = np.random.default_rng(5)
    a = np.array([-1.5, 0.7])
    b = np.array([1.0, 0.5])
    u, y = _arx_data(a, b, 1, 2000, rng, noise=0.1)
    right = arx.residual_test(arx.fit_arx(u, y, DT, 2, 2, 1), u, y)
    assert right.white and right.independent
    assert right.auto_outside <= 3  # 25 lags at 99 %
    low = arx.residual_test(arx.fit_arx(u, y, DT, 1, 1, 1), u, y)
    assert not low.white
    assert not low.independent
    assert low.auto_outside > right.auto_outside


def test_order_selection_finds_true_order():
    rng = np.random.default_rng(6)
    a = _stable_poly(rng, 3, radius=0.85)
    b = np.array([0.5, -0.3, 0.2])
    est = _arx_data(a, b, 1, 1500, rng, noise=0.05)
    val = _arx_data(a, b, 1, 1500, rng, noise=0.05)
    best_mdl, scores = arx.select_order(est, val, DT, orders=range(1, 9), criterion="mdl")
    assert best_mdl == 3
    best_aic, _ = arx.select_order(est, val, DT, orders=range(1, 9), criterion="aic")
    assert 3 <= best_aic <= 5
    best_fit, _ = arx.select_order(est, val, DT, orders=range(1, 9), criterion="fit")
    assert best_fit >= 3
    loss = {s.order: s.loss for s in scores}
    assert loss[3] < 0.5 * loss[1]  # under-modelled: large loss
    assert loss[8] == pytest.approx(loss[3], rel=0.05)  # beyond the true order only noise is fitted
    assert loss[3] == pytest.approx(0.05**2, rel=0.1)  # the equation-error variance
    with pytest.raises(UserError, match="criterion"):
        arx.select_order(est, val, DT, criterion="bic")


def test_tf_matches_difference_equation():
    rng = np.random.default_rng(7)
    a, b = _stable_poly(rng, 3), rng.standard_normal(2)
    m = arx.ArxModel(a=a, b=b, nk=2, dt=DT, cond=1.0, n_samples=10, loss=0.0)
    G = m.tf()
    w = np.array([0.3, 2.0, 20.0])
    np.testing.assert_allclose(G(np.exp(1j * w * DT)), m.freqresp(w), rtol=1e-12)
    u = rng.standard_normal(50)
    t = np.arange(50) * DT
    y_ctl = control.forced_response(G, T=t, U=u).outputs
    np.testing.assert_allclose(arx.simulate(m, u), y_ctl, atol=1e-12)


# ------------------------------------------------------------------ bad input


def _good_record(N=300):
    rng = np.random.default_rng(8)
    return _arx_data(np.array([-0.5]), np.array([1.0]), 1, N, rng)


def test_too_short_record():
    u, y = _good_record(8)
    with pytest.raises(UserError, match="only 8 samples"):
        arx.fit_arx(u, y, DT, 1, 1, 1)
    u, y = _good_record(30)
    with pytest.raises(UserError, match="at least"):
        arx.fit_arx(u, y, DT, 10, 10, 1)


def test_constant_input_is_no_excitation():
    u, y = _good_record()
    with pytest.raises(UserError, match="constant"):
        arx.fit_arx(np.full_like(u, 0.3), y, DT, 2, 2, 1)


def test_nan_in_data():
    u, y = _good_record()
    y = y.copy()
    y[17] = np.nan
    with pytest.raises(UserError, match="index 17"):
        arx.fit_arx(u, y, DT, 2, 2, 1)
    u2 = u.copy()
    u2[3] = np.inf
    with pytest.raises(UserError, match="NaN/inf"):
        arx.compare(arx.fit_arx(*_good_record(), DT, 1, 1, 1), u2, y)


def test_order_larger_than_excitation_supports():
    """A single sinusoid excites order 2 only: a 6-tap FIR cannot be determined from it."""
    t = np.arange(400) * DT
    u = np.sin(1.3 * t)
    y = signal.lfilter([0, 1.0, 0.5], [1.0], u)
    with pytest.raises(UserError, match="larger than the data supports"):
        arx.fit_arx(u, y, DT, 0, 6, 1)
    assert arx.fit_arx(u, y, DT, 0, 2, 1).b == pytest.approx([1.0, 0.5], abs=1e-9)


def test_mismatched_lengths_and_bad_order():
    u, y = _good_record()
    with pytest.raises(UserError, match="samples but y has"):
        arx.fit_arx(u, y[:-1], DT, 1, 1, 1)
    with pytest.raises(UserError, match="arx.nb"):
        arx.fit_arx(u, y, DT, 1, 0, 1)
    with pytest.raises(UserError, match="dt"):
        arx.fit_arx(u, y, -1.0, 1, 1, 1)
