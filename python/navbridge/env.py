"""The Gymnasium environment: one navbridge episode at a time, stepped by
the Rust core (``navbridge._navbridge.Env``)."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _navbridge
from ._checks import check_layout, check_realism, check_seed, number, path_or_none

#: The registered ids, by built-in environment.
ENV_IDS = {k: f"navbridge/ENV-{k}-v0" for k in ("I", "II", "III", "IV")}


def observation_space(width: int = _navbridge.OBS_DIM) -> spaces.Box:
    """``Box(38,)`` float32, exactly the policy's input (src/observation.rs):
    35 ranges / range_max in [0, 1], the goal distance d / (d + scale) in
    [0, 1], its elevation / pi in [-0.5, 0.5] and its bearing relative to the
    heading / pi in [-1, 1]. With ``observation_layout = 2`` in the env's
    config, ``Box(41,)``: then the vehicle's velocity forward, right and up
    over the velocity scale, in [-2, 2]; with ``observation_layout = 3``,
    ``Box(42,)``: then the headroom below the operating ceiling over its
    scale, in [-1, 1]. The previous action, which our policies also take,
    is not in it: a policy keeps its own (``Policy.act``)."""
    widths = _navbridge.OBSERVATION_WIDTHS
    if width not in widths:
        raise ValueError(f"invalid observation width: {width} ({', '.join(map(str, widths))})")
    low = np.zeros(width, dtype=np.float32)
    high = np.ones(width, dtype=np.float32)
    low[36], high[36] = -0.5, 0.5
    low[37] = -1.0
    low[38:41], high[38:41] = -2.0, 2.0
    low[41:] = -1.0
    return spaces.Box(low, high, dtype=np.float32)


def action_space() -> spaces.Box:
    """``Box(-1, 1, (3,))`` float32: steering, throttle, climb (paper eq. 7)."""
    return spaces.Box(-1.0, 1.0, (_navbridge.ACT_DIM,), dtype=np.float32)


class NavbridgeEnv(gym.Env[np.ndarray, np.ndarray]):
    """One of the paper's worlds (ENV-I..IV) or a scenario file as a
    Gymnasium environment.

    ``reset(seed=s)`` flies the episode that ``navbridge eval`` flies with
    episode seed ``s`` (``navbridge.eval_episode_seed(eval_seed, row, index)``
    gives those); each ``reset()`` without a seed flies the next episode of a
    stream derived from the last seed (or from ``seed`` given here, else 0),
    so every run is reproducible. ``terminated`` is success or collision,
    ``truncated`` the time limit (300 steps by default). ``info`` holds
    ``outcome``, ``distance_to_goal_m``, ``episode_seed``, ``steps``,
    ``path_length_m`` and, after a step, ``reward_terms``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        env: str = "IV",
        realism: str | None = None,
        density: float = 1.0,
        scale: float = 1.0,
        scenario: str | os.PathLike[str] | None = None,
        config: str | os.PathLike[str] | None = None,
        seed: int | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 480),
        observation_layout: int | None = None,
    ) -> None:
        realism = check_realism(realism)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"invalid render_mode: {render_mode!r} (only 'rgb_array')")
        if not isinstance(env, str):
            raise TypeError(f"invalid env: {env!r} is not a string such as 'IV'")
        self._core = _navbridge.Env(
            env=env,
            scenario=path_or_none(scenario, "scenario"),
            density=number(density, "density"),
            scale=number(scale, "scale"),
            config=path_or_none(config, "config"),
            seed=check_seed(seed),
            realism=realism,
            observation_layout=check_layout(observation_layout),
        )
        self.observation_space = observation_space(self._core.observation_width)
        self.action_space = action_space()
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        #: Steps before the time limit truncates an episode.
        self.max_steps: int = self._core.max_steps

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seed = check_seed(seed)
        super().reset(seed=seed)
        obs, info = self._core.reset(seed)
        return np.frombuffer(obs, dtype=np.float32), _typed(info)

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.ascontiguousarray(action, dtype=np.float32)
        if a.shape != (3,):
            raise ValueError(
                f"invalid action: expected shape (3,) (steer, throttle, climb), got {a.shape}"
            )
        obs, reward, terminated, truncated, info = self._core.step(a)
        return np.frombuffer(obs, dtype=np.float32), reward, terminated, truncated, _typed(info)

    def render(self) -> np.ndarray | None:
        """The top view with the trajectory so far: (H, W, 3) uint8."""
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode; use render_mode='rgb_array'")
            return None
        width, height = self.render_size
        rgb = self._core.render(width, height)
        return np.frombuffer(rgb, dtype=np.uint8).reshape(height, width, 3)


def _typed(info: dict[str, Any]) -> dict[str, Any]:
    """The episode seed as numpy's uint64: seeds use all 64 bits, and
    Gymnasium's vector envs store a Python int in an int64 array."""
    info["episode_seed"] = np.uint64(info["episode_seed"])
    return info


def make_env(
    env: str = "IV",
    realism: str | None = None,
    density: float = 1.0,
    scale: float = 1.0,
    scenario: str | os.PathLike[str] | None = None,
    config: str | os.PathLike[str] | None = None,
    seed: int | None = None,
    render_mode: str | None = None,
    observation_layout: int | None = None,
) -> NavbridgeEnv:
    """A :class:`NavbridgeEnv` (unwrapped; ``gymnasium.make`` with the
    registered ids adds Gymnasium's usual checker wrappers).

    ``env`` is ``"I"``..``"IV"`` (ignored when ``scenario`` names a TOML file),
    ``density``/``scale`` the paper's Fig. 10/11 knobs, ``config`` a TOML file
    of environment constants (``--env-config``), ``seed`` the first unseeded
    reset's episode seed, ``observation_layout`` the config's
    ``observation_layout`` (1, 2 or 3; the config's, layout 1 by default,
    where None). The bundled policy reads layout 3:
    ``make_env("IV", observation_layout=Policy.bundled().observation_layout)``
    feeds it. Bad values raise ``ValueError`` (unknown
    environment, out-of-range knob, malformed file) or ``FileNotFoundError``.
    """
    return NavbridgeEnv(
        env=env,
        realism=realism,
        density=density,
        scale=scale,
        scenario=scenario,
        config=config,
        seed=seed,
        render_mode=render_mode,
        observation_layout=observation_layout,
    )
