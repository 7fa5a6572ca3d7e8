# The comparison grid of issue 19: PPO, SAC, TD3 x five settings x 3 seeds x training level {1, 2} = 90 trials,
# every final model evaluated with and without the filter on 100 held-out scenes at levels 1 and 2. The settings:
#   no filter | no filter + collision constraint (the PPO-/SAC-/TD3-Lagrangian baseline, at most 5 % of training
#   episodes colliding) | the default filter (3 s horizon layer) | default filter + intervention budget 0.10 +
#   observe-filter | default filter + residual on NavigationPolicy + the same budget (the shipped agents' recipe).
# Meant for a Ray cluster (one trial per CPU; ~ 5-10 min for a PPO trial, ~ 30-60 min for SAC/TD3 on one core):
#   python -m agents.sweep --config agents/configs/sweeps/issue19_full.yaml --address auto --max-concurrent 90
# The budget is 0.10 at both training levels (the level-1 target); docs/experiment/level2 used 0.15 for level 2.
name: issue19_full
out: runs/sweeps/issue19_full
max_concurrent: 1          # on one machine: one trial per free core (override with --max-concurrent)
cpus_per_trial: 1
grid:
  base:
    env_id: cbf_gym/UnicycleNav-v0
    threads: 1
  axes:
    learner:               # a bundle: PPO runs 4 envs, SAC/TD3 one (as agents.experiment does)
      - {algo: ppo, n_envs: 4, timesteps: 500000}
      - {algo: sac, n_envs: 1, timesteps: 300000}
      - {algo: td3, n_envs: 1, timesteps: 300000}
    setting:               # a bundle: each mapping is one setting
      - {filtered: false}
      - {filtered: false, constraint: "collision:0.05"}
      - {filtered: true}
      - {filtered: true, constraint: "intervention:0.10", observe_filter: true}
      - {filtered: true, residual: clf, residual_scale: 0.5, constraint: "intervention:0.10", observe_filter: true}
    seed: [0, 1, 2]
    train_level: [1, 2]
evaluation: {eval_episodes: 100, eval_seed: 50000, eval_levels: [1, 2]}
