"""Does your DQN run overestimate past any true value? Then the temporal ensemble is worth a try.

Trains SB3's own DQN with the Q diagnostic callback and compares its held-out values (the mean over a fixed set
of states of max_a Q(s, a)) with the bound that no true value can pass, r_max / (1 - gamma), where r_max is the
largest reward of a step. Replace the model below with your own DQN to check your setting.

python examples/check_divergence.py                                  # CartPole-v1, the package's setting (50k steps)
python examples/check_divergence.py --steps 5000                     # a smoke run
python examples/check_divergence.py --env Acrobot-v1 --r-max 0 ...   # another env: give its largest step reward
"""

import argparse

from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env

from sb3_tedqn.callbacks import QDiagnosticCallback


def verdict(heldout_q: float, bound: float) -> str:
    if heldout_q > bound:
        return (
            f"held-out max Q {heldout_q:.1f} > bound {bound:.1f}: the values overestimate past any true value, "
            "the case where TEDQN (K = 3, the default) helped in the package's grids"
        )
    return (
        f"held-out max Q {heldout_q:.1f} <= bound {bound:.1f}: no divergence; there TEDQN tied with DQN or "
        "learned more slowly in the package's grids, so keep DQN"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--r-max", type=float, default=1.0, help="the largest reward of one step (CartPole-v1: 1)")
    parser.add_argument("--steps", type=int, default=50_000, help="training timesteps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    model = DQN(  # the package's CartPole-v1 setting, where DQN's values diverge; put your own DQN here
        "MlpPolicy",
        make_vec_env(args.env, seed=args.seed),
        learning_rate=2.3e-3,
        batch_size=64,
        buffer_size=100_000,
        learning_starts=min(1_000, args.steps // 2),
        gamma=0.99,
        target_update_interval=100,
        train_freq=4,
        gradient_steps=1,
        exploration_fraction=0.16,
        exploration_final_eps=0.04,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=args.seed,
    )
    diagnostic = QDiagnosticCallback(eval_freq=max(1, args.steps // 10))
    model.learn(args.steps, callback=diagnostic)

    bound = args.r_max / (1.0 - model.gamma)
    for step, q in zip(diagnostic.history["timesteps"], diagnostic.history["heldout_q"], strict=True):
        print(f"step {int(step):>7}: held-out max Q {q:.1f}")
    print(verdict(diagnostic.history["heldout_q"][-1], bound))


if __name__ == "__main__":
    main()
