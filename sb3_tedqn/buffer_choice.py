"""
The replay buffer a model trains with: SB3's choice (plain, Dict, n-step, or the user's class, HER included),
replaced by the subclass that also records next actions where the estimator mix needs them (sarsa), or by the
variant of ``PrioritizedReplayBuffer`` for Dict observations or n-step returns.
"""

from typing import Any, Protocol

from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer, ReplayBuffer
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_tedqn.arguments import UnsupportedSpaceError
from sb3_tedqn.buffers import (
    DictNextActionReplayBuffer,
    NextActionHerReplayBuffer,
    NextActionReplayBuffer,
    NStepNextActionReplayBuffer,
    _NextActionMixin,
)
from sb3_tedqn.prioritized import (
    PRIORITIZED_BUFFERS,
    PRIORITY_ARGUMENTS,
    PrioritizedDictReplayBuffer,
    PrioritizedNStepReplayBuffer,
    PrioritizedReplayBuffer,
)


class BufferOwner(Protocol):
    """What the choice reads and sets on a model (a ``TEDQN``; named by its attributes, so that this module does
    not import the algorithm that imports it)."""

    replay_buffer_class: Any
    replay_buffer_kwargs: dict[str, Any]
    observation_space: spaces.Space
    n_steps: int
    gamma: float

    @property
    def needs_next_actions(self) -> bool: ...


#: SB3's replay buffers -> the subclass of each that also records the next actions (for the sarsa estimator)
NEXT_ACTION_BUFFERS: dict[type[ReplayBuffer], type[ReplayBuffer]] = {
    ReplayBuffer: NextActionReplayBuffer,
    DictReplayBuffer: DictNextActionReplayBuffer,
    NStepReplayBuffer: NStepNextActionReplayBuffer,
    HerReplayBuffer: NextActionHerReplayBuffer,
}


def choose_replay_buffer(model: BufferOwner) -> bool:
    """
    Set ``model.replay_buffer_class`` (and its kwargs) before SB3 builds the buffer. With sarsa in the mix, the
    buffer that records next actions: SB3's choice replaced by its next-action subclass. Returns whether n-step
    returns were set up here (SB3 would otherwise warn that a custom buffer class ignores ``n_steps``).
    """
    if isinstance(model.replay_buffer_class, type) and issubclass(model.replay_buffer_class, PRIORITIZED_BUFFERS):
        return _choose_prioritized_buffer(model)
    if isinstance(model.replay_buffer_class, type) and issubclass(model.replay_buffer_class, HerReplayBuffer):
        asked = sorted(PRIORITY_ARGUMENTS.intersection(model.replay_buffer_kwargs or {}))
        if asked:
            raise ValueError(
                f"`replay_buffer_kwargs` has {', '.join(asked)}, arguments of PrioritizedReplayBuffer, but "
                "HerReplayBuffer cannot be prioritized: HER relabels goals at sampling time, so a stored "
                "transition has no fixed TD error. Use one or the other."
            )
    if not model.needs_next_actions:
        return False
    chosen, n_step_setup = model.replay_buffer_class, False
    if chosen is None:
        if isinstance(model.observation_space, spaces.Dict):
            if model.n_steps > 1:
                raise UnsupportedSpaceError("N-step returns are not supported for Dict observation spaces yet.")
            chosen = DictReplayBuffer
        elif model.n_steps > 1:
            chosen, n_step_setup = NStepReplayBuffer, True
            model.replay_buffer_kwargs = {**model.replay_buffer_kwargs, "n_steps": model.n_steps, "gamma": model.gamma}
        else:
            chosen = ReplayBuffer
    if chosen in NEXT_ACTION_BUFFERS:
        chosen = NEXT_ACTION_BUFFERS[chosen]
    elif not issubclass(chosen, _NextActionMixin):
        raise ValueError(
            f"`target_mix` uses sarsa, which needs the next action of each transition, but "
            f"`replay_buffer_class={chosen.__name__}` cannot give it. Use one of SB3's ReplayBuffer, "
            "DictReplayBuffer, NStepReplayBuffer, HerReplayBuffer (replaced by their sb3_tedqn.buffers "
            "counterparts), leave it None, or use a target_mix without sarsa."
        )
    model.replay_buffer_class = chosen
    # (a model loaded from a file: its n-step buffer was set up here when it was created)
    return n_step_setup or (issubclass(chosen, NStepNextActionReplayBuffer) and "n_steps" in model.replay_buffer_kwargs)


def _choose_prioritized_buffer(model: BufferOwner) -> bool:
    """``PrioritizedReplayBuffer``: its variant for Dict observations or n-step returns (see ``choose_replay_buffer``)."""
    dict_obs = isinstance(model.observation_space, spaces.Dict)
    if dict_obs and model.n_steps > 1:
        raise UnsupportedSpaceError("N-step returns are not supported for Dict observation spaces yet.")
    if model.n_steps > 1:
        model.replay_buffer_class = PrioritizedNStepReplayBuffer
        model.replay_buffer_kwargs = {**model.replay_buffer_kwargs, "n_steps": model.n_steps, "gamma": model.gamma}
        return True
    if model.replay_buffer_class is PrioritizedNStepReplayBuffer:  # a model loaded from a file: set up already
        return "n_steps" in model.replay_buffer_kwargs
    model.replay_buffer_class = PrioritizedDictReplayBuffer if dict_obs else PrioritizedReplayBuffer
    return False
