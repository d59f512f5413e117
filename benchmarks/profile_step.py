"""
Where the time of one TEDQN gradient step goes, component by component, next to SB3's DQN.

    python benchmarks/profile_step.py [--net 64 64] [--k 6]

Each component is timed alone (median of repeated calls, single-threaded torch) on the same replay data.
"""

import argparse
import statistics
import time
from collections.abc import Callable

import torch as th
from torch.nn import functional as F

from benchmarks.train_step import fill_buffers, make_variants
from sb3_tedqn.targets import blended_target


def timed(function: Callable[[], object], repeats: int = 300, rounds: int = 7) -> float:
    for _ in range(20):
        function()
    samples = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(repeats):
            function()
        samples.append((time.perf_counter() - start) / repeats * 1e6)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--net", type=int, nargs="+", default=[64, 64])
    parser.add_argument("--k", type=int, default=6)
    args = parser.parse_args()
    th.set_num_threads(1)
    variants = make_variants(args.net, [args.k])
    fill_buffers(variants, 5_000)
    model, dqn = variants[f"tedqn_k{args.k}"], variants["sb3_dqn"]
    data = model.replay_buffer.sample(64)
    ensemble = model.policy.target_ensemble
    weights = ensemble.weights(1.0)
    member_q = ensemble(data.next_observations)
    with th.no_grad():
        online_next = model.q_net(data.next_observations)

    def loss_backward_step(m):
        def run() -> None:
            q = th.gather(m.q_net(data.observations), 1, data.actions.long())
            loss = F.smooth_l1_loss(q, data.rewards)
            m.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(m.policy.parameters(), m.max_grad_norm)
            m.policy.optimizer.step()

        return run

    def no_grad(function: Callable[[], object]) -> Callable[[], object]:
        def run() -> object:
            with th.no_grad():
                return function()

        return run

    rows = {
        "sample: SB3 ReplayBuffer": timed(lambda: dqn.replay_buffer.sample(64)),
        "sample: NextActionReplayBuffer": timed(lambda: model.replay_buffer.sample(64)),
        "target network forward (one)": timed(no_grad(lambda: model.q_net_target(data.next_observations))),
        f"ensemble forward (K = {args.k}, batched)": timed(lambda: ensemble(data.next_observations)),
        "online forward at s' (no grad)": timed(no_grad(lambda: model.q_net(data.next_observations))),
        "blended target (dqn + sarsa + ddqn)": timed(
            no_grad(
                lambda: blended_target(
                    data.rewards,
                    data.dones,
                    0.99,
                    member_q,
                    weights,
                    model.target_mix,
                    online_next,
                    data.next_actions,
                    data.next_action_valid,
                    0.05,
                )
            )
        ),
        "online forward at s + loss + backward + clip + Adam": timed(loss_backward_step(model)),
        "whole step: SB3 DQN": timed(lambda: dqn.train(1, 64), repeats=100),
        f"whole step: TEDQN K = {args.k}": timed(lambda: model.train(1, 64), repeats=100),
    }
    print(f"net_arch {args.net}, batch 64, CartPole-v1 data, torch threads {th.get_num_threads()}")
    for name, micros in rows.items():
        print(f"  {name:55s} {micros:8.1f} us")


if __name__ == "__main__":
    main()
