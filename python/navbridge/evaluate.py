"""The evaluation harness (``navbridge eval``) from Python."""

from __future__ import annotations

import json
import os
from typing import Any, Sequence

import numpy as np

from . import _navbridge
from ._checks import check_realism, check_seed, number, path_or_none
from .policy import Policy

#: What ``evaluate`` accepts as the controller.
ControllerLike = Any


def controller_spec(controller: ControllerLike) -> dict[str, Any] | None:
    """The Rust controller a value names, as the core's JSON spec, or None
    for a Python callable: None or "bundled" (the bundled FRSVG(0)),
    "reactive", "bug", "mapper", "mapper-loop", a :class:`navbridge.Policy`, or a
    policy file path."""
    if controller is None or controller == "bundled":
        return {"kind": "bundled"}
    if controller in ("reactive", "bug", "mapper"):
        return {"kind": controller}
    if controller == "mapper-loop":
        return {"kind": "mapper_loop"}
    if isinstance(controller, Policy):
        if controller.is_bundled:
            return {"kind": "bundled"}
        return {"kind": "policy", "path": controller.path}
    if isinstance(controller, (str, os.PathLike)):
        return {"kind": "policy", "path": os.fspath(controller)}
    if callable(controller) or callable(getattr(controller, "act", None)):
        return None
    raise TypeError(
        f"invalid controller: {controller!r}: expected None, 'bundled', 'reactive', 'bug', 'mapper', 'mapper-loop', "
        "a navbridge.Policy, a policy file, or a callable obs -> action"
    )


def setup(
    envs: str | Sequence[str] = "I,II,III,IV",
    episodes: int = 100,
    seed: int = 0,
    realism: str | None = None,
    density: float = 1.0,
    scale: float = 1.0,
    scenario: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
    config: str | os.PathLike[str] | None = None,
    execution: str = "mean",
    threads: int | None = None,
) -> dict[str, Any]:
    """The evaluation's setup as the core reads it (``navbridge eval``'s flags)."""
    realism = check_realism(realism)
    if not isinstance(envs, str):
        envs = ",".join(envs)
    if scenario is None:
        files: list[str] = []
    elif isinstance(scenario, (str, os.PathLike)):
        files = [os.fspath(scenario)]
    else:
        files = [path_or_none(s, "scenario") or "" for s in scenario]
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"invalid episodes: {episodes!r} is not a positive integer")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"invalid threads: {threads!r} is not a positive integer")
    return {
        "envs": envs,
        "scenario": files,
        "episodes": episodes,
        "seed": check_seed(seed) or 0,
        "density": number(density, "density"),
        "scale": number(scale, "scale"),
        "config": path_or_none(config, "config"),
        "realism": realism,
        "execution": execution,
        "threads": threads,
    }


def evaluate(
    controller: ControllerLike = None,
    envs: str | Sequence[str] = "I,II,III,IV",
    episodes: int = 100,
    seed: int = 0,
    realism: str | None = None,
    density: float = 1.0,
    scale: float = 1.0,
    scenario: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
    config: str | os.PathLike[str] | None = None,
    execution: str | None = None,
    threads: int | None = None,
    name: str | None = None,
    efficiency: bool = False,
    governor: bool = False,
    escape: bool = False,
    guide: bool = False,
    known_buildings: bool = False,
    prior_offset: float = 0.0,
    prior_missing: float = 0.0,
) -> dict[str, Any]:
    """Scores a controller with ``navbridge eval``'s harness on its seeds and
    returns the same report as ``navbridge eval --json`` (as a dict).

    ``controller``: None / "bundled" (the bundled FRSVG(0)), "reactive", "bug",
    "mapper" (plans on a map of its own readings, docs/oracle.md),
    "mapper-loop" (the mapper braking through the vehicle's velocity loop), a
    :class:`navbridge.Policy` or a policy file (these run in Rust on all
    cores, or ``threads``), or any Python object that maps a float32
    observation of the config's layout (38 floats; 41 or 42 with
    ``observation_layout = 2`` or ``3`` in ``config``) to 3 actions: a
    callable, or an object with ``act(obs)``;
    its ``reset()`` and ``seed_episode(seed)`` are called before each
    episode if it has them. Python controllers fly one episode after another
    on one thread; the report names them ``name`` (default: the function's
    or class's name) with ``algo`` "python". ``execution`` ("mean" or
    "sample") defaults to the Policy's own, else "mean". ``efficiency=True``
    plans every mission with the oracle for the path efficiency, as
    ``navbridge eval`` does by default (off here: on the dense worlds the
    planning costs more than the flight; the report then equals
    ``navbridge eval --no-efficiency``). ``governor=True`` flies the
    controller under the speed governor, as ``navbridge eval --governor``
    (docs/deploy.md, "The speed governor"). ``escape=True`` hands the
    controller's 20 s stalls to the mapper braking through the loop, as
    ``navbridge eval --escape`` (docs/oracle.md, "The policy with the
    mapper's escape"; not with "mapper" or "mapper-loop").
    ``guide=True`` (with ``escape=True``) flies the controller towards the
    escape's planned path instead of straight at the goal, as ``navbridge
    eval --escape --guide``.
    ``known_buildings=True`` shows the controller each episode's buildings'
    footprints before it flies, as ``navbridge eval --known-buildings``
    (docs/prior-map.md; the mappers and the escape use them);
    ``prior_offset`` (m) and ``prior_missing`` (a chance per building) make
    that map wrong, as ``--prior-offset`` and ``--prior-missing``.
    """
    for flag, value in (
        ("governor", governor),
        ("escape", escape),
        ("guide", guide),
        ("known_buildings", known_buildings),
    ):
        if not isinstance(value, bool):
            raise ValueError(f"invalid {flag}: {value!r} is not True or False")
    if execution is None:
        execution = controller.execution if isinstance(controller, Policy) else "mean"
    spec = controller_spec(controller)
    s = json.dumps(
        setup(envs, episodes, seed, realism, density, scale, scenario, config, execution, threads)
        | {"efficiency": bool(efficiency), "governor": governor, "escape": escape,
           "guide": guide, "known_buildings": known_buildings,
           "prior_offset": number(prior_offset, "prior_offset"),
           "prior_missing": number(prior_missing, "prior_missing")}
    )
    if spec is not None:
        return json.loads(_navbridge.evaluate(json.dumps(spec), s))
    label = name or getattr(controller, "__name__", None) or type(controller).__name__
    return json.loads(_navbridge.evaluate_python(_Adapter(controller, label), label, s))


class _Adapter:
    """What the core calls for a Python controller: observation bytes in,
    the action checked and as 3 float32 bytes out."""

    def __init__(self, controller: Any, label: str) -> None:
        self._act = getattr(controller, "act", controller)
        self._label = label
        if hasattr(controller, "reset"):
            self.reset = controller.reset
        if hasattr(controller, "seed_episode"):
            self.seed_episode = controller.seed_episode

    def act(self, obs: bytearray) -> bytes:
        a = np.asarray(self._act(np.frombuffer(obs, np.float32)), dtype=np.float32)
        if a.shape != (3,):
            raise ValueError(
                f"invalid controller output: {self._label} returned shape {a.shape}; "
                "expected 3 floats (steer, throttle, climb)"
            )
        return a.tobytes()

