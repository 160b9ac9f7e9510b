"""``ScriptedOracle``: the scripted demonstrations replayed as a policy.

Evaluating it must reproduce the scripted success of every seed exactly, which checks the whole
evaluation path (seeding, vector envs, action plumbing) and an environment set-up without a
trained model.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch

from aloha_gpa import batch as keys
from aloha_gpa.data.chunk.generate import ScriptedRollout, rollout_scripted
from aloha_gpa.envs import EnvConfig


def _numpy(values: torch.Tensor | np.ndarray) -> np.ndarray:
    if isinstance(values, torch.Tensor):
        return values.detach().cpu().numpy()
    return np.asarray(values)


class ScriptedOracle:
    """Replays ``rollout_scripted``'s joint actions, recognising each episode by its start state.

    The rollouts of ``seeds`` in ``env`` (task, rate, physics) are computed up front. On the
    first ``select_action`` after ``reset()`` each batch row's ``obs["env_state"]`` is matched
    exactly against the rollouts' ``initial_env_state``; from then on row ``b`` gets its
    rollout's action for the current step.
    """

    def __init__(self, env: EnvConfig, seeds: Iterable[int]) -> None:
        self.rollouts: list[ScriptedRollout] = [rollout_scripted(env, seed) for seed in seeds]
        self.reset()

    def reset(self) -> None:
        """Forget the matched rollouts; the next observation starts new episodes."""
        self._rows: list[ScriptedRollout] | None = None
        self._step = 0

    def _match(self, env_state: np.ndarray) -> ScriptedRollout:
        for rollout in self.rollouts:
            if np.array_equal(rollout.initial_env_state, env_state):
                return rollout
        seeds = [r.seed for r in self.rollouts]
        raise ValueError(f"env_state: {env_state} is the start of no scripted rollout (seeds {seeds})")

    def select_action(self, obs: dict[str, torch.Tensor]) -> np.ndarray:
        """The scripted joint actions (B, action_size) float64 for the current step."""
        if self._rows is None:
            self._rows = [self._match(state) for state in _numpy(obs[keys.ENV_STATE])]
        steps = len(self._rows[0].actions)
        if self._step >= steps:
            raise RuntimeError(f"ScriptedOracle: the scripted episodes have only {steps} steps")
        action = np.stack([rollout.actions[self._step] for rollout in self._rows])
        self._step += 1
        return action
