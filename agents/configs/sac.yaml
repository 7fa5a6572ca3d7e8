# SAC hyperparameters for cbf_gym/UnicycleNav-v0 (override any key with --set key=value).
policy: MlpPolicy
learning_rate: 3.0e-4
buffer_size: 200000
learning_starts: 1000
batch_size: 256
gamma: 0.99
tau: 0.005
train_freq: 1
gradient_steps: 1
policy_kwargs:
  net_arch: [64, 64]
