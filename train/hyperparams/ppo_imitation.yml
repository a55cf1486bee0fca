# PPO warm-started from the look-ahead planner (coopmcl train --expert lookahead): the learner
# acts every 0.1 s step like its expert (no HoldAction), starts from the cloned policy, and
# fine-tunes it with a smaller step size so that the first noisy updates do not undo the clone.
CoopMCL-Localize-v0:
  n_envs: 2
  n_timesteps: !!float 3.0e5
  policy: agents.features.BeliefPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[128], vf=[128]))"
  env_wrapper:
    - coopmcl_env.wrappers.ShapedReward:
        step_cost: 0.02
        success_bonus: 2.0
  n_steps: 512
  batch_size: 256
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_5e-5
  ent_coef: 0.0
  clip_range: 0.1
  vf_coef: 0.5
  max_grad_norm: 0.5
