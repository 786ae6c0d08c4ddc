"""Deprecated: moved to :mod:`uavpath.world.scenario` (see docs/architecture.md)."""

from uavpath._moved import alias

alias(__name__, "uavpath.world.scenario")
