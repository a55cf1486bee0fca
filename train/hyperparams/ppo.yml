# PPO hyper-parameters per env id, in the format of rl-zoo3's hyperparams/ppo.yml, so that both
#   coopmcl train --env CoopMCL-Localize-v0
#   python -m rl_zoo3.train --algo ppo --env CoopMCL-Localize-v0 --gym-packages coopmcl_env \
#       --conf-file train/hyperparams/ppo.yml
# read it. Steps count the policy's decisions (after HoldAction). Keys: rl-zoo3's own (n_envs,
# n_timesteps, policy, policy_kwargs as a Python string, env_wrapper as a list of {class path:
# kwargs}, env_kwargs: {config: the env config the recipe trains in}) and PPO's constructor
# arguments; "lin_X" is a schedule decaying linearly from X to 0. `coopmcl train` refuses any
# other key, and merges its --config over the recipe's; rl-zoo3's --env-kwargs replaces it.
#
# Budgets are for this project's 2-core CPU machine (see agents/policies/README.md for the
# measured training speed and the exact commands of the shipped policies).

CoopMCL-Localize-v0: &localize
  # 32 robots, stepped as native vector envs split over worker processes (one per core),
  # and a network sized to its observation: an MLP on the compact, robot-centred "hypotheses"
  # vector (the interface every shipped Localize policy acts through), not a CNN over the 64 x 64
  # belief raster, whose update alone cost 4-5 ms per decision (docs/speed.md).
  n_envs: 32
  n_timesteps: !!float 1.0e6
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  env_kwargs:
    config:
      observation: {type: hypotheses}
  # The policy decides every 0.3 s (3 steps of 0.1 s). It pays a time cost per 0.1 s step and
  # gets a bonus for localizing (the env's own reward, the entropy drop, rewards localizing
  # soon only through the discount), and is paid for moving belief mass toward the truth (the
  # entropy drop also pays a collapse onto the wrong twin room).
  env_wrapper:
    - coopmcl_env.wrappers.ShapedReward:
        step_cost: 0.02
        success_bonus: 5.0
        sample_error: 1.0
    - coopmcl_env.wrappers.HoldAction:
        steps: 3
  n_steps: 64
  batch_size: 256
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  ent_coef: 0.01
  clip_range: 0.2
  vf_coef: 0.5
  max_grad_norm: 0.5

# The paper's sensor variants of Localize train with the same settings.
CoopMCL-Localize-LaserOnly-v0: *localize
CoopMCL-Localize-Positive-v0: *localize
CoopMCL-Localize-PositiveNegative-v0: *localize
CoopMCL-Localize-Occluded-v0: *localize
# The depth camera's range sensor changes what the robot sees, not the spaces: same settings.
CoopMCL-Localize-Depth-v0: *localize
# One fault per episode changes what the robot is told, not the spaces: same settings.
CoopMCL-Localize-Faulty-v0: *localize

# Goal-level actions (the Goal variant: sixteen headings of 1 m and a turn in place, seen through
# the compact "hypotheses" vector, hence a plain MLP): a decision lasts seconds, not 0.1 s, so no
# HoldAction, and the time cost is per simulated second (ShapedReward's time_cost), so that the
# return measures the time to localize as the restricted mean does.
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
  n_epochs: 8
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3.0e-4
  ent_coef: 0.01
  clip_range: 0.2
  vf_coef: 0.5
  max_grad_norm: 0.5

CoopMCL-Calibrate-v0:
  n_envs: 2
  n_timesteps: !!float 3.0e5
  policy: agents.features.BeliefPolicy
  policy_kwargs: "dict(net_arch=dict(pi=[128], vf=[128]))"
  env_wrapper:
    - coopmcl_env.wrappers.ShapedReward:
        step_cost: 0.002
        success_bonus: 2.0
    - coopmcl_env.wrappers.HoldAction:
        steps: 3
  n_steps: 1024
  batch_size: 256
  n_epochs: 4
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  ent_coef: 0.005
  clip_range: 0.2
  vf_coef: 0.5
  max_grad_norm: 0.5
