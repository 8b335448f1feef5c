"""rsd.viz.plots: every picture is a readable PNG, bad input is a clear ValueError, no torch, no pyplot."""

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import matplotlib.image as mpimg
import numpy as np
import pytest

from rsd.envs.maze import maze_geometry, zero_shot_goals
from rsd.viz import plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAZES = ["pointmaze-large", "antmaze-medium", "antmaze-large"]
ENVS = MAZES + ["ant"]


def assert_picture(path):
    """A non-empty PNG whose pixels are not one flat colour."""
    assert path.is_file()
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > 2000
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    rgb = img[..., :3]
    assert rgb.var() > 1e-3
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 20
    assert not [p for p in os.listdir(path.parent) if p.endswith(".tmp")], "temporary file left behind"


def start_xy(env):
    return np.zeros(2) if env == "ant" else maze_geometry(env).start_xy


def walk(env, n, t, rng):
    """Random walks from the start cell (walls ignored: only the drawing is under test)."""
    cell = 1.0 if env == "pointmaze-large" else 4.0
    steps = rng.normal(0.0, 0.1 * cell, (n, t, 2))
    xy = np.concatenate([np.zeros((n, 1, 2)), np.cumsum(steps, axis=1)], axis=1)
    return start_xy(env) + xy


@pytest.fixture
def rng():
    return np.random.default_rng(0)


# ---------------------------------------------------------------------------------------------------------------
# 1, 2: trajectories


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("d", [2, 4])
def test_maze_trajectories(tmp_path, rng, env, d):
    xy = walk(env, 12, 40, rng)
    skills = rng.uniform(-1, 1, (12, d))
    out = plots.maze_trajectories(env, xy, skills, tmp_path / "sub" / "dir" / "traj.png")
    assert out == tmp_path / "sub" / "dir" / "traj.png"
    assert_picture(out)


def test_maze_trajectories_nan_padding_antmaze_units_and_overwrite(tmp_path, rng):
    xy = walk("pointmaze-large", 6, 30, rng)
    xy[2, 10:] = np.nan  # an early-stopped trajectory
    path = tmp_path / "traj.png"
    path.write_bytes(b"old")
    plots.maze_trajectories("pointmaze-large", xy, rng.uniform(-1, 1, (6, 2)), path, title="custom",
                            antmaze_units=True)
    assert_picture(path)


@pytest.mark.parametrize("k", [1, 2, 3, 6])
def test_representation_trajectories(tmp_path, rng, k):
    psi = np.cumsum(rng.normal(0, 0.05, (10, 30, k)), axis=1)
    skills = rng.uniform(-1, 1, (10, 2 if k < 4 else 4))
    out = plots.representation_trajectories(psi, skills, tmp_path / f"psi{k}.png", axis_label="φ")
    assert_picture(out)


def test_skill_colours():
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rgb = plots.skill_colors(np.concatenate([unit, np.zeros((1, 2))]))
    assert rgb.shape == (9, 3) and (rgb >= 0).all() and (rgb <= 1).all()
    assert len(np.unique(np.round(rgb[:8], 3), axis=0)) == 8  # every direction its own hue
    assert np.ptp(rgb[8]) < 1e-9  # the zero skill is grey
    assert np.ptp(rgb[:8], axis=1).min() > 0.5  # unit skills are vivid
    # Deterministic; d > 2 goes through PCA and still gives distinct colours.
    np.testing.assert_array_equal(rgb, plots.skill_colors(np.concatenate([unit, np.zeros((1, 2))])))
    z4 = np.random.default_rng(1).uniform(-1, 1, (20, 4))
    assert len(np.unique(np.round(plots.skill_colors(z4), 3), axis=0)) == 20


# ---------------------------------------------------------------------------------------------------------------
# 3: population density


def panel(rng, epoch, m, d, n_traj=5):
    means = rng.uniform(-0.7, 0.7, (m, d))
    stds = rng.uniform(0.1, 0.4, (m, d))
    weights = rng.uniform(0.5, 2.0, m)
    psi = np.cumsum(rng.normal(0, 0.03, (n_traj, 25, d)), axis=1) if n_traj else None
    return plots.DensityPanel(epoch=epoch, env_steps=epoch * 4800, means=means, stds=stds, weights=weights, psi=psi)


@pytest.mark.parametrize("d", [2, 4])
def test_population_density(tmp_path, rng, d):
    panels = [panel(rng, e, m, d) for e, m in ((0, 1), (100, 3), (200, 2), (300, 3))]
    assert_picture(plots.population_density(panels, tmp_path / f"pz{d}.png", title="P_z"))


def test_population_density_empty_and_no_trajectories(tmp_path, rng):
    empty = plots.DensityPanel(0, 0, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), None)
    assert_picture(plots.population_density([empty], tmp_path / "empty.png"))
    assert_picture(plots.population_density([empty, panel(rng, 5, 3, 2, n_traj=0)], tmp_path / "mixed.png"))
    assert_picture(plots.population_density([panel(rng, e, 2, 3) for e in range(5)], tmp_path / "five.png"))


def test_mixture_density_is_the_normalised_marginal():
    g = np.linspace(-4, 4, 401)
    gx, gy = np.meshgrid(g, g)
    means = np.array([[0.3, -0.2, 5.0, 1.0], [-0.5, 0.4, -3.0, 0.0]])
    stds = np.array([[0.3, 0.2, 0.1, 2.0], [0.25, 0.3, 9.0, 0.1]])
    p = plots.mixture_density(gx, gy, means, stds, np.array([3.0, 1.0]))
    assert p.sum() * (g[1] - g[0]) ** 2 == pytest.approx(1.0, abs=1e-3)
    # The value at a point is the weighted sum of the 2-D marginal Gaussians (dims 2, 3 play no part).
    x, y = 0.1, 0.05
    def n2(mu, sd):
        return np.exp(-0.5 * (((x - mu[0]) / sd[0]) ** 2 + ((y - mu[1]) / sd[1]) ** 2)) / (2 * np.pi * sd[0] * sd[1])
    want = 0.75 * n2(means[0], stds[0]) + 0.25 * n2(means[1], stds[1])
    assert plots.mixture_density(x, y, means, stds, [3.0, 1.0]) == pytest.approx(want)
    assert plots.mixture_density(gx, gy, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)).max() == 0.0


# ---------------------------------------------------------------------------------------------------------------
# 4: regret and entropy


def test_regret_entropy_with_nans(tmp_path, rng):
    steps = np.arange(50) * 48_000
    regret = np.abs(rng.normal(1, 0.3, 50))
    entropy = rng.normal(0, 0.2, 50)
    regret[::3] = np.nan
    entropy[1::4] = np.nan
    assert_picture(plots.regret_entropy(steps, regret, entropy, tmp_path / "re.png"))
    # A quantity never computed: its panel says so; unsorted steps are fine.
    order = rng.permutation(50)
    assert_picture(plots.regret_entropy(steps[order], regret[order], np.full(50, np.nan), tmp_path / "re2.png",
                                        title="x"))


def test_regret_entropy_draws_the_regret_spread_as_a_band(tmp_path, rng):
    steps = np.arange(20) * 48_000
    regret, entropy = rng.normal(0, 0.1, 20), rng.normal(2, 0.1, 20)
    plain = plots.regret_entropy(steps, regret, entropy, tmp_path / "plain.png")
    spread = np.full(20, 0.5)
    spread[::4] = np.nan
    banded = plots.regret_entropy(steps, regret, entropy, tmp_path / "band.png", regret_std=spread)
    assert_picture(banded)
    assert banded.read_bytes() != plain.read_bytes()
    with pytest.raises(ValueError, match="regret_std must have the shape"):
        plots.regret_entropy(steps, regret, entropy, tmp_path / "bad.png", regret_std=np.ones(3))


# ---------------------------------------------------------------------------------------------------------------
# 5: zero-shot goals


@pytest.mark.parametrize("env", MAZES)
def test_zero_shot_goals_real_goal_list(tmp_path, rng, env):
    goals = zero_shot_goals(env)
    geometry = maze_geometry(env)
    assert not geometry.in_wall(goals).any()  # every goal lies in a free cell of the frame we draw in
    g = len(goals)
    frac = np.linspace(0, 1, 31)[None, :, None]
    xy = geometry.start_xy + (goals - geometry.start_xy)[:, None] * frac * rng.uniform(0.5, 1.0, (g, 1, 1))
    thr = 0.25 if env == "pointmaze-large" else 1.0
    success = np.linalg.norm(xy[:, -1] - goals, axis=1) < thr
    success[:3] = True
    xy[0, 20:] = np.nan  # early stop
    assert_picture(plots.zero_shot_goals(env, goals, xy, success, tmp_path / "zs.png", threshold=thr))


def test_zero_shot_goals_ant_and_antmaze_units(tmp_path, rng):
    goals = rng.uniform(-10, 10, (6, 2))
    xy = goals[:, None] * np.linspace(0, 1, 21)[None, :, None]
    success = np.array([1, 0, 1, 0, 0, 1])  # 0/1 ints are accepted as booleans
    assert_picture(plots.zero_shot_goals("ant", goals, xy, success, tmp_path / "ant.png", threshold=1.0))
    goals = zero_shot_goals("pointmaze-large")[:5]
    xy = np.broadcast_to(maze_geometry("pointmaze-large").start_xy, (5, 3, 2))
    assert_picture(plots.zero_shot_goals("pointmaze-large", goals, xy, np.zeros(5, bool), tmp_path / "pm.png",
                                         threshold=0.25, antmaze_units=True))


# ---------------------------------------------------------------------------------------------------------------
# Bad input


def test_bad_input_trajectories(tmp_path, rng):
    xy = walk("antmaze-large", 4, 10, rng)
    z = rng.uniform(-1, 1, (4, 2))
    p = tmp_path / "x.png"
    with pytest.raises(ValueError, match=r"xy must have shape \[N, T\+1, 2\]"):
        plots.maze_trajectories("antmaze-large", xy[..., :1], z, p)
    with pytest.raises(ValueError, match=r"xy must have shape \[N, T\+1, 2\]"):
        plots.maze_trajectories("antmaze-large", xy[0], z, p)
    with pytest.raises(ValueError, match="skills has 3 rows but xy has 4 trajectories"):
        plots.maze_trajectories("antmaze-large", xy, z[:3], p)
    with pytest.raises(ValueError, match=r"skills must have shape \[N, d\]"):
        plots.maze_trajectories("antmaze-large", xy, z[:, 0], p)
    with pytest.raises(ValueError, match="unknown env 'maze'"):
        plots.maze_trajectories("maze", xy, z, p)
    with pytest.raises(ValueError, match="must end in .png"):
        plots.maze_trajectories("antmaze-large", xy, z, tmp_path / "x.pdf")
    bad = xy.copy()
    bad[1, 3, 0] = np.inf
    with pytest.raises(ValueError, match="xy has 1 infinite"):
        plots.maze_trajectories("antmaze-large", bad, z, p)
    bad[1, 3, 0], bad[2, 0, 1] = 0.0, np.nan
    with pytest.raises(ValueError, match="first point of every trajectory must be finite"):
        plots.maze_trajectories("antmaze-large", bad, z, p)
    z_bad = z.copy()
    z_bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="skills has 1 non-finite"):
        plots.maze_trajectories("antmaze-large", xy, z_bad, p)
    with pytest.raises(ValueError, match="at least one trajectory"):
        plots.maze_trajectories("antmaze-large", np.zeros((0, 5, 2)), np.zeros((0, 2)), p)
    with pytest.raises(ValueError, match=r"psi must have shape \[N, T\+1, k\]"):
        plots.representation_trajectories(xy[0], z, p)
    with pytest.raises(ValueError, match="skills has 4 rows but psi has 2 trajectories"):
        plots.representation_trajectories(xy[:2], z, p)
    assert not p.exists()


def test_bad_input_density(tmp_path, rng):
    p = tmp_path / "x.png"
    ok = panel(rng, 0, 2, 3)
    cases = [
        (dict(stds=ok.stds[:, :2]), "stds must have the shape of means"),
        (dict(weights=np.ones(3)), r"weights must have shape \[M\] = \(2,\)"),
        (dict(weights=np.array([1.0, -1.0])), "weights must be >= 0"),
        (dict(weights=np.zeros(2)), "positive sum"),
        (dict(stds=np.zeros((2, 3))), "stds must be > 0"),
        (dict(means=ok.means[0]), r"means must have shape \[M, d\]"),
        (dict(psi=ok.psi[..., :2]), r"psi must have shape \[N, T\+1, d\] with d=3"),
        (dict(means=ok.means[:, :1], stds=ok.stds[:, :1], psi=None), "at least 2 dims"),
    ]
    for change, message in cases:
        fields = dict(epoch=0, env_steps=0, means=ok.means, stds=ok.stds, weights=ok.weights, psi=ok.psi)
        fields.update(change)
        with pytest.raises(ValueError, match=message):
            plots.population_density([ok, plots.DensityPanel(**fields)], p)
    with pytest.raises(ValueError, match="at least one DensityPanel"):
        plots.population_density([], p)
    with pytest.raises(ValueError, match="must be a DensityPanel"):
        plots.population_density([{"epoch": 0}], p)
    assert not p.exists()


def test_bad_input_curves_and_goals(tmp_path, rng):
    p = tmp_path / "x.png"
    with pytest.raises(ValueError, match=r"regret must have the shape of env_steps \(5,\)"):
        plots.regret_entropy(np.arange(5), np.ones(4), np.ones(5), p)
    with pytest.raises(ValueError, match="env_steps has 1 non-finite"):
        plots.regret_entropy(np.array([0, 1, np.nan]), np.ones(3), np.ones(3), p)
    with pytest.raises(ValueError, match="env_steps must be 1-D"):
        plots.regret_entropy(np.ones((2, 2)), np.ones((2, 2)), np.ones((2, 2)), p)
    goals = zero_shot_goals("antmaze-medium")
    xy = np.zeros((len(goals), 5, 2))
    ok = np.ones(len(goals), bool)
    with pytest.raises(ValueError, match=r"goals must have shape \[G, 2\]"):
        plots.zero_shot_goals("antmaze-medium", goals[:, :1], xy, ok, p, threshold=1.0)
    with pytest.raises(ValueError, match="xy has 25 trajectories but there are 26 goals"):
        plots.zero_shot_goals("antmaze-medium", goals, xy[1:], ok, p, threshold=1.0)
    with pytest.raises(ValueError, match=r"success must have shape \[G\] = \(26,\)"):
        plots.zero_shot_goals("antmaze-medium", goals, xy, ok[1:], p, threshold=1.0)
    with pytest.raises(ValueError, match="success must be boolean"):
        plots.zero_shot_goals("antmaze-medium", goals, xy, ok * 0.5, p, threshold=1.0)
    with pytest.raises(ValueError, match="threshold must be a positive number"):
        plots.zero_shot_goals("antmaze-medium", goals, xy, ok, p, threshold=0.0)
    with pytest.raises(ValueError, match="unknown env"):
        plots.zero_shot_goals("antmaze-huge", goals, xy, ok, p, threshold=1.0)
    assert not p.exists()


# ---------------------------------------------------------------------------------------------------------------
# Files, threads, imports


def test_file_mode_follows_umask(tmp_path, rng):
    mask = os.umask(0)
    os.umask(mask)
    out = plots.regret_entropy(np.arange(3), np.ones(3), np.ones(3), tmp_path / "m.png")
    assert out.stat().st_mode & 0o777 == 0o666 & ~mask


def test_threads_draw_at_once(tmp_path, rng):
    xy = walk("antmaze-large", 8, 30, rng)
    z = rng.uniform(-1, 1, (8, 2))
    names = [tmp_path / f"t{i}.png" for i in range(4)]
    with ThreadPoolExecutor(4) as pool:
        outs = list(pool.map(lambda p: plots.maze_trajectories("antmaze-large", xy, z, p), names))
    assert outs == names
    assert len({p.read_bytes() for p in names}) == 1  # identical pictures: no shared state between threads


def test_import_is_light():
    code = (
        "import sys, numpy as np\n"
        "import rsd.viz.plots as p\n"
        "assert 'torch' not in sys.modules, 'import rsd.viz.plots imported torch'\n"
        "import tempfile, pathlib\n"
        "d = pathlib.Path(tempfile.mkdtemp())\n"
        "xy = np.zeros((2, 3, 2)); z = np.eye(2)\n"
        "p.maze_trajectories('antmaze-medium', xy, z, d / 'a.png')\n"
        "p.regret_entropy(np.arange(3), np.ones(3), np.ones(3), d / 'b.png')\n"
        "assert 'torch' not in sys.modules, 'drawing imported torch'\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'rsd.viz.plots must not use pyplot'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_kitchen_tasks_picture(tmp_path):
    steps = np.array([100_000, 200_000, 300_000])
    done = np.array([[1, 0, 0, 0, 0, 0, 0], [1, 1, 0, 0, 1, 0, 0], [1, 1, 1, 0, 1, 0, 1]], bool)
    names = [f"task {i}" for i in range(7)]
    assert_picture(plots.kitchen_tasks(steps, done, names, tmp_path / "k.png", counted=6))
    with pytest.raises(ValueError, match=r"completed must have shape \[E, K\]"):
        plots.kitchen_tasks(steps, done[:, :6], names, tmp_path / "bad.png")
