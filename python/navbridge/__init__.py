"""navbridge from Python: Gymnasium environments, learned policies and the
evaluation harness of the navbridge Rust crate, the same core the
``navbridge`` binary runs (nothing is reimplemented in Python).

>>> import gymnasium as gym, navbridge
>>> env = gym.make("navbridge/ENV-IV-v0", render_mode="rgb_array")
>>> obs, info = env.reset(seed=navbridge.eval_episode_seed(0, 0, 0))

Importing registers ``navbridge/ENV-I-v0`` .. ``navbridge/ENV-IV-v0``.
docs/python.md has the whole API.
"""

from ._navbridge import ACT_DIM, BUNDLED_POLICY, OBS_DIM, OBSERVATION_WIDTHS, eval_episode_seed
from .policy import Policy
from .env import ENV_IDS, NavbridgeEnv, make_env, observation_space, action_space
from .evaluate import evaluate
from .vector import VectorEnv

__all__ = [
    "ACT_DIM",
    "BUNDLED_POLICY",
    "ENV_IDS",
    "OBS_DIM",
    "OBSERVATION_WIDTHS",
    "NavbridgeEnv",
    "Policy",
    "VectorEnv",
    "action_space",
    "eval_episode_seed",
    "evaluate",
    "make_env",
    "observation_space",
]


def _register() -> None:
    import gymnasium

    for kind, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="navbridge.env:NavbridgeEnv",
                kwargs={"env": kind},
            )


_register()
