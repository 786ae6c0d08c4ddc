"""Old import paths of 0.1, kept for one release: each is the moved module itself."""

from __future__ import annotations

import importlib
import sys
import warnings


def alias(old: str, new: str) -> None:
    """Make module ``old`` the module ``new``, with a DeprecationWarning naming both."""
    warnings.warn(
        f"{old} moved to {new} in uavpath 0.2; the old path goes in 0.3",
        DeprecationWarning,
        stacklevel=3,
    )
    sys.modules[old] = importlib.import_module(new)
