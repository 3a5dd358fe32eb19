"""Argument checks the Python side makes before the Rust core sees a value."""

from __future__ import annotations

import os
from typing import Any

#: Seeds are unsigned 64-bit integers in the Rust core.
MAX_SEED = 2**64 - 1


def check_realism(realism: str | None) -> str | None:
    """A realism preset name (``"ideal"``, ``"px4-like"``, ``"harsh"``, as
    ``--realism``) or None (the config's, else ideal). The Rust core checks
    the name, so an unknown one raises its ``ValueError``."""
    if realism is not None and not isinstance(realism, str):
        raise TypeError(f"invalid realism: {realism!r} is not a preset name")
    return realism


def check_seed(seed: Any, what: str = "seed") -> int | None:
    """A seed: None or an int in [0, 2**64 - 1] (numpy ints accepted)."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not hasattr(seed, "__index__"):
        raise TypeError(f"invalid {what}: {seed!r} is not an integer")
    value = int(seed)
    if not 0 <= value <= MAX_SEED:
        raise ValueError(f"invalid {what}: {value} is outside [0, 2**64 - 1]")
    return value


def check_layout(layout: Any) -> int | None:
    """An observation layout: None (the config's) or an int; the Rust core
    names a version it does not know. Ints outside the core's u32 are
    refused here, as a ValueError like the core's, not pyo3's
    OverflowError."""
    if layout is None:
        return None
    if isinstance(layout, bool) or not hasattr(layout, "__index__"):
        raise TypeError(f"invalid observation_layout: {layout!r} is not an integer")
    value = int(layout)
    if not 0 <= value < 2**32:
        raise ValueError(f"invalid observation_layout: {value} is not a layout version")
    return value


def path_or_none(p: Any, what: str) -> str | None:
    """A file argument as a string (None stays None)."""
    if p is None:
        return None
    if not isinstance(p, (str, os.PathLike)):
        raise TypeError(f"invalid {what}: {p!r} is not a path")
    return os.fspath(p)


def number(x: Any, what: str) -> float:
    """A real number argument (density, scale)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)) and not hasattr(x, "__float__"):
        raise TypeError(f"invalid {what}: {x!r} is not a number")
    return float(x)
