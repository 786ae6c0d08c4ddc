"""Deprecated: moved to :mod:`uavpath.world.gym_env` (see docs/architecture.md)."""

from uavpath._moved import alias

alias(__name__, "uavpath.world.gym_env")
