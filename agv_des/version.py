"""The one version helper: what every run log, report and sweep row records."""

from __future__ import annotations

import importlib.metadata

__all__ = ["package_version"]


def package_version() -> str:
    """The installed version of agv-des (``"0+unknown"`` when running from a bare source tree).

    >>> package_version() != ""
    True
    """
    try:
        return importlib.metadata.version("agv-des")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"
