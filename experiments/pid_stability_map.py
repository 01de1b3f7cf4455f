"""The PID Routh–Hurwitz region mapped by rollouts: one closed loop per gain pair, a whole
(K_P, K_I) grid in one whole-horizon kernel call (``robjax.fused_rollout``, ``batched_gains``).

Seeds: lee-meen408 lecture 10 ("PID control": the joint M θ̈ + b θ̇ = τ, here M = 0.5,
b = 0.1 and k_D = 2 as in its example) and taghirad ch. 6 ("Apply Routh-Hurwitz criterion":
k_p, k_d, k_i > 0 and k_i < (b + k_d) k_p / I).  The closed loop's characteristic cubic
M s³ + (b + K_D) s² + K_P s + K_I is stable iff 0 < K_I < (b + K_D) K_P / M
(``robjax.design.pid_stable``).  The rollouts run the same loop in discrete time (semi-
implicit Euler, h = 1 ms, the PID core of ``robjax.control``), whose exact stability test is
the spectral radius ρ of its 3 x 3 transition matrix A (state ε = θ - θ_r, ω, I):

    ω' = ω + h (-K_P ε + I - (K_D + b) ω) / M,   ε' = ε + h ω',   I' = I - h K_I ε.

What it shows, per grid point (unit step from rest, horizon T): the final error |x_T|
against ρ^N (the discrete prediction) and against the Routh test (the continuous one); the
kernel's final state against A^N x_0 computed in NumPy (the rollout is that recursion);
and the kernel's time against ``vmap(simulate)`` over the same gains.

Outputs (atomic): pid_stability_map.png, summary.md, summary.json.
Usage: python experiments/pid_stability_map.py [--out DIR] [--quick]   (--quick: a 16 x 16 grid).
"""
from __future__ import annotations

import argparse
import os
import time

from _common import save_fig, write_summary  # puts the repo root on sys.path

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from robjax import bench, design, dynamics, fused_rollout, plants  # noqa: E402
from robjax.control import PID, PIDGains  # noqa: E402
from robjax.simulate import simulate  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "pid_stability_map")
M, B_VISC, KD = 0.5, 0.1, 2.0  # lecture 10's joint and k_D
KP_EX = 2.205  # its example's k_P (critical damping of the PD loop)
DT = 1e-3


def joint():
    """Lecture 10's gravity-free joint as a 1-link chain: a uniform rod of length 1 m and
    mass 3 M (inertia m l^2 / 3 = M about the joint), viscous friction b."""
    return plants.planar(1, lengths=[1.0], masses=[3.0 * M], viscous=[B_VISC], gravity=0.0)


def transition_matrix(kp, ki, kd=KD, h=DT):
    """A (..., 3, 3) of the discrete loop on (ε, ω, I) (module docstring)."""
    kp, ki = np.broadcast_arrays(np.asarray(kp, float), np.asarray(ki, float))
    a = h / M
    w_eps, w_w, w_i = -a * kp, np.full(kp.shape, 1.0 - a * (kd + B_VISC)), np.full(kp.shape, a)
    A = np.zeros(kp.shape + (3, 3))
    A[..., 1, :] = np.stack([w_eps, w_w, w_i], -1)
    A[..., 0, :] = np.stack([1.0 + h * w_eps, h * w_w, h * w_i], -1)
    A[..., 2, 0] = -h * ki
    A[..., 2, 2] = 1.0
    return A


def grid(n_kp, n_ki):
    """(K_P, K_I) over a rectangle that holds the Routh boundary K_I = (b + K_D) K_P / M with
    room on both sides."""
    kp = np.linspace(0.1, 10.0, n_kp)
    ki = np.linspace(0.25, 1.5 * float(design.pid_ki_max(M, B_VISC, kp[-1], KD)), n_ki)
    KP, KI = np.meshgrid(kp, ki, indexing="xy")  # rows: K_I, columns: K_P
    return kp, ki, KP.ravel(), KI.ravel()


def kernel_rollout(plant, steps):
    """jit: (gains, q0) -> KernelRollout of every gain set in one call (the Pallas kernel on a GPU)."""
    return jax.jit(lambda gains, q0: fused_rollout.setpoint_rollout(plant, PID(), gains, np.array([1.0]), q0, dt=DT,
                                                                    steps=steps, batched_gains=True))


def simulate_rollout(plant, steps):
    """jit: (gains, q0) -> (q_T, qd_T), the same rollouts as ``vmap(simulate)`` over the gains
    (the reference path)."""
    ref = (jnp.ones(1), jnp.zeros(1), jnp.zeros(1))

    def one(g, q):
        tr = simulate(plant, PID(), g, lambda t: ref, (q, jnp.zeros(1)), dt=DT, steps=steps + 1, integrator="euler",
                      state_bound=None)
        return tr.q[-1], tr.qd[-1]

    return jax.jit(jax.vmap(one, in_axes=(PIDGains(0, 0, 0, None), 0)))


def discrete_edge(kp, lo=0.0, hi=None, iters=80):
    """The largest K_I with ρ(A) < 1 at each K_P (bisection on the discrete loop)."""
    kp = np.asarray(kp, float)
    lo, hi = np.full(kp.shape, lo), np.full(kp.shape, hi) if hi is not None else 4.0 * np.asarray(
        design.pid_ki_max(M, B_VISC, kp, KD))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        stable = np.max(np.abs(np.linalg.eigvals(transition_matrix(kp, mid))), -1) < 1.0
        lo, hi = np.where(stable, mid, lo), np.where(stable, hi, mid)
    return 0.5 * (lo + hi)


def _zero_crossing(x, y):
    """The first x where y (along x) changes sign from < 0 to >= 0, linearly interpolated; nan if none."""
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    if not i.size:
        return np.nan
    i = i[0]
    return float(x[i] - y[i] * (x[i + 1] - x[i]) / (y[i + 1] - y[i]))


def run(out, n_kp, n_ki, T):
    plant = joint()
    M_chain = float(dynamics.mass_matrix(plant, jnp.zeros(1))[0, 0])
    kp_axis, ki_axis, kp, ki = grid(n_kp, n_ki)
    nb, third = kp.size, int(round(T / DT / 3))
    steps = 3 * third
    gains = PIDGains(jnp.asarray(kp), jnp.asarray(ki), jnp.full(nb, KD), 0.0)
    q0 = jnp.zeros((nb, 1))

    kernel = kernel_rollout(plant, steps)
    t0 = time.perf_counter()
    qT, qdT, ise3 = (np.asarray(x) for x in kernel(gains, q0)[:3])
    first_s = time.perf_counter() - t0
    ise1, ise2 = (np.asarray(kernel_rollout(plant, k * third)(gains, q0).ise) for k in (1, 2))
    # squared error over the windows [N/3, 2N/3) and [2N/3, N): for the slowest mode their
    # ratio is ρ^(2N/3), so ln(W2 / W1) / (2 h N / 3) estimates its decay rate ln(ρ) / h
    w1, w2 = ise2 - ise1, ise3 - ise2
    # a window below 1e-9 of the total is a difference of nearly equal sums (resolved to ~1e-16
    # of the total): the error has decayed past what the windows resolve, a stable point
    decayed = np.isfinite(ise3) & (w2 <= 1e-9 * ise3)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_ratio = np.where(decayed, -np.inf, np.log(w2 / w1))
    log_ratio = np.where(np.isfinite(ise3), log_ratio, np.inf)
    sigma_sim = log_ratio / (2 * DT * third)

    A = transition_matrix(kp, ki)
    eig = np.linalg.eigvals(A)
    rho = np.max(np.abs(eig), -1)
    # windows must hold >= 2 periods of the slowest mode's oscillation for their energies to compare
    dominant = np.take_along_axis(eig, np.argmax(np.abs(eig), -1)[:, None], -1)[:, 0]
    turns = third * np.abs(np.angle(dominant)) / (2 * np.pi)  # its periods per window (0: a real mode)
    slow = (turns > 0) & (turns < 2.0)
    sigma_discrete = np.log(rho) / DT
    x = np.tile(np.array([-1.0, 0.0, 0.0]), (nb, 1))
    for _ in range(steps):  # A^N x_0 for every grid point, NumPy (float64)
        x = np.einsum("bij,bj->bi", A, x)
    pred = np.hypot(x[:, 0], x[:, 1])
    amp = np.hypot(qT[:, 0] - 1.0, qdT[:, 0])  # |(ε_T, ω_T)|, from ε_0 = -1
    # q_T - 1 resolves ε_T to ~1e-16 absolute: compared where the prediction is above 1e-6
    ok = np.isfinite(amp) & np.isfinite(pred) & (pred > 1e-6) & (pred < 1e200)
    recursion_rel = float(np.max(np.abs(amp - pred)[ok] / pred[ok]))

    routh = np.asarray(design.pid_stable(M, B_VISC, design.PIDGains(jnp.asarray(kp), jnp.asarray(ki), KD)))
    discrete = rho < 1.0
    sim_stable = log_ratio < 0.0
    marginal = np.abs(2 * third * np.log(rho)) < 0.05  # window ratio within 5 % of 1: left out
    counted = ~marginal & ~slow
    agree_discrete = int(np.sum(counted & (sim_stable == discrete)))
    agree_routh = int(np.sum(counted & (sim_stable == routh)))
    rate = counted & ~decayed & np.isfinite(sigma_sim)
    rate_err = np.abs(sigma_sim - sigma_discrete)[rate]

    # the stability edge along K_I per K_P column: rollouts (sign change of ln(W2 / W1),
    # interpolated), the discrete loop (bisection on ρ = 1), the Routh formula
    lr = np.clip(log_ratio, -50.0, 50.0).reshape(n_ki, n_kp)
    edge_sim = np.array([_zero_crossing(ki_axis, lr[:, j]) for j in range(n_kp)])
    edge_disc = discrete_edge(kp_axis)
    edge_routh = np.asarray(design.pid_ki_max(M, B_VISC, kp_axis, KD))
    at_edge = np.linalg.eigvals(transition_matrix(kp_axis, edge_disc))
    edge_angle = np.abs(np.angle(np.take_along_axis(at_edge, np.argmax(np.abs(at_edge), -1)[:, None], -1)[:, 0]))
    inside = np.isfinite(edge_sim) & (third * edge_angle / (2 * np.pi) >= 2.0)
    sim_vs_disc = np.abs(edge_sim - edge_disc)[inside] / edge_disc[inside] if inside.any() else np.array([np.nan])
    disc_vs_routh = np.abs(edge_disc - edge_routh) / edge_routh

    repeats = 3 if nb * steps <= 1e7 else 1
    sim = simulate_rollout(plant, steps)
    t0 = time.perf_counter()
    sq = np.asarray(sim(gains, q0)[0])[:, 0]  # the first call, compiled once
    timing = dict(simulate_first_call_s=time.perf_counter() - t0,
                  kernel_s=bench._best_call(kernel, gains, q0, repeats=repeats),
                  simulate_s=bench._best_call(sim, gains, q0, repeats=repeats))
    both = np.isfinite(qT[:, 0]) & np.isfinite(sq) & (np.abs(sq) < 1e6)
    timing["kernel_vs_simulate_max_rel_q"] = float(np.max((np.abs(sq - qT[:, 0]) / np.maximum(np.abs(sq), 1.0))[both]))
    timing["speedup"] = timing["simulate_s"] / timing["kernel_s"]

    ex = int(np.argmin(np.abs(kp_axis - KP_EX)))
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    img = np.ma.masked_invalid(np.where(decayed, np.nan, np.clip(sigma_sim, -2.0, 2.0))).reshape(n_ki, n_kp)
    h = ax.pcolormesh(kp_axis, ki_axis, img, cmap="coolwarm", shading="nearest", vmin=-2, vmax=2)
    fig.colorbar(h, ax=ax, label=r"growth rate by rollouts, $\ln(W_2/W_1)/(2hN/3)$ [1/s]"
                 "\n(white: decayed past the windows' resolution)")
    ax.plot(kp_axis, edge_routh, "k--", lw=1.2, label=r"Routh: $K_I = (b + K_D) K_P / M$")
    ax.plot(kp_axis, edge_disc, color="C2", lw=1.0, label=r"discrete loop: $\rho(A) = 1$")
    ax.plot(kp_axis[inside], edge_sim[inside], "k.", ms=3, label="rollouts: sign change")
    ax.set_xlabel(r"$K_P$")
    ax.set_ylabel(r"$K_I$")
    ax.set_ylim(ki_axis[0], ki_axis[-1])
    ax.set_title(rf"PID joint (M = {M}, b = {B_VISC}, $K_D$ = {KD:g}): {nb} rollouts, T = {steps * DT:g} s",
                 fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    save_fig(fig, os.path.join(out, "pid_stability_map.png"))

    return dict(grid=[n_ki, n_kp], points=nb, horizon_s=steps * DT, steps=steps,
                kernel="pallas" if jax.default_backend() == "gpu" else "loop", backend=jax.default_backend(),
                first_call_s=first_s, mass_matrix=M_chain, counted=int(counted.sum()), marginal=int(marginal.sum()),
                slow=int((slow & ~marginal).sum()),
                decayed=int(decayed.sum()), agree_discrete=agree_discrete, agree_routh=agree_routh,
                routh_vs_discrete=int(np.sum(routh != discrete)), stable_points=int(sim_stable.sum()),
                recursion_max_rel=recursion_rel, rate_points=int(rate.sum()),
                rate_median_abs_err=float(np.median(rate_err)) if rate_err.size else None,
                edge_columns=int(inside.sum()), edge_sim_vs_discrete_max_rel=float(np.max(sim_vs_disc)),
                edge_discrete_vs_routh_max_rel=float(np.max(disc_vs_routh)),
                example_kp=float(kp_axis[ex]), example_edge_sim=float(edge_sim[ex]),
                example_edge_discrete=float(edge_disc[ex]), example_edge_routh=float(edge_routh[ex]), timing=timing)


def _table(r) -> str:
    L = ["## PID Routh region by rollouts (lecture 10's joint, K_D = 2)", "", "| quantity | value |", "|---|---|",
         f"| grid (K_I x K_P), horizon | {r['grid'][0]} x {r['grid'][1]} = {r['points']} rollouts, "
         f"{r['steps']} steps of 1 ms ({r['kernel']}) |",
         f"| classified (window ratio ρ^(2N/3) not within 5 % of 1: {r['marginal']} left out; windows "
         f"hold >= 2 periods of the slowest mode: {r['slow']} more left out) | {r['counted']} of {r['points']} "
         f"({r['decayed']} decayed past the windows' resolution) |",
         f"| agree with the discrete loop's ρ(A) < 1 | {r['agree_discrete']} of {r['counted']} |",
         f"| agree with Routh 0 < K_I < (b + K_D) K_P / M | {r['agree_routh']} of {r['counted']} |",
         f"| grid points where Routh and ρ(A) < 1 differ | {r['routh_vs_discrete']} |",
         f"| decay rate by rollouts against ln ρ / h, median abs ({r['rate_points']} points) | "
         f"{r['rate_median_abs_err']:.2e} 1/s |",
         f"| kernel final state against A^N x_0 (NumPy), max rel where |A^N x_0| > 1e-6 | {r['recursion_max_rel']:.1e} |",
         f"| stability edge in K_I by rollouts against ρ = 1, max rel ({r['edge_columns']} K_P columns) | "
         f"{r['edge_sim_vs_discrete_max_rel']:.1e} |",
         f"| edge of the discrete loop against the Routh formula, max rel | {r['edge_discrete_vs_routh_max_rel']:.1e} |",
         f"| at K_P = {r['example_kp']:.3f}: edge by rollouts / ρ = 1 / Routh | {r['example_edge_sim']:.5g} / "
         f"{r['example_edge_discrete']:.5g} / {r['example_edge_routh']:.5g} |"]
    t = r["timing"]
    L += [f"| kernel / vmap(simulate) wall time ({r['backend']}) | {t['kernel_s']:.3g} s / {t['simulate_s']:.3g} s "
          f"({t['speedup']:.1f}x) |",
          f"| kernel against simulate, max abs q_T / max(1, abs q_T) | {t['kernel_vs_simulate_max_rel_q']:.1e} |"]
    return "\n".join(L) + "\n"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=OUT, help="output folder (default experiments/out/pid_stability_map)")
    ap.add_argument("--quick", action="store_true", help="a 16 x 16 grid")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    n_kp, n_ki, T = (16, 16, 30.0) if args.quick else (128, 128, 30.0)
    r = run(args.out, n_kp, n_ki, T)
    return write_summary(args.out, _table(r), dict(quick=args.quick, **r))


if __name__ == "__main__":
    main()
