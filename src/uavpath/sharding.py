"""Deprecated: moved to :mod:`uavpath.world.sharding` (see docs/architecture.md)."""

from uavpath._moved import alias

alias(__name__, "uavpath.world.sharding")
