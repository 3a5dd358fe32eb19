"""Type stubs of the Rust core (``navbridge._navbridge``). Use the
``navbridge`` package; this module is its implementation. Arrays go in as
C-contiguous float32 buffers (numpy arrays) and come out as bytearrays that
the package views with ``np.frombuffer`` (see python/src/arrays.rs)."""

import os
from typing import Any

import numpy as np
import numpy.typing as npt

OBS_DIM: int
OBS_DIM_NEWEST: int
OBSERVATION_WIDTHS: list[int]
ACT_DIM: int
BUNDLED_POLICY: str

class Env:
    """One environment, episode by episode (behind ``NavbridgeEnv``)."""

    def __init__(
        self,
        env: str = "IV",
        scenario: str | os.PathLike[str] | None = None,
        density: float = 1.0,
        scale: float = 1.0,
        config: str | os.PathLike[str] | None = None,
        seed: int | None = None,
        realism: str | None = None,
        observation_layout: int | None = None,
    ) -> None: ...
    def reset(self, seed: int | None = None) -> tuple[bytearray, dict[str, Any]]: ...
    def step(
        self, action: npt.NDArray[np.float32]
    ) -> tuple[bytearray, float, bool, bool, dict[str, Any]]: ...
    def render(self, width: int = 480, height: int = 480) -> bytearray: ...
    @property
    def max_steps(self) -> int: ...
    @property
    def observation_width(self) -> int: ...
    @property
    def name(self) -> str: ...

class VectorEnv:
    """Many environments stepped on all cores (behind ``navbridge.VectorEnv``)."""

    def __init__(
        self,
        n: int,
        env: str = "IV",
        scenario: str | os.PathLike[str] | None = None,
        density: float = 1.0,
        scale: float = 1.0,
        config: str | os.PathLike[str] | None = None,
        seed: int | None = None,
        realism: str | None = None,
        observation_layout: int | None = None,
    ) -> None: ...
    def reset(self, seeds: list[int | None] | None = None) -> tuple[bytearray, bytearray]: ...
    def step(
        self, actions: npt.NDArray[np.float32]
    ) -> tuple[bytearray, bytearray, bytearray, bytearray, dict[str, Any]]: ...
    @property
    def core_seconds(self) -> float: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def max_steps(self) -> int: ...
    @property
    def observation_width(self) -> int: ...

class Policy:
    """A frozen learned policy; recurrent state and previous action are kept
    between ``act`` calls until ``reset``."""

    @staticmethod
    def load(path: str | os.PathLike[str], execution: str = "mean") -> Policy:
        """Loads NAME.safetensors with its NAME.json card (FileNotFoundError,
        ValueError for a bad card or weights)."""
    @staticmethod
    def bundled(execution: str = "mean") -> Policy:
        """The bundled FRSVG(0) (policies/frsvg0.safetensors as built in)."""
    def reset(self) -> None: ...
    def seed_episode(self, seed: int) -> None: ...
    def act(self, obs: npt.NDArray[np.float32]) -> bytearray:
        """The 3 float32 of the action for a (observation_width,) float32
        observation, or a newer layout's (OBSERVATION_WIDTHS)."""
    @property
    def path(self) -> str: ...
    @property
    def observation_width(self) -> int: ...
    @property
    def observation_layout(self) -> int: ...
    @property
    def memory_steps(self) -> int | None: ...
    @property
    def is_bundled(self) -> bool: ...
    @property
    def algorithm(self) -> str: ...
    @property
    def execution(self) -> str: ...

def evaluate(controller: str, setup: str) -> str: ...
def evaluate_batch(controller: str, setup: str, jobs: list[tuple[int, int]]) -> str: ...
def evaluate_python(controller: Any, name: str, setup: str) -> str: ...
def eval_jobs(setup: str) -> list[tuple[int, int]]: ...
def summarize(controller: str, setup: str, records: str) -> str: ...
def eval_episode_seed(eval_seed: int, row: int, index: int) -> int:
    """The episode seed ``navbridge eval --seed eval_seed`` gives episode
    ``index`` of its environment row ``row`` (0-based in --envs order)."""
def render_rate_chart(
    path: str | os.PathLike[str],
    title: str,
    x_label: str,
    series: list[tuple[str, list[tuple[float, float]]]],
    width: int = 800,
    height: int = 500,
) -> None: ...
