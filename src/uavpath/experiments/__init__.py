"""Experiments: training and evaluation runs, run folders and checkpoints, benchmarks,
statistics, the paper's numbers, reports and plots. Built on :mod:`uavpath.agents` and
:mod:`uavpath.world`."""
