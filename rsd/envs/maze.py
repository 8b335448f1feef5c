"""Maze maps and their geometry in the D4RL frame: walls, free cells, drawing, zero-shot goals.

Every coordinate here is in the frame of the D4RL environment the paper used (docs/reference.md §1.2-1.3), which is also
the frame of ``info["xy"]`` and of the first two observation entries of our envs:

* antmaze (``antmaze-medium``, ``antmaze-large``): cell ``(row i, col j)`` has centre ``(4j − 4, 4i − 4)``;
  the ant starts around ``(0, 0)``, the centre of cell ``(1, 1)``.
* maze2d (``pointmaze-large``): cell ``(row i, col j)`` has centre ``(i − 0.2, j − 0.2)`` in qpos units, i.e.
  ``q0`` runs along the map's rows and ``q1`` along its columns (a transpose of the antmaze picture).

The reference code draws and scores maze2d in "antmaze units" ``x = 4·q1 − 3.2``, ``y = 4·q0 − 3.2``
(:func:`pointmaze_to_antmaze`); its zero-shot goals for maze2d are antmaze-frame goals mapped back with
:func:`antmaze_to_pointmaze` (docs/reference.md §8.2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes

Grid = tuple[tuple[int, ...], ...]

# D4RL `HARDEST_MAZE_TEST` (antmaze-large) == maze2d `LARGE_MAZE`; row 0 is the top row; 1 = wall.
LARGE_MAZE: Grid = (
    (1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1),
    (1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1),
    (1, 0, 1, 1, 0, 1, 0, 1, 0, 1, 0, 1),
    (1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1),
    (1, 0, 1, 1, 1, 1, 0, 1, 1, 1, 0, 1),
    (1, 0, 0, 1, 0, 1, 0, 0, 0, 0, 0, 1),
    (1, 1, 0, 1, 0, 1, 0, 1, 0, 1, 1, 1),
    (1, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1),
    (1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1),
)

# D4RL `BIG_MAZE_TEST` (antmaze-medium).
MEDIUM_MAZE: Grid = (
    (1, 1, 1, 1, 1, 1, 1, 1),
    (1, 0, 0, 1, 1, 0, 0, 1),
    (1, 0, 0, 1, 0, 0, 0, 1),
    (1, 1, 0, 0, 0, 1, 1, 1),
    (1, 0, 0, 1, 0, 0, 0, 1),
    (1, 0, 1, 0, 0, 1, 0, 1),
    (1, 0, 0, 0, 1, 0, 0, 1),
    (1, 1, 1, 1, 1, 1, 1, 1),
)

ANTMAZE_CELL_SIZE = 4.0
START_CELL = (1, 1)


@dataclass(frozen=True)
class MazeGeometry:
    """A maze map placed in its D4RL frame.

    ``cell_centre(i, j)`` is ``origin + cell_size · (j, i)`` for antmaze (x along columns) and
    ``origin + cell_size · (i, j)`` for maze2d (``transposed``: x along rows).
    """

    name: str
    grid: Grid
    cell_size: float
    origin: tuple[float, float]
    transposed: bool
    goal_cell: tuple[int, int]
    start_cell: tuple[int, int] = START_CELL

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the map."""
        return len(self.grid), len(self.grid[0])

    def is_wall(self, i: int, j: int) -> bool:
        return bool(self.grid[i][j] == 1)

    @property
    def free_cells(self) -> NDArray[np.int64]:
        """(i, j) of every free cell, in row-major order: shape [N, 2]."""
        return np.argwhere(np.asarray(self.grid) == 0).astype(np.int64)

    @property
    def wall_cells(self) -> NDArray[np.int64]:
        """(i, j) of every wall cell, in row-major order: shape [K, 2]."""
        return np.argwhere(np.asarray(self.grid) == 1).astype(np.int64)

    def cell_centres(self, cells: ArrayLike) -> NDArray[np.float64]:
        """D4RL-frame centres of cells given as (i, j) rows: shape [N, 2]."""
        ij = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        xy = ij if self.transposed else ij[:, ::-1]
        return np.asarray(self.origin) + self.cell_size * xy

    def cell_centre(self, i: int, j: int) -> NDArray[np.float64]:
        centre: NDArray[np.float64] = self.cell_centres([(i, j)])[0]
        return centre

    def cells_of(self, xy: ArrayLike) -> NDArray[np.int64]:
        """The (i, j) cell containing each D4RL-frame point: shape [N, 2] (may lie outside the map)."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        # Cell (0, 0) spans origin ± cell_size/2 on both axes.
        k: NDArray[np.int64] = np.floor((p - np.asarray(self.origin)) / self.cell_size + 0.5).astype(np.int64)
        return k if self.transposed else k[:, ::-1]

    def in_wall(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point lies inside a wall cell (or outside the map)."""
        ij = self.cells_of(xy)
        rows, cols = self.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < rows) & (ij[:, 1] >= 0) & (ij[:, 1] < cols)
        grid = np.asarray(self.grid)
        wall = np.ones(len(ij), dtype=bool)
        wall[inside] = grid[ij[inside, 0], ij[inside, 1]] == 1
        return wall

    def rectangles(self, cells: ArrayLike) -> NDArray[np.float64]:
        """Axis-aligned boxes ``(xmin, ymin, xmax, ymax)`` of the given cells: shape [N, 4]."""
        c = self.cell_centres(cells)
        h = self.cell_size / 2
        return np.concatenate([c - h, c + h], axis=1)

    @property
    def walls(self) -> NDArray[np.float64]:
        """Wall rectangles ``(xmin, ymin, xmax, ymax)`` in the D4RL frame: shape [K, 4]."""
        return self.rectangles(self.wall_cells)

    @property
    def free_rectangles(self) -> NDArray[np.float64]:
        """Free-cell rectangles ``(xmin, ymin, xmax, ymax)`` in the D4RL frame: shape [N, 4]."""
        return self.rectangles(self.free_cells)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the whole map, walls included."""
        r = self.walls
        return float(r[:, 0].min()), float(r[:, 2].max()), float(r[:, 1].min()), float(r[:, 3].max())

    @property
    def start_xy(self) -> NDArray[np.float64]:
        return self.cell_centre(*self.start_cell)

    def free_points(self, margin: float, spacing: float) -> NDArray[np.float64]:
        """A regular grid of points (``spacing`` apart) over the free space, kept ``margin`` away from walls.

        Used to reason about what an agent of radius ``margin`` can reach (e.g. coverage ceilings).
        """
        xmin, xmax, ymin, ymax = self.extent
        xs = np.arange(xmin + spacing / 2, xmax, spacing)
        ys = np.arange(ymin + spacing / 2, ymax, spacing)
        pts = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        keep = ~self.in_wall(pts)
        for dx, dy in ((margin, 0.0), (-margin, 0.0), (0.0, margin), (0.0, -margin),
                       (margin, margin), (margin, -margin), (-margin, margin), (-margin, -margin)):
            keep &= ~self.in_wall(pts + np.array([dx, dy]))
        return pts[keep]

    def draw(self, ax: Axes, *, antmaze_units: bool = False, **patch_kwargs: Any) -> Axes:
        """Draw the walls top-down on a matplotlib ``ax`` (x to the right, y up), in this frame.

        With ``antmaze_units=True`` a maze2d map is drawn in the reference code's antmaze units
        (:func:`pointmaze_to_antmaze`), so that it looks like the antmaze picture.
        """
        from matplotlib.patches import Rectangle

        geometry = self.in_antmaze_units() if antmaze_units else self
        style: dict[str, Any] = {"facecolor": "0.35", "edgecolor": "none", "zorder": 0}
        style.update(patch_kwargs)
        for xmin, ymin, xmax, ymax in geometry.walls:
            ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, **style))
        x0, x1, y0, y1 = geometry.extent
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        return ax

    def in_antmaze_units(self) -> MazeGeometry:
        """The same map in the antmaze frame (identity for antmaze maps)."""
        if not self.transposed:
            return self
        return MazeGeometry(
            name=self.name,
            grid=self.grid,
            cell_size=ANTMAZE_CELL_SIZE,
            origin=(-4.0, -4.0),
            transposed=False,
            goal_cell=self.goal_cell,
            start_cell=self.start_cell,
        )


ANTMAZE_LARGE = MazeGeometry("antmaze-large", LARGE_MAZE, ANTMAZE_CELL_SIZE, (-4.0, -4.0), False, (7, 9))
ANTMAZE_MEDIUM = MazeGeometry("antmaze-medium", MEDIUM_MAZE, ANTMAZE_CELL_SIZE, (-4.0, -4.0), False, (6, 6))
POINTMAZE_LARGE = MazeGeometry("pointmaze-large", LARGE_MAZE, 1.0, (-0.2, -0.2), True, (7, 9))

MAZES: dict[str, MazeGeometry] = {g.name: g for g in (POINTMAZE_LARGE, ANTMAZE_MEDIUM, ANTMAZE_LARGE)}


def maze_geometry(name: str) -> MazeGeometry:
    """The geometry of a maze env by name (``pointmaze-large``, ``antmaze-medium``, ``antmaze-large``)."""
    try:
        return MAZES[name]
    except KeyError:
        raise ValueError(f"{name!r} is not a maze env; mazes are: {', '.join(sorted(MAZES))}") from None


def draw(ax: Axes, name: str, *, antmaze_units: bool = False, **patch_kwargs: Any) -> Axes:
    """Draw the walls of maze ``name`` on ``ax`` in the D4RL frame (see :meth:`MazeGeometry.draw`)."""
    return maze_geometry(name).draw(ax, antmaze_units=antmaze_units, **patch_kwargs)


def pointmaze_to_antmaze(q: ArrayLike) -> NDArray[np.float64]:
    """maze2d qpos ``(q0, q1)`` → the reference code's antmaze drawing units ``(4·q1 − 3.2, 4·q0 − 3.2)``."""
    q = np.asarray(q, dtype=np.float64)
    return np.stack([4.0 * q[..., 1] - 3.2, 4.0 * q[..., 0] - 3.2], axis=-1)


def antmaze_to_pointmaze(xy: ArrayLike) -> NDArray[np.float64]:
    """Antmaze drawing units ``(x, y)`` → maze2d qpos ``((y + 3.2)/4, (x + 3.2)/4)`` (docs/reference.md §8.2)."""
    p = np.asarray(xy, dtype=np.float64)
    return np.stack([(p[..., 1] + 3.2) / 4.0, (p[..., 0] + 3.2) / 4.0], axis=-1)


def zero_shot_goals(name: str, seed: int = 0) -> NDArray[np.float64]:
    """The fixed zero-shot goal list of a maze: one goal per free cell, in the env's D4RL frame.

    Goals are drawn in the antmaze frame as the cell centre plus ``U(0, 0.25·4)²`` (docs/reference.md §8.2, §15.9), free
    cells in row-major order, from ``numpy.random.default_rng(seed)``; for ``pointmaze-large`` the same
    antmaze-large goals are converted to qpos with :func:`antmaze_to_pointmaze`. Shape [N, 2]: 46 goals for
    the large maze, 26 for the medium one.
    """
    geometry = maze_geometry(name)
    ant_frame = geometry.in_antmaze_units()
    cells = ant_frame.free_cells
    rng = np.random.default_rng(seed)
    goals = ant_frame.cell_centres(cells) + rng.uniform(0.0, 0.25 * ANTMAZE_CELL_SIZE, size=(len(cells), 2))
    return antmaze_to_pointmaze(goals) if geometry.transposed else goals
