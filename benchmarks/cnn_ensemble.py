"""
The CnnPolicy ensemble on Atari-shaped input (84x84x4 uint8, batch 32, NatureCNN), eager, one torch thread:

1. the forward of K target members at s': the package's path (``torch.func.vmap`` over the stacked members),
   a loop over the members, and a hand-batched network (grouped convolutions over the members' stacked filters,
   then batched matrix products), against one network's forward (SB3's target network);
2. one whole gradient step (sample, targets, loss, backward, Adam) of TEDQN K = 3 / 6 against SB3's DQN.

    python benchmarks/cnn_ensemble.py
    python benchmarks/cnn_ensemble.py --ks 3 6 --rounds 5 --steps 10
    python benchmarks/cnn_ensemble.py --compiled-ks 3       # also TEDQN K = 3 with compile_train_step=True

Rounds alternate the order of the variants; printed: the median per call and its ratio to SB3's network.
The hand-batched forward is checked against the vmap path (max abs difference) before it is timed.
"""

import argparse
import statistics
import time

import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN as SB3DQN
from stable_baselines3.common.envs import FakeImageEnv

from sb3_tedqn import TEDQN

STRIDES = {0: 4, 2: 2, 4: 1}  # NatureCNN's three convolutions


def grouped_forward(stacked: dict[str, th.Tensor], obs: th.Tensor) -> th.Tensor:
    """[K, batch, n_actions]: K NatureCNN Q-networks in one grouped convolution per layer."""
    n_members, batch = stacked["q_net.0.weight"].shape[0], obs.shape[0]
    h = (obs.float() / 255.0).repeat(1, n_members, 1, 1)  # [batch, K * channels, 84, 84]
    for index, stride in STRIDES.items():
        weight = stacked[f"features_extractor.cnn.{index}.weight"]  # [K, out, in, kh, kw]
        bias = stacked[f"features_extractor.cnn.{index}.bias"]
        h = F.relu(F.conv2d(h, weight.flatten(0, 1), bias.flatten(), stride=stride, groups=n_members))
    h = h.reshape(batch, n_members, -1).transpose(0, 1)  # [K, batch, 64 * 7 * 7], each member's flatten order
    for name, activation in (("features_extractor.linear.0", True), ("q_net.0", False)):
        weight, bias = stacked[f"{name}.weight"], stacked[f"{name}.bias"]
        h = th.baddbmm(bias.unsqueeze(1), h, weight.transpose(1, 2))
        h = F.relu(h) if activation else h
    return h


def timed(function, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        function()
    return (time.perf_counter() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ks", type=int, nargs="+", default=[3, 6])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--calls", type=int, default=5, help="forward calls per round")
    parser.add_argument("--steps", type=int, default=5, help="gradient steps per round")
    parser.add_argument("--compiled-ks", type=int, nargs="*", default=[], help="K of compile_train_step=True variants")
    args = parser.parse_args()
    th.set_num_threads(1)

    def env():
        return FakeImageEnv(screen_height=84, screen_width=84, n_channels=4, discrete=True)

    common = dict(buffer_size=1_000, learning_starts=0, batch_size=32, seed=0)
    models = {"sb3_dqn": SB3DQN("CnnPolicy", env(), **common)}
    for k in args.ks:
        models[f"tedqn_k{k}"] = TEDQN("CnnPolicy", env(), n_targets=k, target_update_interval=50, **common)
    for k in args.compiled_ks:
        models[f"tedqn_k{k}_compiled"] = TEDQN(
            "CnnPolicy", env(), n_targets=k, target_update_interval=50, compile_train_step=True, **common
        )
    for name, model in models.items():
        start = time.perf_counter()
        model.learn(400)  # fills the buffer; TEDQN's ensemble fills up (a snapshot every 50 steps)
        print(f"{name}: learn(400) (about 100 gradient steps, the compilation included) {time.perf_counter() - start:.1f} s")
    obs = th.as_tensor(models["sb3_dqn"].replay_buffer.observations[:32, 0])

    forward = {"sb3_dqn target network": lambda: models["sb3_dqn"].q_net_target(obs)}
    for k in args.ks:
        ensemble = models[f"tedqn_k{k}"].policy.target_ensemble
        stacked = ensemble.stacked()
        error = (grouped_forward(stacked, obs) - ensemble(obs)).abs().max().item()
        print(f"K = {k}: hand-batched forward vs vmap path, max abs difference {error:.2e}")
        forward[f"K={k} vmap (the package)"] = lambda e=ensemble: e(obs)
        forward[f"K={k} loop over members"] = lambda e=ensemble: th.stack(
            [e._call_member(e.member_state(slot), obs) for slot in range(e.n_members)]
        )
        forward[f"K={k} grouped conv + bmm"] = lambda s=stacked: grouped_forward(s, obs)
    times: dict[str, list[float]] = {name: [] for name in forward}
    with th.no_grad():
        for round_ in range(args.rounds):
            for name in list(forward) if round_ % 2 == 0 else list(reversed(forward)):
                times[name].append(timed(forward[name], args.calls))
    base = statistics.median(times["sb3_dqn target network"])
    print(f"\nforward at s', batch 32, 84x84x4 (median of {args.rounds} rounds x {args.calls} calls)")
    for name, values in times.items():
        print(f"  {name:28s} {statistics.median(values) * 1e3:8.1f} ms  x{statistics.median(values) / base:.2f}")

    steps: dict[str, list[float]] = {name: [] for name in models}
    for round_ in range(args.rounds):
        for name in list(models) if round_ % 2 == 0 else list(reversed(models)):
            model = models[name]
            steps[name].append(timed(lambda m=model: m.train(gradient_steps=1, batch_size=32), args.steps))
    base = statistics.median(steps["sb3_dqn"])
    print(f"\nwhole gradient step, batch 32 (median of {args.rounds} rounds x {args.steps} steps)")
    for name, values in steps.items():
        print(f"  {name:28s} {statistics.median(values) * 1e3:8.1f} ms  x{statistics.median(values) / base:.2f}")


if __name__ == "__main__":
    main()
