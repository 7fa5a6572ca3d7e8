# The residual rows of docs/experiment/signals: PPO learns a residual on the nominal NavigationPolicy (agents/residual.py)
# through the horizon layer, with the correction penalty k = 1.0 and the filter observation, level 1, 3 seeds,
# 300k steps (~ 12 min each on one core); the penalty axis includes k = 0 (the ablation: no penalty).
name: residual
out: runs/sweeps/residual
max_concurrent: 1
grid:
  base:
    algo: ppo
    env_id: cbf_gym/UnicycleNav-v0
    filtered: true
    residual: clf
    residual_scale: 0.5
    observe_filter: true
    timesteps: 300000
    n_envs: 4
    env_kwargs: {level: 1}
  axes:
    correction_penalty: [1.0, 0.0]
    seed: [0, 1, 2]
evaluation: {eval_episodes: 100, eval_seed: 50000, eval_levels: [1, 2]}
