"""
A small learning check: TEDQN (K = 3, default blend) learns CartPole-v1 within 40,000 steps.

One seed's trajectory is the same on the processor kinds that have a recorded reproduction of the committed grids
(there its last evaluation is the cap, 500), but on another kind floating-point sums differ and the run is, in
effect, a fresh draw. The committed grids give the spread of such draws: among the 60 TEDQN runs of the package's
CartPole-v1 entry in `docs/results/CartPole-v1`, `-confirm`, `-rivals` and `-select`, the best evaluation up to
40,000 steps was at least 194.8 on every one, but the score at 40,000 steps was 400 or more on only about half. So
the check is the best evaluation of the run against 150 (a random policy scores about 22), which holds on any kind,
not the last one.
"""

import torch as th
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_tedqn import TEDQN


def test_tedqn_learns_cartpole(tmp_path):
    th.manual_seed(0)
    model = TEDQN(
        "MlpPolicy",
        make_vec_env("CartPole-v1", seed=0),
        n_targets=3,
        learning_rate=2.3e-3,
        batch_size=64,
        buffer_size=50_000,
        learning_starts=1_000,
        target_update_interval=100,
        train_freq=4,
        gradient_steps=1,
        exploration_fraction=0.16,
        exploration_final_eps=0.04,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=0,
    )
    evaluations = EvalCallback(
        make_vec_env("CartPole-v1", seed=100), eval_freq=5_000, n_eval_episodes=5, log_path=str(tmp_path), verbose=0
    )
    model.learn(40_000, callback=evaluations)
    assert evaluations.n_calls == 40_000 and len(evaluations.evaluations_results) == 8
    # seen on the kinds with a recording: 113.2 at 5,000 steps, 500.0 (the cap) at 35,000 and 40,000
    assert evaluations.best_mean_reward >= 150, evaluations.evaluations_results
