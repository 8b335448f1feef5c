"""The ant maze model really has D4RL's physics (read back from the compiled MjModel), the rest unchanged."""

import mujoco
import numpy as np
import pytest

from rsd.envs import make_env
from rsd.envs.antmaze import GYMNASIUM_ANT_XML


@pytest.fixture(scope="module")
def gym_ant():
    return mujoco.MjModel.from_xml_path(GYMNASIUM_ANT_XML)


@pytest.fixture(scope="module", params=["antmaze-medium", "antmaze-large"])
def antmaze(request):
    env = make_env(request.param).unwrapped
    yield env
    env.close()


def test_d4rl_option_values(antmaze):
    model = antmaze.model
    assert model.opt.timestep == 0.02
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert antmaze.frame_skip == 5
    assert antmaze.dt == pytest.approx(0.1)


def test_d4rl_motors(antmaze):
    model = antmaze.model
    assert model.nu == 8
    np.testing.assert_array_equal(model.actuator_gear[:, 0], 1.0)
    np.testing.assert_array_equal(model.actuator_gear[:, 1:], 0.0)
    np.testing.assert_array_equal(model.actuator_ctrlrange, np.tile([-30.0, 30.0], (8, 1)))
    assert np.all(model.actuator_ctrllimited == 1)
    # Our action 1 is D4RL's NormalizedBoxEnv's: the top of the ctrl range.
    np.testing.assert_array_equal(antmaze.controls(np.array([1.0, -1.0, 0.5, 2.0, 0, 0, 0, 0])),
                                  [30.0, -30.0, 15.0, 30.0, 0, 0, 0, 0])


def test_d4rl_contacts_on_every_geom_walls_included(antmaze):
    model = antmaze.model
    assert sum(model.geom(k).name.startswith("block_") for k in range(model.ngeom)) > 0
    np.testing.assert_allclose(model.geom_solref, np.tile([0.02, 1.0], (model.ngeom, 1)))
    np.testing.assert_allclose(model.geom_solimp, np.tile([0.8, 0.8, 0.01, 0.5, 2.0], (model.ngeom, 1)))


def test_rest_of_the_ant_is_gymnasiums(antmaze, gym_ant):
    model = antmaze.model
    ant_bodies = range(1, gym_ant.nbody)  # the world body holds the walls
    for field in ("body_mass", "body_inertia", "body_pos"):
        np.testing.assert_allclose(getattr(model, field)[list(ant_bodies)], getattr(gym_ant, field)[1:],
                                   err_msg=field)
    for field in ("jnt_range", "jnt_axis", "dof_armature", "dof_damping", "qpos0"):
        np.testing.assert_allclose(getattr(model, field), getattr(gym_ant, field), err_msg=field)
    ant_geoms = [k for k in range(model.ngeom) if model.geom_bodyid[k] > 0]
    gym_geoms = [k for k in range(gym_ant.ngeom) if gym_ant.geom_bodyid[k] > 0]
    for field in ("geom_friction", "geom_size", "geom_margin", "geom_condim", "geom_contype", "geom_conaffinity"):
        np.testing.assert_allclose(getattr(model, field)[ant_geoms], getattr(gym_ant, field)[gym_geoms],
                                   err_msg=field)


def test_open_floor_ant_is_gymnasiums_model(gym_ant):
    env = make_env("ant").unwrapped
    model = env.model
    assert model.opt.timestep == 0.01 and env.frame_skip == 5
    np.testing.assert_array_equal(model.actuator_gear, gym_ant.actuator_gear)
    np.testing.assert_array_equal(model.actuator_ctrlrange, gym_ant.actuator_ctrlrange)
    np.testing.assert_array_equal(model.geom_solref, gym_ant.geom_solref)
    np.testing.assert_array_equal(model.geom_solimp, gym_ant.geom_solimp)


def test_point_model_is_d4rl_maze2d():
    """Gymnasium-Robotics' point model already is D4RL's (docs/reference.md §1.3): we use it unedited."""
    env = make_env("pointmaze-large").unwrapped
    model = env.model
    assert model.opt.timestep == 0.01 and env.frame_skip == 1
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(model.actuator_gear[:, 0], 100.0)
    np.testing.assert_array_equal(model.actuator_ctrlrange, [[-1.0, 1.0], [-1.0, 1.0]])
    np.testing.assert_array_equal(model.dof_damping, [1.0, 1.0])
    ball = [k for k in range(model.ngeom) if model.geom_bodyid[k] > 0]
    np.testing.assert_allclose(model.geom_size[ball, 0], 0.1)
    assert env.qvel_limit == 5.0
