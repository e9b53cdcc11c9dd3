# Mixed-size fine-tuning of a trained order policy (solved heads) for missions of 20 to 100 areas:
# every update draws its size from mission_sizes (weighted 1/n, so each size gets about the same
# CPU time), plays 16 missions of that size from 8 forced first areas each (POMO's shared
# baseline, which judges every mission by its own rows, at any size), with the learned distance
# bias -alpha*log2(n)*d on the area head (alpha from 2). The env's max_areas must hold the largest
# size; init_from brings the trained weights (a model without the bias starts with alpha = 2).
#   rf-sb3 train --algo reinforce --conf zoo_configs/reinforce_mixed_size.yml \
#       --params init_from:rf_sb3/models/paper.zip policy_kwargs.n_layers:5 --max-minutes 60
RouteFormer/CoverageRouting-v0:
  n_envs: 128                    # rows per update: 16 missions x 8 first areas
  n_timesteps: !!float 2.56e8
  policy: RouteFormerPolicy
  env_kwargs:
    n_areas: 100
    max_areas: 100
    solved_heads: [start, pattern]
  learning_rate: !!float 1e-4
  epoch_size: 6400
  baseline: shared
  baseline_kwargs:
    n_rollouts: 8
  mission_sizes: [20, 30, 50, 75, 100]
  mission_size_weights: [0.05, 0.0333, 0.02, 0.0133, 0.01]
  max_grad_norm: 1.0
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
    distance_bias: 2.0
    learn_distance_bias: true
