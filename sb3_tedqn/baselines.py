"""
The baselines, each TEDQN with some arguments fixed, so that every comparison runs one code path.

==========  ============  ==============================  =====================================
class       n_targets     target_mix                      what it is
==========  ============  ==============================  =====================================
DQN         1             dqn                             Mnih et al. 2015 (bit-identical to SB3's DQN)
DDQN        1             ddqn                            Double DQN, van Hasselt et al. 2016
DSN         1             sarsa                           deep Sarsa network (the paper's ref. [17])
EDQN        1             the TEDQN blend (argument)      ensemble of target values, one target network
ADQN        K (argument)  dqn, λ = 1                      Averaged-DQN, Anschel et al. 2017
==========  ============  ==============================  =====================================
"""

from collections.abc import Mapping
from typing import Any, ClassVar

from sb3_tedqn.tedqn import TEDQN


def _fixed_init(fixed: dict[str, Any]) -> Any:
    """An ``__init__`` that passes ``fixed`` to TEDQN and refuses them as arguments."""

    def __init__(self: TEDQN, policy: Any, env: Any, **kwargs: Any) -> None:
        clash = sorted(set(fixed) & set(kwargs))
        if clash:
            raise TypeError(f"{type(self).__name__} fixes {', '.join(clash)}; use TEDQN to set them")
        TEDQN.__init__(self, policy, env, **fixed, **kwargs)

    return __init__


class DQN(TEDQN):
    """DQN: one target network, the max estimator. Same arguments as TEDQN without n_targets, target_decay, target_mix."""

    _fixed_arguments: ClassVar[dict[str, Any]] = {"n_targets": 1, "target_decay": 1.0, "target_mix": {"dqn": 1.0}}
    _tb_log_name = "DQN"
    __init__ = _fixed_init(_fixed_arguments)


class DDQN(TEDQN):
    """Double DQN: one target network, argmax by the online network."""

    _fixed_arguments: ClassVar[dict[str, Any]] = {"n_targets": 1, "target_decay": 1.0, "target_mix": {"ddqn": 1.0}}
    _tb_log_name = "DDQN"
    __init__ = _fixed_init(_fixed_arguments)


class DSN(TEDQN):
    """Deep Sarsa network: one target network, the action taken next."""

    _fixed_arguments: ClassVar[dict[str, Any]] = {"n_targets": 1, "target_decay": 1.0, "target_mix": {"sarsa": 1.0}}
    _tb_log_name = "DSN"
    __init__ = _fixed_init(_fixed_arguments)


class EDQN(TEDQN):
    """Ensemble of target values with one target network (TEDQN with K = 1); ``target_mix`` stays an argument."""

    _fixed_arguments: ClassVar[dict[str, Any]] = {"n_targets": 1, "target_decay": 1.0}
    _tb_log_name = "EDQN"
    __init__ = _fixed_init(_fixed_arguments)


class ADQN(TEDQN):
    """Averaged-DQN: the plain average (λ = 1) of the K most recent snapshots, the max estimator."""

    _fixed_arguments: ClassVar[dict[str, Any]] = {"target_decay": 1.0, "target_mix": {"dqn": 1.0}}
    _tb_log_name = "ADQN"
    __init__ = _fixed_init(_fixed_arguments)


ALGOS: Mapping[str, type[TEDQN]] = {"tedqn": TEDQN, "dqn": DQN, "ddqn": DDQN, "dsn": DSN, "edqn": EDQN, "adqn": ADQN}
