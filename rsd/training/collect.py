"""The collector's former place: it lives in :mod:`rsd.envs.collect`, beside the envs, as the rollout layer that
training and evaluation share. Importing it from here keeps working."""

from rsd.envs.collect import *  # noqa: F401,F403
