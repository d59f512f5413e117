# Hyperparameters of sb3_tedqn.DQN (K = 1, max estimator; bit-identical to stable_baselines3.DQN).
# rl_zoo3 format. Every algorithm of this package shares the values of an env except the ensemble's own
# arguments (n_targets, target_decay, target_mix), so runs compare like for like.
# These files are code: rl_zoo3 evaluates policy_kwargs strings. Only run files you trust.

# Own setting, measured (tests/test_learning.py: TEDQN K=3 reaches 500 at 40k steps, seed 0). Differs from
# RL Zoo's tuned DQN (train_freq 256, gradient_steps 128, target update every 10 steps): there the K snapshots
# pushed between two training bursts are copies of one network and TEDQN collapses into DQN. Here a snapshot is
# pushed every 100 env steps = 25 gradient steps, so the members differ (see train/member_spread).
# Other values (learning rate, batch, exploration, gamma) are the zoo's tuned DQN values; net_arch [64, 64].
CartPole-v1:
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  learning_rate: !!float 2.3e-3
  batch_size: 64
  buffer_size: 100000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 100
  train_freq: 4
  gradient_steps: 1
  exploration_fraction: 0.16
  exploration_final_eps: 0.04
  policy_kwargs: "dict(net_arch=[64, 64])"

# RL Zoo 2.9.2's tuned DQN values (rl_zoo3/hyperparams/dqn.yml). A snapshot every 600 env steps = 300
# gradient steps apart: the members differ.
MountainCar-v0:
  n_timesteps: !!float 1.2e5
  policy: 'MlpPolicy'
  learning_rate: !!float 4e-3
  batch_size: 128
  buffer_size: 10000
  learning_starts: 1000
  gamma: 0.98
  target_update_interval: 600
  train_freq: 16
  gradient_steps: 8
  exploration_fraction: 0.2
  exploration_final_eps: 0.07
  policy_kwargs: "dict(net_arch=[256, 256])"

# RL Zoo 2.9.2's tuned DQN values. A snapshot every 250 env steps = 250 gradient steps apart.
Acrobot-v1:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  learning_rate: !!float 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"

# RL Zoo 2.9.2's tuned DQN values (needs the box2d extra: pip install "sb3-tedqn[box2d]").
LunarLander-v3:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  learning_rate: !!float 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"

# The recommended setting's shared values (--setting recommended): each entry above with LayerNorm in the
# Q-network's hidden layers (layer_norm: true). tedqn.yml adds recency weights λ = 0.2, the setting that was
# selected on seeds 0-9 of five settings and confirmed on fresh seeds 30-39 (docs/recommendation.md); with
# --algo dqn this is DQN + LayerNorm, the arm it was confirmed against.
recommended/CartPole-v1:
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  learning_rate: !!float 2.3e-3
  batch_size: 64
  buffer_size: 100000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 100
  train_freq: 4
  gradient_steps: 1
  exploration_fraction: 0.16
  exploration_final_eps: 0.04
  layer_norm: true
  policy_kwargs: "dict(net_arch=[64, 64])"

recommended/MountainCar-v0:
  n_timesteps: !!float 1.2e5
  policy: 'MlpPolicy'
  learning_rate: !!float 4e-3
  batch_size: 128
  buffer_size: 10000
  learning_starts: 1000
  gamma: 0.98
  target_update_interval: 600
  train_freq: 16
  gradient_steps: 8
  exploration_fraction: 0.2
  exploration_final_eps: 0.07
  layer_norm: true
  policy_kwargs: "dict(net_arch=[256, 256])"

recommended/Acrobot-v1:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  learning_rate: !!float 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  layer_norm: true
  policy_kwargs: "dict(net_arch=[256, 256])"

recommended/LunarLander-v3:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  learning_rate: !!float 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: -1
  exploration_fraction: 0.12
  exploration_final_eps: 0.1
  layer_norm: true
  policy_kwargs: "dict(net_arch=[256, 256])"

# The paper's own setting (Chen et al. 2018, section 4.1): Adam, learning rate 1e-5, batch 32, target update
# every 300 steps, epsilon 1 -> 0.01 over the first 5,000 steps (exploration_steps, a key of
# sb3-tedqn: it becomes exploration_fraction = 5000 / the run's n_timesteps, -n included),
# replay memory 10,000. Not given by the paper, chosen here: gamma 0.99, one gradient step per env step,
# net_arch [64, 64], learning_starts 1000, and the budget n_timesteps (the paper ran 10,000 episodes).
# Episode cap: the gymnasium env's own (500 steps).
paper/CartPole-v1:
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-5
  batch_size: 32
  buffer_size: 10000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 300
  train_freq: 1
  gradient_steps: 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  exploration_steps: 5000
  policy_kwargs: "dict(net_arch=[64, 64])"

# The paper's own setting (Chen et al. 2018, section 4.1): Adam, learning rate 1e-5, batch 32, target update
# every 300 steps, epsilon 1 -> 0.01 over the first 5,000 steps (exploration_steps, a key of
# sb3-tedqn: it becomes exploration_fraction = 5000 / the run's n_timesteps, -n included),
# replay memory 10,000. Not given by the paper, chosen here: gamma 0.99, one gradient step per env step,
# net_arch [64, 64], learning_starts 1000, and the budget n_timesteps (the paper ran 10,000 episodes).
# Episode cap: the gymnasium env's own (200 steps).
paper/MountainCar-v0:
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-5
  batch_size: 32
  buffer_size: 10000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 300
  train_freq: 1
  gradient_steps: 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  exploration_steps: 5000
  policy_kwargs: "dict(net_arch=[64, 64])"

# The paper's own setting (Chen et al. 2018, section 4.1): Adam, learning rate 1e-5, batch 32, target update
# every 300 steps, epsilon 1 -> 0.01 over the first 5,000 steps (exploration_steps, a key of
# sb3-tedqn: it becomes exploration_fraction = 5000 / the run's n_timesteps, -n included),
# replay memory 10,000. Not given by the paper, chosen here: gamma 0.99, one gradient step per env step,
# net_arch [64, 64], learning_starts 1000, and the budget n_timesteps (the paper ran 10,000 episodes).
# Episode cap: the gymnasium env's own (1000 steps).
paper/LunarLander-v3:
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-5
  batch_size: 32
  buffer_size: 10000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 300
  train_freq: 1
  gradient_steps: 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.01
  exploration_steps: 5000
  policy_kwargs: "dict(net_arch=[64, 64])"

# Atari (every NoFrameskip-v4 game, e.g. PongNoFrameskip-v4; pip install "sb3-tedqn[atari]"): RL Zoo 2.9.2's
# tuned DQN values for Atari (rl_zoo3/hyperparams/dqn.yml, entry "atari": AtariWrapper, 4 stacked frames,
# CnnPolicy, 1e7 steps), with the replay memory stored once (optimize_memory_usage, which needs
# handle_timeout_termination off) so that its 100,000 frames take about 2.8 GB rather than 5.6 GB.
# A snapshot every 1,000 env steps = 250 gradient steps apart: the members differ.
atari:
  env_wrapper:
    - stable_baselines3.common.atari_wrappers.AtariWrapper
  frame_stack: 4
  policy: 'CnnPolicy'
  n_timesteps: !!float 1e7
  buffer_size: 100000
  learning_rate: !!float 1e-4
  batch_size: 32
  learning_starts: 100000
  target_update_interval: 1000
  train_freq: 4
  gradient_steps: 1
  exploration_fraction: 0.1
  exploration_final_eps: 0.01
  optimize_memory_usage: True
  replay_buffer_kwargs: "dict(handle_timeout_termination=False)"

# MinAtar (every game, e.g. MinAtar/Breakout-v1; pip install "sb3-tedqn[minatar]"): the values of the MinAtar DQN
# baseline (Young & Tian 2019; examples/dqn.py of github.com/kenjyoung/MinAtar): 5e6 frames, batch 32, replay
# 100,000, target update every 1,000 frames, one gradient step per frame, gamma 0.99, 5,000 random frames
# before learning, epsilon 1 -> 0.1 linearly, centered RMSProp (step size 2.5e-4, alpha 0.95, momentum 0.95,
# eps 0.01), the Huber loss, one 3x3 convolution of 16 filters and one hidden layer of 128 units
# (sb3_tedqn.minatar.MinAtarCNN, net_arch [128]), no gradient clipping (max_grad_norm 1e10). One difference: the baseline anneals epsilon over the 100,000
# frames after the random start; SB3 anneals from frame 0, here over 105,000 frames, so both reach 0.1 at
# frame 105,000. A snapshot every 1,000 env steps = 1,000 gradient steps apart.
minatar:
  n_timesteps: !!float 5e6
  policy: 'CnnPolicy'
  learning_rate: !!float 2.5e-4
  batch_size: 32
  buffer_size: 100000
  learning_starts: 5000
  gamma: 0.99
  target_update_interval: 1000
  train_freq: 1
  gradient_steps: 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  exploration_steps: 105000
  max_grad_norm: !!float 1e10
  policy_kwargs: "dict(net_arch=[128], features_extractor_class=MinAtarCNN, normalize_images=False, optimizer_class=th.optim.RMSprop, optimizer_kwargs=dict(alpha=0.95, momentum=0.95, eps=0.01, centered=True))"

# MinAtar at a budget a 2-core CPU affords (--setting minatar-1m, every MinAtar/<Game>-v0|v1): the minatar entry
# with 1M frames and a gradient step every 4 frames (250,000 gradient steps), as Atari DQN and Dopamine's
# MinAtar DQN update; the other values unchanged (a target update every 1,000 frames = 250 gradient steps).
minatar-1m/minatar:
  n_timesteps: !!float 1e6
  policy: 'CnnPolicy'
  learning_rate: !!float 2.5e-4
  batch_size: 32
  buffer_size: 100000
  learning_starts: 5000
  gamma: 0.99
  target_update_interval: 1000
  train_freq: 4
  gradient_steps: 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  exploration_steps: 105000
  max_grad_norm: !!float 1e10
  policy_kwargs: "dict(net_arch=[128], features_extractor_class=MinAtarCNN, normalize_images=False, optimizer_class=th.optim.RMSprop, optimizer_kwargs=dict(alpha=0.95, momentum=0.95, eps=0.01, centered=True))"

# The recommended setting on MinAtar (--setting recommended, every MinAtar/<Game>-v0|v1): the minatar-1m values
# with LayerNorm in the Q-network's hidden layer (layer_norm: true); the LayerNorm follows the
# 128-unit layer (the convolution has none). On MinAtar's five games (seeds 0-6) it tied with the minatar-1m entry on the
# final score over the five, P(it > DQN) 0.53 [0.40, 0.66], but learned more slowly (area 0.37 [0.29, 0.47]; docs/minatar.md).
recommended/minatar:
  n_timesteps: !!float 1e6
  policy: 'CnnPolicy'
  learning_rate: !!float 2.5e-4
  batch_size: 32
  buffer_size: 100000
  learning_starts: 5000
  gamma: 0.99
  target_update_interval: 1000
  train_freq: 4
  gradient_steps: 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1
  exploration_steps: 105000
  max_grad_norm: !!float 1e10
  layer_norm: true
  policy_kwargs: "dict(net_arch=[128], features_extractor_class=MinAtarCNN, normalize_images=False, optimizer_class=th.optim.RMSprop, optimizer_kwargs=dict(alpha=0.95, momentum=0.95, eps=0.01, centered=True))"
