# TD3 hyperparameters for cbf_gym/UnicycleNav-v0 (override any key with --set key=value).
policy: MlpPolicy
learning_rate: 1.0e-3
buffer_size: 200000
learning_starts: 1000
batch_size: 256
gamma: 0.99
tau: 0.005
train_freq: 1
gradient_steps: 1
action_noise_std: 0.1   # Gaussian exploration noise, as a fraction of the action range
policy_kwargs:
  net_arch: [64, 64]
