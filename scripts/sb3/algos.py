"""The three outside trainers and their hyperparameters: RL Baselines3 Zoo's
MuJoCo settings (hyperparams/{sac,ppo,ppo_lstm}.yml, "mujoco-defaults":
the library defaults plus ``learning_starts: 10000`` for SAC and
``normalize: true`` for PPO and RecurrentPPO), with the departures below,
each made so that the budget fits the session on 2 shared cores
(docs/results.md lists them with the measured speeds that decided them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: Our FRSVG(0)'s environment steps (policies/frsvg0.json, training.env_steps).
BUDGET_STEPS = 466_832


@dataclass(frozen=True)
class Trainer:
    """One outside trainer."""

    #: Our name for it (the CLI's --algo, results/sb3/NAME.json).
    name: str
    #: Vector env slots, a multiple of 4 (slot i flies ENV-(i % 4)).
    n_envs: int
    #: VecNormalize of observations and rewards (the zoo's `normalize: true`).
    normalize: bool
    #: Keyword arguments of the SB3 / sb3-contrib constructor.
    kwargs: dict[str, Any] = field(default_factory=dict)

    def model_class(self):
        if self.name == "sac":
            from stable_baselines3 import SAC

            return SAC
        if self.name == "ppo":
            from stable_baselines3 import PPO

            return PPO
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO

    @property
    def recurrent(self) -> bool:
        return self.name == "recurrent_ppo"


#: What PPO and RecurrentPPO share: SB3's PPO defaults (the PPO paper's
#: MuJoCo settings), which sb3-contrib's RecurrentPPO also uses.
_PPO_COMMON = dict(
    learning_rate=3e-4,
    n_epochs=10,
    gamma=0.99,
    gae_lambda=0.95,
    clip_range=0.2,
    ent_coef=0.0,
    vf_coef=0.5,
    max_grad_norm=0.5,
)

TRAINERS = {
    # SAC: SB3 defaults (lr 3e-4, buffer 1e6, batch 256, tau 0.005, gamma 0.99,
    # ent_coef auto) + the zoo's learning_starts 10000. Departures: 4 slots with
    # train_freq 1 and gradient_steps 1 make one gradient step per 4
    # environment steps (116 708 updates over the budget), the ratio of our
    # FRSVG(0) (update_every 4: 116 138 updates), instead of one per step; and
    # [64, 64] (our small preset's widths, SB3's PPO default) instead of
    # [256, 256], which ran at 62 against 107 env steps/s here.
    "sac": Trainer(
        name="sac",
        n_envs=4,
        normalize=False,
        kwargs=dict(
            policy="MlpPolicy",
            learning_rate=3e-4,
            buffer_size=1_000_000,
            learning_starts=10_000,
            batch_size=256,
            tau=0.005,
            gamma=0.99,
            train_freq=1,
            gradient_steps=1,
            ent_coef="auto",
            policy_kwargs=dict(net_arch=[64, 64]),
        ),
    ),
    # PPO: SB3 defaults (the PPO paper's MuJoCo settings: 2048 steps per
    # rollout, batch 64, 10 epochs, lr 3e-4, gamma 0.99, GAE 0.95, clip 0.2,
    # [64, 64] tanh) + normalize. The 2048 steps are 4 slots x 512.
    "ppo": Trainer(
        name="ppo",
        n_envs=4,
        normalize=True,
        kwargs=dict(_PPO_COMMON, policy="MlpPolicy", n_steps=512, batch_size=64),
    ),
    # RecurrentPPO: sb3-contrib defaults (MlpLstmPolicy with a separate critic
    # LSTM, [64, 64]; 10 epochs, lr 3e-4, gamma 0.99, GAE 0.95, clip 0.2) +
    # normalize, the zoo's Ant-v3 entry. Departures: LSTM 64 (our small
    # preset's) instead of 256, and 8 slots x 64 steps with the whole 512-step
    # rollout as one minibatch (as the zoo's CartPoleNoVel: batch = rollout)
    # instead of 128 x 128: sb3-contrib steps its LSTM one time step at a time
    # in every minibatch that holds an episode start, so few, wide minibatches
    # are what is affordable (defaults 11, these 239 env steps/s here).
    "recurrent_ppo": Trainer(
        name="recurrent_ppo",
        n_envs=8,
        normalize=True,
        kwargs=dict(
            _PPO_COMMON,
            policy="MlpLstmPolicy",
            n_steps=64,
            batch_size=512,
            policy_kwargs=dict(lstm_hidden_size=64),
        ),
    ),
}
