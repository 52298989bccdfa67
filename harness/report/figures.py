"""The report's figures (matplotlib, Agg): each returns or writes a PNG."""

from __future__ import annotations

import base64
import io
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - after choosing the non-interactive backend
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402

from harness.report.files import atomic  # noqa: E402
from harness.simulate import curves  # noqa: E402


def png_base64(fig) -> str:
    """A figure as a base64 PNG (for a self-contained page), the figure closed."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def timing_png(timings: list[dict], robots: list[str], index: dict, refused: dict | None = None) -> str:
    """Time per call per robot and engine of four quantities, native (solid) and through the adapter
    (hatched); ``index``: the aligned timing rows by ``(robot, engine, quantity, path)``; ``refused``:
    ``{(mode, robot): engines}`` that refused a robot, written where their bar would be."""
    qs = ["mass_matrix", "bias", "forward_dynamics", "link_poses"]
    engines = list(dict.fromkeys([r["engine"] for r in timings] + [e for es in (refused or {}).values() for e in es]))

    def medians(engine, q, path):
        return [index[key]["median_us"] if (key := (rb, engine, q, path)) in index else np.nan for rb in robots]

    fig, axes = plt.subplots(1, len(qs), figsize=(4 * len(qs), 1.2 + 0.1 * len(robots) * len(engines)), sharey=True,
                             layout="constrained")
    width = 0.8 / max(1, len(engines))
    for ax, q in zip(np.atleast_1d(axes), qs):
        for k, e in enumerate(engines):
            y = np.arange(len(robots)) + k * width
            ax.barh(y, medians(e, q, "adapter"), height=width, color=f"C{k}", alpha=0.35, hatch="///")
            ax.barh(y, medians(e, q, "native"), height=width, color=f"C{k}", label=e)
            for i, robot in enumerate(robots):
                if e in (refused or {}).get(("aligned", robot), []):
                    ax.text(0.01, y[i], f"{e}: refused", transform=ax.get_yaxis_transform(), va="center",
                            fontsize=7, color=f"C{k}")
        ax.set_xscale("log")
        ax.set_title(q, fontsize=9)
        ax.set_xlabel("µs per call")
    ax0 = np.atleast_1d(axes)[0]
    ax0.set_yticks(np.arange(len(robots)) + 0.4 - width / 2, robots, fontsize=8)
    fig.legend(*ax0.get_legend_handles_labels(), loc="outside lower center", ncol=len(engines), fontsize=8)
    fig.suptitle("Time per call: solid, the engine's native call; hatched, through the adapter", fontsize=10)
    return png_base64(fig)


# plot styles: a colour per engine, a marker per kind of integrator (identical curves stay visible)
ENGINE_COLORS = {"reference": "black", "pinocchio": "tab:blue", "mujoco": "tab:orange", "pybullet": "tab:green",
                 "dart": "tab:red"}
INTEGRATOR_MARKERS = {"explicit_euler": "x", "semi_implicit_euler": "o", "euler": "o", "step": "o",
                      "implicitfast": "s", "rk4": "^", "stormer_verlet": "D"}


def simulation_png(robot: str, rows, path: Path):
    """Error against dt, and wall time against trajectory error and against energy drift (log-log),
    one line per engine:integrator; ``rows``: what :func:`harness.simulate.run_simulation` returns."""
    fig = Figure(figsize=(16, 5))
    axes = fig.subplots(1, 3)
    panels = [("dt_ms", "trajectory_error", "dt (ms)", "trajectory error", "convergence"),
              ("trajectory_error", "wall_us_per_sim_s", "trajectory error", "µs wall per simulated second",
               "speed against accuracy"),
              ("energy_drift", "wall_us_per_sim_s", "energy drift |ΔH| / max T", "µs wall per simulated second",
               "speed against energy drift")]
    for (rb, engine, integrator), pts in curves(rows).items():
        if rb != robot:
            continue
        style = {"color": ENGINE_COLORS.get(engine), "marker": INTEGRATOR_MARKERS.get(integrator, "o"),
                 "mfc": "none", "ms": 6, "lw": 1, "alpha": 0.8, "label": f"{engine}: {integrator}"}
        for ax, (x, y, *_) in zip(axes, panels):
            xs, ys = pts[x].to_numpy(float), pts[y].to_numpy(float)
            keep = (xs > 0) & (ys > 0)
            ax.loglog(xs[keep], ys[keep], **style)
    for ax, (_, _, xlabel, ylabel, title) in zip(axes, panels):
        ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
        ax.grid(True, which="both", alpha=0.3)
    config = rows.attrs["config"]
    dts_ms = [dt * 1e3 for dt in config["dts_s"]]
    axes[0].set_xticks(dts_ms, [f"{dt:g}" for dt in dts_ms])
    axes[0].xaxis.set_minor_formatter(NullFormatter())
    axes[2].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    torque = config["torque"]
    motion = f"motion under joint torques in ±{torque:g}" if torque else "unforced motion"
    fig.suptitle(f"{robot}: {config['duration_s']:g} s of {motion}, every engine's own stepping")
    with atomic(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90, bbox_inches="tight")
