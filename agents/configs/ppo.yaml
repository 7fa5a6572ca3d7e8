# PPO hyperparameters for cbf_gym/UnicycleNav-v0 (override any key with --set key=value).
policy: MlpPolicy
learning_rate: 3.0e-4
n_steps: 1024
batch_size: 128
n_epochs: 10
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
policy_kwargs:
  net_arch: [64, 64]
