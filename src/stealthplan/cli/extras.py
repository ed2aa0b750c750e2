"""Optional dependencies: ``[cluster]`` (Dask) and ``[jsbsim]`` (JSBSim), checked before use."""

from __future__ import annotations

import importlib.util

from ..errors import MissingExtraError

#: extra -> the importable module it brings
EXTRAS = {"cluster": "distributed", "jsbsim": "jsbsim"}


def require_extra(extra: str, option: str) -> None:
    """Raise :class:`MissingExtraError` (exit 2) if ``extra``'s module cannot be imported."""
    module = EXTRAS[extra]
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a module set to None in sys.modules, or broken
        found = False
    if not found:
        raise MissingExtraError(option, extra, module)
