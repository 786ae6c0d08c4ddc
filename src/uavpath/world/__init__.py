"""The world: the functional core (:mod:`~uavpath.world.env`), its geometry, LIDAR,
scenarios, Gymnasium faces, rendering and CPU helpers. Imports nothing of
:mod:`uavpath.agents` or :mod:`uavpath.experiments`."""
