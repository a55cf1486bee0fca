# PPO over scripted skills (agents/skills.py): every second the policy chooses which scripted
# agent drives — the look-ahead planner, entropy-greedy or the wall follower. Same format as
# ppo.yml (rl-zoo3's); train with
#   coopmcl train --env CoopMCL-Localize-v0 --hyperparams train/hyperparams/ppo_skills.yml
# A step here is one choice (1 s of driving, 10 env steps).

CoopMCL-Localize-v0:
  n_envs: 2
  n_timesteps: !!float 6.0e4
  policy: agents.features.BeliefPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[64], vf=[64]))"
  # Time cost per 0.1 s step and a bonus for localizing, as ppo.yml; the skills drive.
  env_wrapper:
    - coopmcl_env.wrappers.ShapedReward:
        step_cost: 0.02
        success_bonus: 5.0
        sample_error: 1.0
    - agents.skills.SkillActions:
        skills: [lookahead, entropy-greedy, wall-follower]
        hold_s: 1.0
  n_steps: 128
  batch_size: 64
  n_epochs: 8
  gamma: 0.97
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  ent_coef: 0.01
  clip_range: 0.2
  vf_coef: 0.5
  max_grad_norm: 0.5
