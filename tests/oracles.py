"""Oracles shared by the tests: an exact Kalman filter and data from the linear-Gaussian model."""

import numpy as np

import paperkit as pk


def kalman(model, y, u, horizons=(), x0=None):
    """Exact Kalman filter on a linear model (A, B in model.info); NaN rows skip the update."""
    A, B, H, Q, Rm = model.info["A"], model.info["B"], model.H, model.Q, model.R
    R, K, _ = y.shape
    n = model.n
    x = model.x0(y[:, 0]) if x0 is None else np.array(x0, dtype=float)
    P = np.broadcast_to(model.P0, (R, n, n)).copy()
    xs, Ps = np.full((R, K, n), np.nan), np.full((R, K, n, n), np.nan)
    pred = {h: np.full((R, K, n), np.nan) for h in horizons}

    def record(k):
        xs[:, k], Ps[:, k] = x, P
        z = x
        for j in range(1, max(horizons, default=0) + 1):
            if k + j >= K:
                break
            z = z @ A.T + u[k + j - 1] @ B.T
            if j in pred:
                pred[j][:, k] = z

    record(0)
    for k in range(1, K):
        x = x @ A.T + u[k - 1] @ B.T
        P = A @ P @ A.T + Q
        S = H @ P @ H.T + Rm
        G = P @ H.T @ np.linalg.inv(S)
        have = np.isfinite(y[:, k]).all(-1)
        nu = np.where(have[:, None], y[:, k], 0.0) - x @ H.T
        x = np.where(have[:, None], x + np.einsum("rij,rj->ri", G, nu), x)
        P = np.where(have[:, None, None], P - G @ S @ np.swapaxes(G, -1, -2), P)
        record(k)
    return xs, Ps, pred


def linear_data(R=3, K=60, seed=7, missing=True):
    """(model, y (R, K, 2), u (K, 2)) from the linear-Gaussian model (random inputs, then
    ``StateSpaceModel.simulate``), with one missing frame unless ``missing=False``."""
    m = pk.linear_gaussian_model()
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((K, 2))
    _, y = m.simulate(u, runs=R, rng=rng)
    if missing:
        y[1, 10] = np.nan                   # a missing frame: predict only
    return m, y, u
