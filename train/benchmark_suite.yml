# The benchmark protocol that `coopmcl benchmark` runs (docs/learning.md, "The benchmark protocol").
# It is fixed: any change below that can move a figure (a floor, its env or config, its seeds,
# the filter draws, the selection rule) makes a new version.
version: 1

# Each start (seed) runs twice: the env's `filter_seed` takes these values, so the filter draws
# its own random stream each time while the world (start, people, sensor noise) and the policy's
# generator are the seed's in both. The restricted mean is averaged over the two per start.
filter_draws: [1, 2]

# The policies run when --policy is not given: the scripted agents and the privileged bound.
# Learned policies (names starting with "ppo") are added with --policy +ppo (or listed).
policies: [lookahead, path-follower, entropy-greedy, random-walk, oracle-lookahead]

# The privileged bound each policy's share of the gap is measured against.
oracle: oracle-lookahead

floors:
  office:
    env: CoopMCL-Localize-v0
    seeds: [0, 399]
  office-depth:
    env: CoopMCL-Localize-Depth-v0
    seeds: [0, 399]
  # The generated floors, chosen by the rule in `generated_floors` below.
  twins-14:
    env: CoopMCL-Localize-Depth-v0
    config: {map: procedural-office-twins-14}
    seeds: [0, 399]
  twins-15:
    env: CoopMCL-Localize-Depth-v0
    config: {map: procedural-office-twins-15}
    seeds: [0, 399]
  willow-garage:
    env: CoopMCL-Localize-LaserOnly-v0
    config: {map: willow-garage-office}
    seeds: [0, 399]

# The rule that chose the generated floors, fixed before any policy was run on them: the first
# twins offices by map seed, from `first_map_seed` on (the twins training curriculum,
# coopmcl_env.wrappers.TWINS_CURRICULUM_MAPS, holds seeds 0-11), on which `policy`'s median time
# to localize over `selection_seeds` exceeds `median_above_s`, measured on `env` (the env the
# floors are benchmarked with) as `coopmcl evaluate` runs it. A floor whose cameras cannot be
# self-calibrated is skipped. The selection seeds are disjoint from every floor's seeds.
# `coopmcl benchmark --select-floors` applies it.
generated_floors:
  env: CoopMCL-Localize-Depth-v0
  policy: lookahead
  map_prefix: procedural-office-twins-
  first_map_seed: 12
  last_map_seed: 40
  selection_seeds: [10000, 10029]
  median_above_s: 5.0
  count: 2
  benchmark_seeds: [0, 399]
  # The rule applied once, before any policy ran on these floors (`coopmcl benchmark
  # --select-floors --jobs 1`, 259 s). The look-ahead's median time to localize over seeds
  # 10000-10029 [95 % interval], success, restricted mean:
  #   procedural-office-twins-12  skipped: camera 'cam1' did not self-calibrate (27 of 200 pairs)
  #   procedural-office-twins-13  3.0 s [1.4, 16.6], 90 %, 14.2 s: not chosen
  #   procedural-office-twins-14  5.9 s [1.4, 13.0], 93 %, 13.1 s: chosen
  #   procedural-office-twins-15  6.3 s [1.5, 48.9], 80 %, 24.6 s: chosen
  chosen: [procedural-office-twins-14, procedural-office-twins-15]
