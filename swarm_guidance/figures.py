"""Figures of a run, drawn as the thesis draws them. Writes PNG files; opens no window."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from swarm_guidance.evaluation import PairStats, Tolerances, energy_rate, pair_stats
from swarm_guidance.params import TERMS, ControllerParams
from swarm_guidance.simulate import Trajectory


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _flying(traj: Trajectory) -> np.ndarray:
    """Positions (K, n, 3) with NaN where an agent is not in the air (joins and leaves)."""
    if traj.present is None:
        return traj.R
    return np.where(traj.present[:, :, None], traj.R, np.nan)


def _obstacles_2d(ax: plt.Axes, traj: Trajectory, ix: int, iy: int) -> None:
    """Obstacle tracks (dashed), their last position and, for bodies, their radius."""
    if traj.obstacles_R is None or traj.obstacles_R.shape[1] == 0:
        return
    obs = traj.obstacles_R
    m = obs.shape[1]
    rad = traj.obstacle_radius_m if traj.obstacle_radius_m is not None else np.zeros(m)
    for o in range(m):
        ax.plot(obs[:, o, ix], obs[:, o, iy], ls="--", lw=0.8, color="0.4")
        if rad[o] > 0:
            ax.add_patch(plt.Circle((obs[-1, o, ix], obs[-1, o, iy]), rad[o], color="0.5",
                                    alpha=0.5))  # fmt: skip
    ax.scatter(obs[-1, :, ix], obs[-1, :, iy], s=30, marker="X", color="0.2", label="obstacles")


def _paths_2d(ax: plt.Axes, traj: Trajectory, ix: int, iy: int, labels: tuple[str, str]) -> None:
    inf = traj.informed
    R = _flying(traj)
    for k in range(traj.R.shape[1]):
        ax.plot(R[:, k, ix], R[:, k, iy], lw=0.8,
                color="tab:red" if inf[k] else "tab:blue", alpha=0.8)  # fmt: skip
    ax.scatter(R[0, :, ix], R[0, :, iy], s=12, color="k", marker="o", label="start")
    _obstacles_2d(ax, traj, ix, iy)
    wp = traj.waypoints_m
    ax.scatter(wp[:, ix], wp[:, iy], s=80, marker="*", color="gold", edgecolor="k", zorder=5,
               label="waypoints")  # fmt: skip
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.grid(alpha=0.3)


def trajectories(traj: Trajectory, params: ControllerParams, out: Path) -> list[Path]:
    paths = []
    if params.model == "3d":
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        R = _flying(traj)
        for k in range(traj.R.shape[1]):
            ax.plot(*R[:, k, :].T, lw=0.7,
                    color="tab:red" if traj.informed[k] else "tab:blue")  # fmt: skip
        if traj.obstacles_R is not None:
            for o in range(traj.obstacles_R.shape[1]):
                ax.plot(*traj.obstacles_R[:, o, :].T, ls="--", lw=0.8, color="0.4")
        wp = traj.waypoints_m
        ax.scatter(*wp.T, s=80, marker="*", color="gold", edgecolor="k")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
        ax.set_zlabel("z up [m]")
        ax.set_title("Trajectories (red: informed)")
        paths.append(_save(fig, out / "trajectories_3d.png"))
        for name, ix, iy, lab in (
            ("xy", 0, 1, ("x [m]", "y [m]")),
            ("xz", 0, 2, ("x [m]", "z [m]")),
        ):
            fig, ax = plt.subplots(figsize=(7, 5))
            _paths_2d(ax, traj, ix, iy, lab)
            ax.set_title(f"Trajectories, {name.upper()} view (red: informed)")
            paths.append(_save(fig, out / f"trajectories_{name}.png"))
    else:
        fig, ax = plt.subplots(figsize=(7, 6))
        _paths_2d(ax, traj, 0, 1, ("x east [m]", "y north [m]"))
        ax.set_aspect("equal")
        ax.set_title("Trajectories (red: informed)")
        ax.legend(loc="upper left")
        paths.append(_save(fig, out / "trajectories.png"))
    return paths


def final_positions(traj: Trajectory, params: ControllerParams, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 6))
    here = traj.present_at(traj.t.shape[0] - 1)
    R, T, inf = traj.R[-1][here], traj.T[-1][here], traj.informed[here]
    ax.quiver(R[:, 0], R[:, 1], T[:, 0], T[:, 1], color=np.where(inf, "tab:red", "tab:blue"),
              scale=25, width=0.004)  # fmt: skip
    ax.scatter(R[~inf, 0], R[~inf, 1], color="tab:blue", label="follower")
    ax.scatter(R[inf, 0], R[inf, 1], color="tab:red", marker="s", label="informed")
    for k in range(R.shape[0]):
        ax.annotate(str(here[k] + 1), R[k, :2], textcoords="offset points", xytext=(4, 4),
                    fontsize=7)  # fmt: skip
    if traj.obstacles_R is not None and traj.obstacles_R.shape[1]:
        obs = traj.obstacles_R[-1]
        ax.scatter(obs[:, 0], obs[:, 1], s=30, marker="X", color="0.2", label="obstacles")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"Final positions, t = {traj.t[-1]:.1f} s")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return _save(fig, out / "final_positions.png")


def relative_states(
    traj: Trajectory, params: ControllerParams, stats: PairStats, out: Path, tol: Tolerances
) -> Path:
    rows = [
        ("distance r_ij [m]", stats.distance, [params.agent.separation - tol.separation,
                                                params.agent.separation + tol.separation]),
        ("|u_i - u_j| [m/s]", stats.speed, [tol.speed]),
        ("|T_j·N_i|", stats.heading, [tol.heading]),
    ]  # fmt: skip
    if params.model == "3d":
        rows.append(("|T_j·B_i|", stats.pitch, [tol.pitch]))
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 2.4 * len(rows)), sharex=True)
    for ax, (label, (lo, mean, hi), bands) in zip(axes, rows, strict=True):
        ax.fill_between(traj.t, lo, hi, color="tab:blue", alpha=0.2, label="min-max")
        ax.plot(traj.t, mean, color="tab:blue", lw=1, label="mean")
        ax.plot(traj.t, lo, color="tab:blue", lw=0.6, ls="--")
        for b in bands:
            ax.axhline(b, color="tab:red", lw=0.8, ls=":")
        if label.startswith("distance"):
            ax.axhline(params.agent.wingspan, color="k", lw=0.8, ls="-.", label="wingspan")
        for tw in traj.waypoint_times[~np.isnan(traj.waypoint_times)]:
            ax.axvline(tw, color="gray", lw=0.6)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Relative states over all pairs (tolerance bands dotted)")
    return _save(fig, out / "relative_states.png")


def speeds(traj: Trajectory, params: ControllerParams, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(traj.t, traj.u, lw=0.7)
    ax.axhline(params.agent.max_speed, color="tab:red", ls=":", lw=0.8, label="u_max")
    ax.axhline(params.agent.cruise_speed, color="k", ls="--", lw=0.6, label="u_crs")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("u [m/s]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Speed of each agent")
    return _save(fig, out / "speed.png")


def controls(traj: Trajectory, params: ControllerParams, out: Path) -> Path:
    names = [
        ("a", "a [m/s²]", params.agent.max_accel),
        ("r", "r [rad/s]", params.agent.max_yaw_rate),
    ]
    if params.model == "3d":
        names.append(("q", "q [rad/s]", params.agent.max_pitch_rate))
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.6 * len(names)), sharex=True)
    for ax, (key, label, lim) in zip(axes, names, strict=True):
        ax.plot(traj.t, getattr(traj, key), lw=0.6)
        ax.axhline(lim, color="tab:red", ls=":", lw=0.8)
        ax.axhline(-lim, color="tab:red", ls=":", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Controls of each agent (limits dotted)")
    return _save(fig, out / "controls.png")


def control_terms(traj: Trajectory, params: ControllerParams, out: Path) -> list[Path]:
    informed = np.flatnonzero(traj.informed)
    followers = np.flatnonzero(~traj.informed)
    chosen = [("informed", int(informed[0]))] if informed.size else []
    if followers.size:
        chosen.append(("follower", int(followers[0])))
    keys = ["a", "r"] + (["q"] if params.model == "3d" else [])
    paths = []
    for role, k in chosen:
        fig, axes = plt.subplots(len(keys), 1, figsize=(8, 2.6 * len(keys)), sharex=True)
        for ax, key in zip(axes, keys, strict=True):
            terms = getattr(traj, f"terms_{key}")[:, k, :]
            for m, name in enumerate(TERMS):
                ax.plot(traj.t, terms[:, m], lw=0.8, label=name)
            ax.plot(traj.t, getattr(traj, key)[:, k], lw=1.0, color="k", ls="--",
                    label="applied")  # fmt: skip
            ax.set_ylabel(key)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, ncol=5)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle(f"Terms of each control, agent {k + 1} ({role})")
        paths.append(_save(fig, out / f"terms_agent{k + 1}_{role}.png"))
    return paths


def energy_plot(traj: Trajectory, out: Path) -> Path:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    a1.semilogy(traj.t, np.maximum(traj.V, 1e-9), color="k", label="V")
    for key, label in (("K_", "K"), ("J_H", "J_H"), ("J_F", "J_F"), ("J_T", "J_T")):
        a1.semilogy(traj.t, np.maximum(getattr(traj, key), 1e-9), lw=0.8, label=label)
    a1.legend(fontsize=7, ncol=5)
    a1.set_ylabel("energy")
    a1.grid(alpha=0.3)
    a2.plot(traj.t, energy_rate(traj), lw=0.7)
    a2.set_ylabel("dV/dt")
    a2.set_xlabel("t [s]")
    a2.grid(alpha=0.3)
    fig.suptitle("Energy (Lyapunov) function and its rate")
    return _save(fig, out / "energy.png")


def lambda2_plot(traj: Trajectory, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(traj.t, traj.lambda2, lw=1)
    ax.axhline(traj.R.shape[1], color="k", ls=":", lw=0.8, label="complete graph (N)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("λ2")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Algebraic connectivity of the sensing graph")
    return _save(fig, out / "lambda2.png")


def all_figures(
    traj: Trajectory, params: ControllerParams, out: Path, tol: Tolerances | None = None
) -> list[Path]:
    """Draw every figure of a run into ``out`` (created). Returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    tol = tol or Tolerances()
    stats = pair_stats(traj)
    paths = trajectories(traj, params, out)
    paths.append(final_positions(traj, params, out))
    paths.append(relative_states(traj, params, stats, out, tol))
    paths.append(speeds(traj, params, out))
    paths.append(controls(traj, params, out))
    paths.extend(control_terms(traj, params, out))
    paths.append(energy_plot(traj, out))
    paths.append(lambda2_plot(traj, out))
    return paths
