# Mixed-size imitation of an order policy (solved heads) for missions of 20 to 100 areas: every
# update draws its size from mission_sizes (weighted about 1/n, so each size gets a similar share
# of the CPU time), solves 64 fresh missions of that size with two_stage and teacher-forces the
# plans through the policy's view for that size, each plan rotated to a random first area and
# the mission seen through a random square symmetry. The env's max_areas must hold the largest
# size; init_from brings trained weights (fine-tuning: the low learning rate).
#   rf-sb3 train --algo imitation --conf zoo_configs/imitation_mixed_size.yml \
#       --params init_from:rf_sb3/models/paper.zip policy_kwargs.n_layers:5 --max-minutes 60
RouteFormer/CoverageRouting-v0:
  n_envs: 64                     # missions per update (batch size)
  n_timesteps: !!float 2.56e8
  policy: RouteFormerPolicy
  env_kwargs:
    n_areas: 100
    max_areas: 100
    solved_heads: [start, pattern]
  learning_rate: !!float 1e-4
  solver: two_stage              # or local_search (slower, better labels)
  n_workers: 1                   # background label processes (0: solve inline)
  max_pending: 4
  rotate: true
  augment: true
  mission_sizes: [20, 30, 50, 75, 100]
  mission_size_weights: [0.05, 0.0333, 0.02, 0.0133, 0.01]
  max_grad_norm: 1.0
  eval_freq: 500
  val_missions: 250
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
