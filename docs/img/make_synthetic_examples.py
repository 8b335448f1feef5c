"""Synthetic data for the example pictures of docs/pictures.md."""
import sys
from pathlib import Path
import numpy as np
from rsd.viz import plots
from rsd.envs.maze import maze_geometry, zero_shot_goals

out = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/plots_demo/out")
rng = np.random.default_rng(0)


def walk(name, skills, T, step, start=None, noise=0.9, scale=1.0):
    """Skill-driven random walk that stays out of walls: heading drifts toward the skill's direction."""
    g = maze_geometry(name) if name != "ant" else None
    n = len(skills)
    xy = np.zeros((n, T + 1, 2))
    s0 = np.zeros(2) if g is None else g.start_xy
    xy[:, 0] = s0 + rng.uniform(-0.1, 0.1, (n, 2)) * scale
    d2 = skills[:, :2]
    speed = np.clip(np.linalg.norm(d2, axis=1), 0.15, None)
    heading = np.arctan2(d2[:, 1], d2[:, 0])
    for t in range(T):
        heading = heading + rng.normal(0, noise, n) * 0.3
        v = step * speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)
        nxt = xy[:, t] + v
        if g is not None:
            m = 0.08 * g.cell_size
            bad = np.zeros(n, bool)
            for dx, dy in ((m, 0), (-m, 0), (0, m), (0, -m)):
                bad |= g.in_wall(nxt + np.array([dx, dy]))
            # bounce: turn by a random angle and stay
            heading = np.where(bad, heading + rng.uniform(np.pi / 2, 3 * np.pi / 2, n), heading)
            nxt = np.where(bad[:, None], xy[:, t], nxt)
        xy[:, t + 1] = nxt
    return xy


# 1 + 2: pointmaze, d = 2 skills in [-1,1]^2
z2 = rng.uniform(-1, 1, (48, 2))
xy = walk("pointmaze-large", z2, 300, 0.1)
psi = np.tanh(np.cumsum(np.concatenate([np.zeros((48, 1, 2)), np.diff(xy, axis=1)], 1), axis=1) / 4.0)
psi = psi + np.linspace(0, 1, 301)[None, :, None] * 0.3 * z2[:, None, :]
plots.maze_trajectories("pointmaze-large", xy, z2, out / "maze_trajectories_pointmaze.png")
plots.representation_trajectories(np.clip(psi, -1, 1), z2, out / "repr_trajectories_pointmaze.png")
plots.maze_trajectories("pointmaze-large", xy, z2, out / "maze_trajectories_pointmaze_antunits.png",
                        antmaze_units=True, title="pointmaze-large in antmaze drawing units")

# antmaze-large d = 4
z4 = rng.uniform(-1, 1, (64, 4))
xya = walk("antmaze-large", z4, 300, 0.3, scale=4)
plots.maze_trajectories("antmaze-large", xya, z4, out / "maze_trajectories_antmaze_d4.png")
W = rng.normal(size=(2, 6))
phi = np.concatenate([xya / 10, np.sin(xya / 7)], axis=-1) @ np.vstack([np.eye(4), W[:, :4] * 0.2]).T if False else None
phi = np.concatenate([xya / 10, (xya / 10) ** 2 * 0.3, np.sin(xya / 5) * 0.2], axis=-1)
plots.representation_trajectories(phi, z4, out / "repr_trajectories_antmaze_d4.png", axis_label="φ")

# ant, unit-vector skills (METRA)
zu = rng.normal(size=(24, 2)); zu /= np.linalg.norm(zu, axis=1, keepdims=True)
t = np.arange(201)[None, :, None]
xyant = zu[:, None, :] * t * 0.12 + np.cumsum(rng.normal(0, 0.15, (24, 201, 2)), axis=1)
plots.maze_trajectories("ant", xyant, zu, out / "maze_trajectories_ant.png", title="ant: METRA-style unit skills")

# 3: population density, 4 stages, d = 2
def panel(epoch, means, stds, w, n=12):
    means, stds, w = np.asarray(means, float), np.asarray(stds, float), np.asarray(w, float)
    if len(w):
        k = rng.choice(len(w), n, p=w / w.sum())
        z = np.clip(means[k] + stds[k] * rng.normal(size=means[k].shape), -1, 1)
        frac = np.linspace(0, 1, 101)[None, :, None]
        psi = z[:, None, :] * frac ** 0.7 + np.cumsum(rng.normal(0, 0.01, (n, 101, z.shape[1])), axis=1)
    else:
        psi = None
    return plots.DensityPanel(epoch, epoch * 4800, means, stds, w, psi)

panels = [
    panel(4166, [[0.0, 0.0]], [[0.5, 0.5]], [1.0]),
    panel(8333, [[0.0, 0.0], [0.6, 0.3], [0.7, 0.6]], [[0.5, 0.5], [0.2, 0.2], [0.15, 0.2]], [0.3, 0.35, 0.35]),
    panel(14583, [[0.6, 0.3], [0.7, 0.6], [-0.4, 0.7]], [[0.2, 0.2], [0.15, 0.2], [0.25, 0.15]], [0.2, 0.5, 0.3]),
    panel(18750, [[0.7, 0.6], [-0.4, 0.7], [0.8, -0.6]], [[0.12, 0.1], [0.2, 0.15], [0.2, 0.25]], [0.3, 0.3, 0.4]),
]
plots.population_density(panels, out / "population_density.png", title="pointmaze-large: P_z over training")
p4 = [
    plots.DensityPanel(0, 0, np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0), None),
    panel(500, [[0.2, -0.1, 0.5, 0.0], [-0.5, 0.4, 0.0, 0.3], [0.6, 0.6, -0.3, 0.1]],
          [[0.3, 0.2, 0.3, 0.3], [0.2, 0.3, 0.1, 0.2], [0.15, 0.15, 0.2, 0.2]], [1, 2, 1]),
]
plots.population_density(p4, out / "population_density_d4.png")

# 4: regret / entropy with NaNs
ep = np.arange(0, 20000, 100)
steps = ep * 4800
x = steps / steps.max()
reg = 4 * x / 0.15 * np.exp(1 - x / 0.15) * 0.25 + rng.normal(0, 0.05, len(x))
reg = np.maximum(reg, 0) * (1 - x) ** 2
ent = -1.5 + 2.2 * (1 - np.exp(-x / 0.1)) + rng.normal(0, 0.05, len(x))
reg[::3] = np.nan; ent[1::4] = np.nan
plots.regret_entropy(steps, reg, ent, out / "regret_entropy.png", title="pointmaze-large: regret and entropy of P_z")

# 5: zero-shot goals, all maze goals
for name, thr, stp in (("pointmaze-large", 0.25, 0.05), ("antmaze-large", 1.0, 0.2), ("antmaze-medium", 1.0, 0.2)):
    goals = zero_shot_goals(name)
    G = len(goals)
    g = maze_geometry(name)
    assert not g.in_wall(goals).any()
    T = 300
    # trajectory: straight-ish line from start to goal with noise; early stop -> NaN padding
    frac = np.clip(np.linspace(0, 1.2, T + 1), 0, 1)[None, :, None]
    start = g.start_xy + rng.uniform(-0.1, 0.1, (G, 2)) * g.cell_size
    reach = rng.uniform(0.4, 1.0, G)
    target = start + (goals - start) * reach[:, None]
    pts = start[:, None] + (target - start)[:, None] * frac + np.cumsum(rng.normal(0, 0.02 * g.cell_size, (G, T + 1, 2)), 1) * 0.2
    success = np.linalg.norm(pts[:, -1] - goals, axis=1) < thr
    for i in np.flatnonzero(success):
        d = np.linalg.norm(pts[i] - goals[i], axis=1)
        arr = int(np.argmax(d < thr))
        pts[i, arr + 1:] = np.nan
    plots.zero_shot_goals(name, goals, pts, success, out / f"zero_shot_{name}.png", threshold=thr)
plots.zero_shot_goals("pointmaze-large", zero_shot_goals("pointmaze-large"), np.repeat(g.start_xy[None, None], 46, 0) if False else
                      np.broadcast_to(maze_geometry("pointmaze-large").start_xy, (46, 2, 2)).copy(),
                      np.zeros(46, bool), out / "zero_shot_pointmaze_antunits.png", threshold=0.25, antmaze_units=True)
# ant zero-shot
gant = rng.uniform(-15, 15, (10, 2))
pa = gant[:, None] * np.linspace(0, 1, 101)[None, :, None] * rng.uniform(0.7, 1.05, (10, 1, 1))
sa = np.linalg.norm(pa[:, -1] - gant, axis=1) < 1.0
plots.zero_shot_goals("ant", gant, pa, sa, out / "zero_shot_ant.png", threshold=1.0)
print("ok")
