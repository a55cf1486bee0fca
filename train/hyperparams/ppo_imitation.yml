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

# The Goal variant warm-started from the path follower through the goal table
# (coopmcl train --env CoopMCL-Localize-Goal-v0 --expert path-follower-goals): ppo.yml's recipe
# with a smaller step and entropy bonus, so that the first updates keep the clone.
CoopMCL-Localize-Goal-v0:
  n_envs: 2
  n_timesteps: !!float 2.0e5
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  env_wrapper:
    - coopmcl_env.wrappers.ShapedReward:
        time_cost: 0.2
        success_bonus: 5.0
        sample_error: 1.0
  n_steps: 256
  batch_size: 128
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1.0e-4
  ent_coef: 0.003
  clip_range: 0.1
  vf_coef: 0.5
  max_grad_norm: 0.5

# The depth camera's variant through goal actions, warm-started from the path follower there:
#   coopmcl train --env CoopMCL-Localize-Depth-v0 --hyperparams train/hyperparams/ppo_imitation.yml \
#       --expert path-follower-goals --config '{"action": {"type": "goal"}, "observation": {"type": "hypotheses"}}'
# (the model records that interface and brings it to any floor it is evaluated on).
CoopMCL-Localize-Depth-v0:
  n_envs: 2
  n_timesteps: !!float 2.0e5
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  env_wrapper:
    - coopmcl_env.wrappers.ShapedReward:
        time_cost: 0.2
        success_bonus: 5.0
        sample_error: 1.0
  n_steps: 256
  batch_size: 128
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1.0e-4
  ent_coef: 0.003
  clip_range: 0.1
  vf_coef: 0.5
  max_grad_norm: 0.5

# Calibrate through goal actions, cloned from the privileged coverage expert (it knows the
# camera's true view; the learner sees only its observation, its own kept pairs among it):
#   coopmcl train --env CoopMCL-Calibrate-v0 --hyperparams train/hyperparams/ppo_imitation.yml \
#       --expert oracle-coverage-goals --config '{"action": {"type": "goal"}, "observation":
#       {"type": "hypotheses", "egocentric_size": 36, "map_pose": true}}'
# The time cost is per simulated second (the return measures how soon the pairs are complete);
# the smaller step and entropy bonus keep the clone through the first updates.
CoopMCL-Calibrate-v0:
  n_envs: 2
  n_timesteps: !!float 1.0e5
  policy: MultiInputPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  env_wrapper:
    - coopmcl_env.wrappers.ShapedReward:
        time_cost: 0.01
        success_bonus: 5.0
  n_steps: 256
  batch_size: 128
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1.0e-4
  ent_coef: 0.003
  clip_range: 0.1
  vf_coef: 0.5
  max_grad_norm: 0.5
