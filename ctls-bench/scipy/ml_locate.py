"""The exact-model ML localisation of `ctls-radar locate` rendered with
scipy.optimize.least_squares and an analytic Jacobian: the baseline the
`ctls-bench scipy` runner measures the command line against.

Reads JSON Lines cases in the command line's input format from stdin; for
each, starts from the same azimuth-ray first guess as `ctls-radar
--estimator ml`, minimises the whitened residuals of every azimuth and range
sum over positions and biases, and times the solve in process. Prints one
JSON object: the per-case times (s) and positions.
"""

import json
import sys
import time

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def parse(case):
    rx = np.array(case.get("receiver", [0.0, 0.0]), dtype=float)
    q = np.array(case["transmitters"], dtype=float) - rx
    d = np.linalg.norm(q, axis=1)
    c = case.get("speed_of_light", 299_792_458.0)
    theta, u = [], []
    for t in case["targets"]:
        theta.append(t["azimuth"])
        if t.get("bistatic_range") is not None:
            u.append(t["bistatic_range"])
        else:
            u.append(list(np.array(t["tdoa"]) * c + d))
    noise = case["noise"]
    sigma_u = noise.get("bistatic_range_std")
    if sigma_u is None:
        sigma_u = noise["tdoa_std"] * c
    model = case.get("bias_model", {})
    return rx, q, d, np.array(theta), np.array(u), noise["azimuth_std"], sigma_u, model


def median(v):
    return float(np.median(v)) if len(v) else None


def first_guess(q, d, theta, u):
    """Each target on its bearing at the median range where the bearing
    meets its bistatic ellipses; each range bias the median misfit."""
    p_count, m_count = u.shape
    floor = 0.1 * max(np.max(d), 10.0)
    pos = np.zeros((p_count, 2))
    for p in range(p_count):
        e = np.array([np.cos(theta[p]), np.sin(theta[p])])
        denom = 2.0 * (u[p] - q @ e)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (u[p] ** 2 - d**2) / denom
        ok = (denom > 0) & (t > 0) & np.isfinite(t)
        r = median(t[ok]) if ok.any() else u[p].sum() / (2 * m_count)
        pos[p] = e * max(r, floor)
    h = np.linalg.norm(pos[:, None, :] - q[None, :, :], axis=2) + np.linalg.norm(pos, axis=1)[:, None]
    bias = np.median(u - h, axis=0)
    return pos, bias


def solve(case):
    rx, q, d, theta, u, s_t, s_u, model = parse(case)
    p_count, m_count = u.shape
    az = model.get("azimuth", "per_target")
    rg = model.get("range", "per_transmitter")
    na = {"per_target": p_count, "common": 1, "none": 0}[az]
    nr = m_count if rg == "per_transmitter" else 0
    pos, bias = first_guess(q, d, theta, u)
    x0 = np.concatenate([pos.ravel(), np.zeros(na), bias if nr else np.zeros(0)])
    ia = 2 * p_count
    ir = ia + na
    n_res = p_count * (m_count + 1)
    # The Jacobian's pattern: per target one azimuth row (x, y, its bias)
    # and M range rows (x, y, the transmitter's bias).
    rows, cols = [], []
    for p in range(p_count):
        r0 = p * (m_count + 1)
        rows += [r0, r0]
        cols += [2 * p, 2 * p + 1]
        if na:
            rows.append(r0)
            cols.append(ia + (p if na > 1 else 0))
        for m in range(m_count):
            rows += [r0 + 1 + m, r0 + 1 + m]
            cols += [2 * p, 2 * p + 1]
            if nr:
                rows.append(r0 + 1 + m)
                cols.append(ir + m)
    rows, cols = np.array(rows), np.array(cols)
    n = len(x0)

    def split(x):
        pp = x[: 2 * p_count].reshape(p_count, 2)
        dth = x[ia : ia + na]
        dth = np.broadcast_to(dth if na else np.zeros(1), (p_count,)) if na != p_count else dth
        dl = x[ir : ir + nr] if nr else np.zeros(m_count)
        return pp, dth, dl

    def fun(x):
        pp, dth, dl = split(x)
        res = np.empty((p_count, m_count + 1))
        res[:, 0] = wrap(theta - np.arctan2(pp[:, 1], pp[:, 0]) - dth) / s_t
        diff = pp[:, None, :] - q[None, :, :]
        h = np.linalg.norm(diff, axis=2) + np.linalg.norm(pp, axis=1)[:, None] + dl[None, :]
        res[:, 1:] = (u - h) / s_u
        return res.ravel()

    def jac(x):
        pp, _, _ = split(x)
        r2 = (pp**2).sum(axis=1)
        rn = np.sqrt(r2)
        diff = pp[:, None, :] - q[None, :, :]
        dn = np.linalg.norm(diff, axis=2)
        vals = []
        for p in range(p_count):
            vals += [pp[p, 1] / r2[p] / s_t, -pp[p, 0] / r2[p] / s_t]
            if na:
                vals.append(-1.0 / s_t)
            gx = -(diff[p, :, 0] / dn[p] + pp[p, 0] / rn[p]) / s_u
            gy = -(diff[p, :, 1] / dn[p] + pp[p, 1] / rn[p]) / s_u
            for m in range(m_count):
                vals += [gx[m], gy[m]]
                if nr:
                    vals.append(-1.0 / s_u)
        j = csr_matrix((np.array(vals), (rows, cols)), shape=(n_res, n))
        return j if large else j.toarray()

    # Dense Jacobians and an exact trust-region solve for small cases, a
    # sparse Jacobian and LSMR for large ones (scipy's own advice).
    large = n > 500
    sol = least_squares(
        fun,
        x0,
        jac=jac,
        method="trf",
        x_scale="jac",
        tr_solver="lsmr" if large else "exact",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-10,
    )
    pp, _, _ = split(sol.x)
    return (pp + rx).tolist(), sol.success


def main():
    times, positions, converged = [], [], 0
    for line in sys.stdin:
        if not line.strip():
            continue
        case = json.loads(line)
        start = time.perf_counter()
        pos, ok = solve(case)
        times.append(time.perf_counter() - start)
        positions.append(pos)
        converged += bool(ok)
    json.dump({"times": times, "positions": positions, "converged": converged}, sys.stdout)


if __name__ == "__main__":
    main()
