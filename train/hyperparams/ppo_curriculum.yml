# PPO on a curriculum of floors: each episode on a map drawn from the built-in office and twelve
# procedurally generated offices (coopmcl_env.wrappers.MapCurriculum), otherwise the settings of
# ppo.yml's CoopMCL-Localize-v0. Same format (rl-zoo3's); train with
#   coopmcl train --env CoopMCL-Localize-v0 --hyperparams train/hyperparams/ppo_curriculum.yml
# The first use of a generated office places its cameras and self-calibrates them (about 10 s per
# map, cached on disk). Harder floors, whose rooms the laser cannot tell apart: list them, e.g.
#   - coopmcl_env.wrappers.MapCurriculum:
#       maps: [office, procedural-office-twins-0, procedural-office-twins-1, procedural-office-twins-2]
# (coopmcl_env.wrappers.TWINS_CURRICULUM_MAPS has the office and twins offices 0-11).

CoopMCL-Localize-v0:
  n_envs: 2
  n_timesteps: !!float 6.0e5
  policy: agents.features.BeliefPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[128], vf=[128]))"
  env_wrapper:
    - coopmcl_env.wrappers.MapCurriculum: {}
    - coopmcl_env.wrappers.ShapedReward:
        step_cost: 0.02
        success_bonus: 5.0
        sample_error: 1.0
    - coopmcl_env.wrappers.HoldAction:
        steps: 3
  n_steps: 256
  batch_size: 128
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  ent_coef: 0.01
  clip_range: 0.2
  vf_coef: 0.5
  max_grad_norm: 0.5
