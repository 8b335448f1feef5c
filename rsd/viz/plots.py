"""The paper's pictures as PNG files: trajectories, population density, regret/entropy, zero-shot goals.

Every function takes numpy arrays, writes one PNG (parent folders created, written to a temporary file in
the same folder and then moved into place with ``os.replace``) and returns its :class:`~pathlib.Path`.

=====================================  ========================================================  =========
function                               picture                                                   paper
=====================================  ========================================================  =========
:func:`maze_trajectories`              top-down maze, one line per skill trajectory              Fig. 5, 8
:func:`representation_trajectories`    the same trajectories in representation space (ψ or φ)    Fig. 5, 8
:func:`population_density`             filled contours of the skill population P_z per stage     Fig. 6
:func:`regret_entropy`                 regret and entropy of P_z over env steps                  Fig. 7
:func:`zero_shot_goals`                goals reached / missed with their trajectories            Table 1
=====================================  ========================================================  =========

Skill colours (:func:`skill_colors`): hue from the angle of the skill in the plane, saturation and
brightness from its norm (grey = a skill near 0, a vivid colour = a long skill), the usual skill-discovery
colour wheel. A 2-D skill is used as it is; a skill of more dimensions is first projected on the first two
principal components of the skills being drawn. Each trajectory picture has a colour-wheel key at its side.

Coordinates are in each env's native units (pointmaze: maze2d qpos, a cell = 1, ``q0`` along the map's
rows; antmaze and ant: a cell = 4), as ``info["xy"]``; ``antmaze_units=True`` draws pointmaze in the
reference code's antmaze drawing units instead, which is how the paper shows Maze2d. NaN points inside a
trajectory (e.g. padding after an early stop) are not drawn; infinities are an error.

This module uses ``matplotlib.figure.Figure`` with the Agg canvas directly: no pyplot, no global backend
change, no GUI, safe from several threads. It imports neither torch nor the Rust core; the maze geometry
(``rsd.envs.maze``) is imported only by the functions that draw a maze.
"""

from __future__ import annotations

import math
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "DensityPanel",
    "kitchen_tasks",
    "maze_trajectories",
    "mixture_density",
    "population_density",
    "regret_entropy",
    "representation_trajectories",
    "skill_colors",
    "zero_shot_goals",
]

MAZE_ENVS = ("pointmaze-large", "antmaze-medium", "antmaze-large")
OPEN_ENVS = ("ant",)
PLOT_ENVS = MAZE_ENVS + OPEN_ENVS

_DPI = 100
_GRID = 201  # density grid points per axis over [-1, 1]


# --------------------------------------------------------------------------------------------------------------
# Validation


def _array(name: str, value: ArrayLike, *, allow_nan: bool = False) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array: {exc}") from None
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if bad.any():
        what = "infinite" if allow_nan else "non-finite (NaN or inf)"
        raise ValueError(f"{name} has {int(bad.sum())} {what} value(s)")
    return a


def _trajectories(name: str, value: ArrayLike, dim: int | None = None) -> NDArray[np.float64]:
    """A [N, T+1, dim] array of trajectories: NaN allowed (not drawn), inf not, the start finite."""
    a = _array(name, value, allow_nan=True)
    want = "[N, T+1, 2]" if dim == 2 else "[N, T+1, k]"
    if a.ndim != 3 or (dim is not None and a.shape[2] != dim):
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0 or a.shape[2] == 0:
        raise ValueError(f"{name} must hold at least one trajectory of at least one point, got shape {a.shape}")
    if not np.isfinite(a[:, 0]).all():
        raise ValueError(f"{name}: the first point of every trajectory must be finite")
    return a


def _skills(value: ArrayLike, n: int, what: str) -> NDArray[np.float64]:
    z = _array("skills", value)
    if z.ndim != 2 or z.shape[1] == 0:
        raise ValueError(f"skills must have shape [N, d], got {z.shape}")
    if z.shape[0] != n:
        raise ValueError(f"skills has {z.shape[0]} rows but {what} has {n} trajectories; they must match")
    return z


def _check_env(env: str) -> str:
    """A built-in env with a floor, or a registered env (drawn as an open floor of its coverage coordinates)."""
    if env not in PLOT_ENVS:
        from rsd.envs import EnvError, user_spec

        try:
            registered = user_spec(env) is not None  # None for a built-in env (the kitchen has no floor)
        except EnvError:
            registered = False
        if not registered:
            raise ValueError(f"unknown env {env!r}; valid names are: {', '.join(PLOT_ENVS)} or a registered env")
    return env


def _png_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise ValueError(f"pictures are PNG files: {str(p)!r} must end in .png")
    return p


# --------------------------------------------------------------------------------------------------------------
# Figures and files


def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _wrap(title: str, width_in: float) -> str:
    """Wrap a long title to the figure's width (about 11 characters per inch at font size 10)."""
    import textwrap

    return "\n".join(textwrap.fill(line, max(30, int(width_in * 11))) for line in title.splitlines() or [""])


def _save(fig: Figure, path: Path, dpi: int) -> Path:
    """Write ``fig`` to ``path`` atomically (temp file in the same folder, then ``os.replace``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # Not tempfile.mkstemp: its files are mode 0600; this one gets the usual umask-based mode.
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        with open(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), "wb") as fh:
            fig.savefig(fh, format="png", dpi=dpi, bbox_inches="tight", pad_inches=0.08)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    finally:
        fig.clear()
    return path


# --------------------------------------------------------------------------------------------------------------
# Colours


@dataclass(frozen=True)
class _PCA:
    centre: NDArray[np.float64]  # [k]
    components: NDArray[np.float64]  # [2, k]: zero rows where the data has fewer directions
    variance: NDArray[np.float64]  # [2]: fraction of the variance each component explains

    def project(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = (points - self.centre) @ self.components.T
        return out


def _pca2(points: NDArray[np.float64]) -> _PCA:
    """The first two principal components of [N, k] points (centred, numpy SVD, signs fixed)."""
    centre = points.mean(axis=0)
    _, s, vt = np.linalg.svd(points - centre, full_matrices=False)
    comps = np.zeros((2, points.shape[1]))
    comps[: min(2, len(vt))] = vt[:2]
    for c in comps:  # deterministic sign: the largest loading is positive
        if c.any() and c[np.argmax(np.abs(c))] < 0:
            c *= -1
    var = np.zeros(2)
    total = float(np.sum(s**2))
    if total > 0:
        var[: min(2, len(s))] = (s[:2] ** 2) / total
    return _PCA(centre, comps, var)


def _wheel_rgb(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Colour of 2-D points with norm ≤ 1: hue = angle, saturation and brightness grow with the norm."""
    from matplotlib.colors import hsv_to_rgb

    r = np.clip(np.hypot(xy[..., 0], xy[..., 1]), 0.0, 1.0)
    hue = (np.arctan2(xy[..., 1], xy[..., 0]) / (2 * np.pi)) % 1.0
    hsv = np.stack([hue, r, 0.55 + 0.35 * r], axis=-1)
    out: NDArray[np.float64] = hsv_to_rgb(hsv)
    return out


@dataclass(frozen=True)
class _SkillColours:
    rgb: NDArray[np.float64]  # [N, 3]
    wheel_xy: NDArray[np.float64]  # [N, 2]: where each skill sits on the unit colour wheel
    labels: tuple[str, str]  # axis names of the wheel
    note: str  # one line on what the colour means


def _skill_colours(skills: NDArray[np.float64]) -> _SkillColours:
    d = skills.shape[1]
    if d == 1:
        plane = np.concatenate([skills, np.zeros_like(skills)], axis=1)
        labels, note = ("z₀", ""), "hue: sign of z\nvivid: |z| large, grey: z ≈ 0"
    elif d == 2:
        plane, labels, note = skills, ("z₀", "z₁"), "hue: direction of z\nvivid: ‖z‖ ≈ 1, grey: z ≈ 0"
    else:
        pca = _pca2(skills)
        plane, var = pca.project(skills), pca.variance
        labels = (f"PC1 of z ({var[0]:.0%})", f"PC2 of z ({var[1]:.0%})")
        note = f"z (d={d}) on its first 2 PCs\nhue: direction, grey: near the mean"
    # Norms up to 1 (unit skills, the [-1, 1]^2 disc) keep their size; longer skills are scaled down together.
    scale = max(1.0, float(np.max(np.hypot(plane[:, 0], plane[:, 1]))))
    wheel_xy = plane / scale
    return _SkillColours(_wheel_rgb(wheel_xy), wheel_xy, labels, note)


def skill_colors(skills: ArrayLike) -> NDArray[np.float64]:
    """RGB colours ([N, 3] in [0, 1]) of skills ``[N, d]``: the colour wheel used by every trajectory picture.

    d == 2: hue from the angle of z, saturation and brightness from ‖z‖ (grey at 0, vivid at ‖z‖ = 1; if some
    ‖z‖ > 1 all skills are divided by the largest norm). d > 2: the same, on the skills' first two principal
    components (centred, via SVD). d == 1: z is read as (z, 0).
    """
    z = _array("skills", skills)
    if z.ndim != 2 or z.shape[0] == 0 or z.shape[1] == 0:
        raise ValueError(f"skills must have shape [N, d] with N, d >= 1, got {z.shape}")
    return _skill_colours(z).rgb


def _colour_wheel(ax: Axes, colours: _SkillColours) -> None:
    """A small colour-wheel key to the right of ``ax``, with the drawn skills as dots on it."""
    key = ax.inset_axes((1.04, 0.58, 0.4, 0.4))
    n = 121
    g = np.linspace(-1.0, 1.0, n)
    gx, gy = np.meshgrid(g, g)
    rgba = np.ones((n, n, 4))
    rgba[..., :3] = _wheel_rgb(np.stack([gx, gy], axis=-1))
    rgba[..., 3] = (np.hypot(gx, gy) <= 1.0).astype(float)
    key.imshow(rgba, extent=(-1, 1, -1, 1), origin="lower", interpolation="bilinear")
    key.scatter(colours.wheel_xy[:, 0], colours.wheel_xy[:, 1], s=4, c="k", linewidths=0, alpha=0.6)
    key.set_xlim(-1.08, 1.08)
    key.set_ylim(-1.08, 1.08)
    key.set_aspect("equal")
    key.set_xticks([])
    key.set_yticks([])
    for side in key.spines.values():
        side.set_visible(False)
    key.set_xlabel(colours.labels[0], fontsize=7.5, labelpad=1)
    key.set_ylabel(colours.labels[1], fontsize=7.5, labelpad=1)
    key.set_title("skill colour", fontsize=8.5, pad=2)
    ax.text(1.24, 0.5, colours.note, transform=ax.transAxes, ha="center", va="top", fontsize=7, color="0.25")


def _draw_trajectories(ax: Axes, pts: NDArray[np.float64], rgb: NDArray[np.float64], *,
                       linewidth: float = 1.0, alpha: float = 0.85) -> None:
    """One line per trajectory in its colour, a black ring at the start, a dot at the last finite point."""
    from matplotlib.collections import LineCollection

    segments = [p for p in pts]  # NaN points break a line
    ax.add_collection(LineCollection(segments, colors=rgb, linewidths=linewidth, alpha=alpha, zorder=2))
    from matplotlib.lines import Line2D

    ends = np.array([p[np.isfinite(p).all(axis=1)][-1] for p in pts])
    ax.scatter(ends[:, 0], ends[:, 1], s=9, c=rgb, linewidths=0, zorder=3)
    ax.scatter(pts[:, 0, 0], pts[:, 0, 1], s=12, facecolors="none", edgecolors="k", linewidths=0.6, zorder=4)
    handles = [Line2D([], [], color="0.45", linewidth=1.0, label="trajectory (skill colour)"),
               Line2D([], [], marker="o", color="0.45", markersize=4, linestyle="none", label="end"),
               Line2D([], [], marker="o", markerfacecolor="none", markeredgecolor="k", markersize=5,
                      linestyle="none", label="start")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 0.36), fontsize=7, frameon=False)


# --------------------------------------------------------------------------------------------------------------
# Maze frame


def _maze_frame(ax: Axes, env: str, points: NDArray[np.float64], *, antmaze_units: bool,
                pad: float = 0.0) -> None:
    """Walls (mazes) or square limits around ``points`` [P, 2] (open ``ant``), axis labels."""
    if env in MAZE_ENVS:
        from rsd.envs.maze import draw

        draw(ax, env, antmaze_units=antmaze_units)
        if env == "pointmaze-large" and not antmaze_units:
            ax.set_xlabel("q₀ (maze2d units, along the map's rows)")
            ax.set_ylabel("q₁ (maze2d units)")
        else:
            ax.set_xlabel("x (antmaze units)")
            ax.set_ylabel("y (antmaze units)")
    else:
        p = points[np.isfinite(points).all(axis=1)]
        lo, hi = p.min(axis=0) - pad, p.max(axis=0) + pad
        centre = (lo + hi) / 2
        half = max(float(np.max(hi - lo)) / 2 * 1.08, 1.0)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.grid(True, color="0.9", linewidth=0.6, zorder=0)
        ax.set_xlabel("x")
        ax.set_ylabel("y")


def _to_drawing_units(env: str, xy: NDArray[np.float64], antmaze_units: bool) -> NDArray[np.float64]:
    if antmaze_units and env == "pointmaze-large":
        from rsd.envs.maze import pointmaze_to_antmaze

        return pointmaze_to_antmaze(xy)
    return xy


def _units_scale(env: str, antmaze_units: bool) -> float:
    return 4.0 if (antmaze_units and env == "pointmaze-large") else 1.0


# --------------------------------------------------------------------------------------------------------------
# 1. Trajectories in the maze (Fig. 5 left, Fig. 8 left)


def maze_trajectories(env: str, xy: ArrayLike, skills: ArrayLike, path: str | os.PathLike[str], *,
                      title: str | None = None, antmaze_units: bool = False, dpi: int = _DPI) -> Path:
    """Top-down picture of trajectories ``xy`` [N, T+1, 2] of ``env`` coloured by their ``skills`` [N, d].

    Mazes get their walls (``rsd.envs.maze.draw``); the open ``ant`` arena gets square limits around the
    data. Each trajectory starts at a black ring and ends at a dot of its colour. See :func:`skill_colors`.
    """
    env = _check_env(env)
    out = _png_path(path)
    pts = _trajectories("xy", xy, 2)
    z = _skills(skills, pts.shape[0], "xy")
    colours = _skill_colours(z)
    pts = _to_drawing_units(env, pts, antmaze_units)

    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot()
    _maze_frame(ax, env, pts.reshape(-1, 2), antmaze_units=antmaze_units)
    _draw_trajectories(ax, pts, colours.rgb)
    _colour_wheel(ax, colours)
    ax.set_title(_wrap(title if title is not None else f"{env}: {pts.shape[0]} skill trajectories", 6.0),
                 fontsize=10)
    return _save(fig, out, dpi)


# --------------------------------------------------------------------------------------------------------------
# 2. Trajectories in representation space (Fig. 5 right, Fig. 8 right)


def representation_trajectories(psi: ArrayLike, skills: ArrayLike, path: str | os.PathLike[str], *,
                                title: str | None = None, axis_label: str = "ψ", dpi: int = _DPI) -> Path:
    """The trajectories in representation space: ``psi`` [N, T+1, k], coloured by ``skills`` [N, d].

    k == 2 is drawn as it is; k > 2 on the first two principal components of all (finite) points, the axes
    saying so and how much variance each explains; k == 1 against the time step. Same colours as
    :func:`maze_trajectories` for the same skills.
    """
    out = _png_path(path)
    rep = _trajectories("psi", psi)
    z = _skills(skills, rep.shape[0], "psi")
    colours = _skill_colours(z)
    n, t1, k = rep.shape

    if k == 1:
        steps = np.broadcast_to(np.arange(t1, dtype=np.float64), (n, t1))
        pts = np.stack([steps, rep[..., 0]], axis=-1)
        xlabel, ylabel = "time step", f"{axis_label}₀"
    elif k == 2:
        pts = rep
        xlabel, ylabel = f"{axis_label}₀", f"{axis_label}₁"
    else:
        flat = rep.reshape(-1, k)
        pca = _pca2(flat[np.isfinite(flat).all(axis=1)])
        pts, var = pca.project(rep), pca.variance
        xlabel = f"PC1 of {axis_label} ({var[0]:.0%} of variance, k={k})"
        ylabel = f"PC2 of {axis_label} ({var[1]:.0%})"

    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot()
    _draw_trajectories(ax, pts, colours.rgb)
    ax.autoscale_view()
    if k >= 2:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, color="0.9", linewidth=0.6, zorder=0)
    ax.set_axisbelow(True)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    _colour_wheel(ax, colours)
    ax.set_title(_wrap(title if title is not None else f"{n} trajectories in {axis_label}-space", 6.0),
                 fontsize=10)
    return _save(fig, out, dpi)


# --------------------------------------------------------------------------------------------------------------
# 3. Population density (Fig. 6)


@dataclass(frozen=True)
class DensityPanel:
    """One stage of the skill population P_z: a mixture of ``M`` diagonal Gaussians over [-1, 1]^d.

    ``means``, ``stds`` [M, d]; ``weights`` [M] (normalised when drawn); ``psi`` [N, T+1, d] or None:
    trajectories in representation space of skills sampled from P_z at that stage.
    """

    epoch: int
    env_steps: int
    means: NDArray[np.float64]
    stds: NDArray[np.float64]
    weights: NDArray[np.float64]
    psi: NDArray[np.float64] | None = None


def _check_panel(i: int, panel: DensityPanel) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                        NDArray[np.float64], NDArray[np.float64] | None]:
    where = f"panels[{i}]"
    if not isinstance(panel, DensityPanel):
        raise ValueError(f"{where} must be a DensityPanel, got {type(panel).__name__}")
    means = _array(f"{where}.means", panel.means)
    stds = _array(f"{where}.stds", panel.stds)
    weights = _array(f"{where}.weights", panel.weights)
    if means.ndim != 2:
        raise ValueError(f"{where}.means must have shape [M, d], got {means.shape}")
    m, d = means.shape
    if d < 2:
        raise ValueError(f"{where}: the density picture needs skills of at least 2 dims, got d={d}")
    if stds.shape != means.shape:
        raise ValueError(f"{where}.stds must have the shape of means {means.shape}, got {stds.shape}")
    if weights.shape != (m,):
        raise ValueError(f"{where}.weights must have shape [M] = ({m},), got {weights.shape}")
    if (stds <= 0).any():
        raise ValueError(f"{where}.stds must be > 0")
    if (weights < 0).any() or (m > 0 and weights.sum() <= 0):
        raise ValueError(f"{where}.weights must be >= 0 with a positive sum")
    psi = None
    if panel.psi is not None:
        psi = _trajectories(f"{where}.psi", panel.psi)
        if psi.shape[2] != d:
            raise ValueError(f"{where}.psi must have shape [N, T+1, d] with d={d} (the skill dims), "
                             f"got {psi.shape}")
    return means, stds, weights, psi


def mixture_density(x: ArrayLike, y: ArrayLike, means: ArrayLike, stds: ArrayLike,
                    weights: ArrayLike) -> NDArray[np.float64]:
    """Density at points (x, y) of Σ_m w_m N(mean_m, diag std_m²), marginal over dims 0 and 1.

    For diagonal Gaussians the marginal over dims 0, 1 is exactly the mixture of the 2-D marginals, so the
    other dims are simply ignored. Weights are normalised; an empty mixture gives zeros.
    """
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    mu = np.asarray(means, dtype=np.float64)
    sd = np.asarray(stds, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if mu.ndim != 2 or mu.shape[1] < 2 or sd.shape != mu.shape or w.shape != (mu.shape[0],):
        raise ValueError(f"means, stds must have shape [M, d >= 2] and weights [M]; got {mu.shape}, {sd.shape}, "
                         f"{w.shape}")
    mu, sd = mu[:, :2], sd[:, :2]
    out = np.zeros(np.broadcast(xa, ya).shape)
    if w.size == 0:
        return out
    w = w / w.sum()
    for wm, (mx, my), (sx, sy) in zip(w, mu, sd):
        out += wm * np.exp(-0.5 * (((xa - mx) / sx) ** 2 + ((ya - my) / sy) ** 2)) / (2 * np.pi * sx * sy)
    return out


def _fmt_steps(n: int) -> str:
    if abs(n) < 100_000:
        return f"{n:,}"
    mantissa, exp = f"{n:.3g}".split("e")  # "1.92e+07" → "1.92e7"
    return f"{mantissa}e{int(exp)}"


def population_density(panels: Sequence[DensityPanel], path: str | os.PathLike[str], *,
                       title: str | None = None, dpi: int = _DPI) -> Path:
    """Fig. 6: per stage, filled contours of the density of P_z over [-1, 1]² with its member means and the
    ψ-trajectories of skills sampled from it; one colour bar shared by all panels.

    For d > 2 the picture is the exact marginal over dims 0 and 1 (the axis labels say so). A panel with an
    empty population (M == 0) says so instead of a contour. Trajectories are coloured by the direction and
    length of their final ψ point (dims 0, 1; the colour wheel of :func:`skill_colors`).
    """
    out = _png_path(path)
    panels = list(panels)
    if not panels:
        raise ValueError("panels must hold at least one DensityPanel")
    checked = [_check_panel(i, p) for i, p in enumerate(panels)]

    g = np.linspace(-1.0, 1.0, _GRID)
    gx, gy = np.meshgrid(g, g)
    dens = [mixture_density(gx, gy, m, s, w) if len(w) else None for m, s, w, _ in checked]
    vmax = max((float(d.max()) for d in dens if d is not None), default=0.0)
    # Levels spaced quadratically: broad early populations stay visible next to peaked later ones.
    levels = vmax * np.linspace(0.0, 1.0, 13) ** 2 if vmax > 0 else None

    n = len(panels)
    ncols = {1: 1, 2: 2, 3: 3, 4: 2}.get(n, min(4, math.ceil(math.sqrt(n))))
    nrows = math.ceil(n / ncols)
    width = 3.1 * ncols + 0.9
    fig = _figure(width, 3.1 * nrows + 0.35)
    fig.set_layout_engine("constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    mappable = None
    for idx, ax in enumerate(axes.flat):
        if idx >= n:
            ax.set_visible(False)
            continue
        panel = panels[idx]
        means, _, weights, psi = checked[idx]
        d = means.shape[1]
        density = dens[idx]
        if density is not None and levels is not None:
            mappable = ax.contourf(gx, gy, density, levels=levels, cmap="Blues", extend="neither", zorder=0)
        else:
            ax.text(0.0, 0.0, "empty population\n(M = 0)", ha="center", va="center", fontsize=9, color="0.3")
        if psi is not None:
            pts = psi[..., :2]
            ends = np.array([p[np.isfinite(p).all(axis=1)][-1] for p in pts])
            rgb = _wheel_rgb(ends / max(1.0, float(np.max(np.hypot(ends[:, 0], ends[:, 1])))))
            from matplotlib.collections import LineCollection

            ax.add_collection(LineCollection(list(pts), colors=rgb, linewidths=0.8, alpha=0.9, zorder=2))
        if len(weights):
            w = weights / weights.sum()
            ax.scatter(means[:, 0], means[:, 1], s=12 + 60 * w, c="k", edgecolors="white", linewidths=0.7,
                       zorder=4, label="member mean (size ∝ weight)")
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        marg = "" if d == 2 else f" (marginal, d={d})"
        ax.set_xlabel(f"z₀, ψ₀{marg}", fontsize=8)
        ax.set_ylabel(f"z₁, ψ₁{marg}", fontsize=8)
        ax.set_xticks([-1, -0.5, 0, 0.5, 1])
        ax.set_yticks([-1, -0.5, 0, 0.5, 1])
        ax.tick_params(labelsize=7)
        ax.set_title(f"epoch {panel.epoch} ({_fmt_steps(int(panel.env_steps))} env steps)", fontsize=9)
    if mappable is not None:
        cbar = fig.colorbar(mappable, ax=axes.ravel().tolist(), shrink=0.85, pad=0.02)
        cbar.set_label("density")
        cbar.ax.tick_params(labelsize=7)
        cbar.ax.yaxis.set_major_formatter(_short_formatter())
    if any(len(c[2]) for c in checked) or any(c[3] is not None for c in checked):
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], marker="o", color="k", markeredgecolor="white", markersize=6, linestyle="none",
                          label="member mean (size ∝ weight)"),
                   Line2D([], [], color="0.45", linewidth=0.9,
                          label="ψ-trajectory of a skill drawn from P_z (colour: its end point)")]
        fig.legend(handles=handles, loc="outside lower center", ncols=1 if ncols == 1 else 2, fontsize=7,
                   frameon=False)
    fig.suptitle(_wrap(title if title is not None else "skill population P_z", width), fontsize=10)
    return _save(fig, out, dpi)


def _short_formatter() -> Any:
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda v, _: f"{v:.3g}")


# --------------------------------------------------------------------------------------------------------------
# 4. Regret and entropy (Fig. 7)


def regret_entropy(env_steps: ArrayLike, regret: ArrayLike, entropy: ArrayLike, path: str | os.PathLike[str],
                   *, regret_std: ArrayLike | None = None, title: str | None = None, dpi: int = _DPI) -> Path:
    """Fig. 7: mean regret (top) and the entropy of P_z (bottom) over env steps, sharing the x axis.

    ``regret_std`` (optional): the spread of the regret over the skills it was estimated for, drawn as a band
    of ± one std around the mean, so a regret that is mostly noise (a band far wider than the mean's moves)
    is visible.

    NaN values (epochs where a quantity was not computed) are dropped, not drawn; a series with no value
    says so in its panel. ``env_steps`` must be finite; points are drawn in order of env steps.
    """
    out = _png_path(path)
    steps = _array("env_steps", env_steps)
    reg = _array("regret", regret, allow_nan=True)
    ent = _array("entropy", entropy, allow_nan=True)
    if steps.ndim != 1:
        raise ValueError(f"env_steps must be 1-D, got shape {steps.shape}")
    for name, a in (("regret", reg), ("entropy", ent)):
        if a.shape != steps.shape:
            raise ValueError(f"{name} must have the shape of env_steps {steps.shape}, got {a.shape}")
    spread = None
    if regret_std is not None:
        spread = _array("regret_std", regret_std, allow_nan=True)
        if spread.shape != steps.shape:
            raise ValueError(f"regret_std must have the shape of env_steps {steps.shape}, got {spread.shape}")
    order = np.argsort(steps, kind="stable")
    steps, reg, ent = steps[order], reg[order], ent[order]
    if spread is not None:
        spread = spread[order]

    fig = _figure(6.0, 4.6)
    fig.set_layout_engine("constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    for ax, values, colour, label in ((top, reg, "tab:red", "mean regret"),
                                      (bottom, ent, "tab:blue", "entropy of P_z (nats)")):
        keep = np.isfinite(values)
        if keep.any():
            marker = "o" if keep.sum() <= 60 else None
            ax.plot(steps[keep], values[keep], color=colour, marker=marker, markersize=3, linewidth=1.4)
            if ax is top and spread is not None:
                band = keep & np.isfinite(spread)
                ax.fill_between(steps[band], (values - spread)[band], (values + spread)[band], color=colour,
                                alpha=0.18, linewidth=0, label="± std over the skills")
                if band.any():
                    ax.legend(fontsize=7, loc="upper right")
        else:
            ax.text(0.5, 0.5, "not computed", transform=ax.transAxes, ha="center", va="center", color="0.4")
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, color="0.9", linewidth=0.6)
    if steps.size:
        top.set_xlim(float(steps.min()), float(steps.max()) if steps.max() > steps.min() else float(steps.min()) + 1)
    top.axhline(0.0, color="0.6", linewidth=0.7, zorder=0)
    bottom.set_xlabel("env steps")
    bottom.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    fig.suptitle(_wrap(title if title is not None else "regret and entropy of the skill population", 6.0),
                 fontsize=10)
    return _save(fig, out, dpi)


# --------------------------------------------------------------------------------------------------------------
# 5. Zero-shot goals (Table 1)


def zero_shot_goals(env: str, goals: ArrayLike, xy: ArrayLike, success: ArrayLike, path: str | os.PathLike[str],
                    *, threshold: float, title: str | None = None, antmaze_units: bool = False,
                    dpi: int = _DPI) -> Path:
    """Zero-shot goal reaching: each goal ``goals`` [G, 2] with its success circle of radius ``threshold``
    (native units), green if reached and red if missed (``success`` [G] bool), the trajectory towards it
    (``xy`` [G, T+1, 2], NaN after an early stop allowed) thin in the same colour, and the starts.
    """
    env = _check_env(env)
    out = _png_path(path)
    g = _array("goals", goals)
    if g.ndim != 2 or g.shape[1] != 2 or g.shape[0] == 0:
        raise ValueError(f"goals must have shape [G, 2] with G >= 1, got {g.shape}")
    pts = _trajectories("xy", xy, 2)
    if pts.shape[0] != g.shape[0]:
        raise ValueError(f"xy has {pts.shape[0]} trajectories but there are {g.shape[0]} goals; they must match")
    ok = np.asarray(success)
    if ok.shape != (g.shape[0],):
        raise ValueError(f"success must have shape [G] = ({g.shape[0]},), got {ok.shape}")
    if ok.dtype != np.bool_:
        if not np.isin(ok, (0, 1)).all():
            raise ValueError("success must be boolean")
        ok = ok.astype(bool)
    thr = float(threshold)
    if not math.isfinite(thr) or thr <= 0:
        raise ValueError(f"threshold must be a positive number, got {threshold!r}")

    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    g = _to_drawing_units(env, g, antmaze_units)
    pts = _to_drawing_units(env, pts, antmaze_units)
    thr_draw = thr * _units_scale(env, antmaze_units)
    green, red = "#1a9641", "#d7191c"
    colours = np.where(ok[:, None], np.array([[0x1A, 0x96, 0x41]]) / 255, np.array([[0xD7, 0x19, 0x1C]]) / 255)

    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot()
    _maze_frame(ax, env, np.concatenate([pts.reshape(-1, 2), g]), antmaze_units=antmaze_units, pad=thr_draw)
    ax.add_collection(LineCollection(list(pts), colors=colours, linewidths=0.7, alpha=0.55, zorder=2))
    ax.add_collection(PatchCollection([Circle((float(x), float(y)), thr_draw) for x, y in g], facecolors="none",
                                      edgecolors=colours, linewidths=0.9, zorder=3))
    k, total = int(ok.sum()), len(ok)
    if k:
        ax.scatter(g[ok, 0], g[ok, 1], marker="*", s=55, c=green, edgecolors="k", linewidths=0.3, zorder=5)
    if k < total:
        ax.scatter(g[~ok, 0], g[~ok, 1], marker="X", s=32, c=red, edgecolors="k", linewidths=0.3, zorder=5)
    ax.scatter(pts[:, 0, 0], pts[:, 0, 1], marker="^", s=14, c="k", linewidths=0, zorder=6)
    handles = [
        Line2D([], [], marker="*", color=green, markeredgecolor="k", markeredgewidth=0.3, markersize=9,
               linestyle="-", linewidth=0.8, label=f"reached {k}/{total}"),
        Line2D([], [], marker="X", color=red, markeredgecolor="k", markeredgewidth=0.3, markersize=7,
               linestyle="-", linewidth=0.8, label=f"missed {total - k}/{total}"),
        Line2D([], [], marker="o", markerfacecolor="none", markeredgecolor="0.3", markersize=9, linestyle="none",
               label=f"success radius {thr:g}" + (" (maze2d units)" if thr_draw != thr else "")),
        Line2D([], [], marker="^", color="k", linestyle="none", markersize=6, label="start"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    ax.set_title(_wrap(title if title is not None else f"{env}: zero-shot goals, {k}/{total} reached", 6.0),
                 fontsize=10)
    return _save(fig, out, dpi)


# --------------------------------------------------------------------------------------------------------------
# 6. Kitchen tasks over training (the appendix's experiment)


def kitchen_tasks(env_steps: ArrayLike, completed: ArrayLike, tasks: Sequence[str], path: str | os.PathLike[str],
                  *, counted: int | None = None, title: str | None = None, dpi: int = _DPI) -> Path:
    """Which kitchen task the skills completed at each evaluation: one row per task (filled = completed),
    one column per evaluation at ``env_steps`` [E], ``completed`` [E, K] booleans; above it the count of
    the first ``counted`` tasks (all by default), the number the appendix's table reports."""
    out = _png_path(path)
    steps = _array("env_steps", env_steps)
    done = np.asarray(completed)
    if steps.ndim != 1 or steps.size == 0:
        raise ValueError(f"env_steps must be 1-D and non-empty, got shape {steps.shape}")
    if done.shape != (steps.size, len(tasks)):
        raise ValueError(f"completed must have shape [E, K] = ({steps.size}, {len(tasks)}), got {done.shape}")
    done = done.astype(bool)
    k = len(tasks) if counted is None else int(counted)
    order = np.argsort(steps, kind="stable")
    steps, done = steps[order], done[order]
    fig = _figure(max(5.0, 0.35 * steps.size + 2.5), 0.32 * len(tasks) + 2.2)
    fig.set_layout_engine("constrained")
    top, grid = fig.subplots(2, 1, sharex=True, height_ratios=[1.0, 0.45 * len(tasks)])
    x = np.arange(steps.size)
    top.plot(x, done[:, :k].sum(axis=1), color="tab:green", marker="o", markersize=3, linewidth=1.4)
    top.set_ylim(-0.3, k + 0.3)
    top.set_ylabel(f"tasks (of {k})", fontsize=9)
    top.grid(True, color="0.9", linewidth=0.6)
    grid.imshow(done.T, aspect="auto", cmap="Greens", vmin=0, vmax=1.4, interpolation="nearest")
    grid.set_yticks(range(len(tasks)), [t.replace("_", " ") for t in tasks], fontsize=8)
    labels = [f"{s / 1000:g}k" for s in steps]
    stride = max(1, steps.size // 12)
    grid.set_xticks(x[::stride], labels[::stride], fontsize=7)
    grid.set_xlabel("env steps")
    fig.suptitle(_wrap(title if title is not None else "kitchen tasks completed by the skills", 6.0), fontsize=10)
    return _save(fig, out, dpi)
