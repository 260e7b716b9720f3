"""The one version helper: what every run log, report and sweep row records.

The version is the installed package's (``pyproject.toml``) with a local label naming the
code itself: ``0.1.0+src.<12 hex digits>``, the start of a SHA-256 over the Python sources
of ``agv_des``, ``planner``, ``networks`` and ``reports`` (their paths and bytes, in path
order). A sweep resumes a run only when the version it recorded is this one
(:mod:`agv_des.sweep.store`), so after any change to the code its runs are made again. The
package version alone never changed while the answers did (it stayed 0.1.0 through every
session's model changes), and a resumed sweep would have mixed runs of old code with new.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import pathlib

__all__ = ["package_version", "source_digest"]

#: the packages whose code decides a run's answers and its report
PACKAGES = ("agv_des", "planner", "networks", "reports")


@functools.cache
def source_digest() -> str:
    """12 hex digits of a SHA-256 over the four packages' ``.py`` files (module docstring).

    >>> len(source_digest()) == 12 and int(source_digest(), 16) >= 0
    True
    """
    root = pathlib.Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for name in PACKAGES:
        for path in sorted((root / name).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode("utf-8") + b"\0")
            h.update(path.read_bytes() + b"\0")
    return h.hexdigest()[:12]


@functools.cache
def package_version() -> str:
    """The installed version of agv-des with the code's digest as its local label
    (``"0+src.<digest>"`` when running from a bare source tree).

    >>> "+src." in package_version()
    True
    """
    try:
        base = importlib.metadata.version("agv-des")
    except importlib.metadata.PackageNotFoundError:
        base = "0"
    return f"{base}+src.{source_digest()}"
