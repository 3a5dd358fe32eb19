"""A frozen learned policy from Python, acting in the Rust core."""

from __future__ import annotations

import os

import numpy as np

from . import _navbridge
from ._checks import path_or_none


class Policy:
    """A learned policy (``NAME.safetensors`` + its ``NAME.json`` card, or the
    bundled FRSVG(0)). It keeps its recurrent (LSTM) state and its previous
    action, which is part of its input, from one ``act`` to the next until
    ``reset``; ``act`` takes the environment's observation as is: (38,) for
    a layout-1 policy (the bundled one), (41,) for layout 2, (42,) for
    layout 3 (``observation_width``); a policy also reads its own prefix of
    a newer layout's observation, as it does in ``fly``.
    ``execution`` is "mean" (tanh(mu), the default) or "sample" (noise
    seeded by ``seed_episode``), as ``navbridge eval --execution``.
    """

    def __init__(self, core: _navbridge.Policy) -> None:
        self._core = core

    @classmethod
    def load(cls, path: str | os.PathLike[str], execution: str = "mean") -> "Policy":
        """Loads a policy file; FileNotFoundError when it is missing,
        ValueError when card and weights are bad or disagree."""
        return cls(_navbridge.Policy.load(path_or_none(path, "path"), execution))

    @classmethod
    def bundled(cls, execution: str = "mean") -> "Policy":
        """The bundled FRSVG(0) (policies/frsvg0.safetensors, built in)."""
        return cls(_navbridge.Policy.bundled(execution))

    def reset(self) -> None:
        """Forgets the episode (state and previous action to zero)."""
        self._core.reset()

    def seed_episode(self, seed: int) -> None:
        """Seeds the sampling noise of the next episode (``sample`` only)."""
        self._core.seed_episode(int(seed))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The (3,) float32 action for an observation (``observation_width``,
        or a newer layout's, of which it reads its own prefix)."""
        o = np.ascontiguousarray(obs, dtype=np.float32)
        widths = [w for w in _navbridge.OBSERVATION_WIDTHS if w >= self.observation_width]
        if o.ndim != 1 or o.shape[0] not in widths:
            want = " or ".join(f"({w},)" for w in widths)
            hint = ""
            if o.ndim == 1 and o.shape[0] in _navbridge.OBSERVATION_WIDTHS:
                hint = (
                    f"; this policy reads observation layout {self.observation_layout}: "
                    f"make the env with observation_layout={self.observation_layout}"
                )
            raise ValueError(f"invalid observation: expected shape {want}, got {o.shape}{hint}")
        return np.frombuffer(self._core.act(o), dtype=np.float32)

    __call__ = act

    @property
    def path(self) -> str:
        """The file (the bundled one's repository path); reports name it so."""
        return self._core.path

    @property
    def observation_width(self) -> int:
        """Floats of the observation it reads: 38 (layout 1), 41 (layout 2)
        or 42 (layout 3)."""
        return self._core.observation_width

    @property
    def observation_layout(self) -> int:
        """The observation layout it reads (1, 2 or 3), for
        ``make_env(observation_layout=...)``."""
        return self._core.observation_layout

    @property
    def memory_steps(self) -> int | None:
        """Steps of history each action rests on at most (the card's memory
        horizon, docs/learning.md); None: the whole episode."""
        return self._core.memory_steps

    @property
    def is_bundled(self) -> bool:
        return self._core.is_bundled

    @property
    def algorithm(self) -> str:
        """The card's algorithm ("frsvg0", ...)."""
        return self._core.algorithm

    @property
    def execution(self) -> str:
        return self._core.execution

    def __repr__(self) -> str:
        return repr(self._core)
