# rl-zoo style hyper-parameters for imitation learning (behaviour cloning of `two_stage` plans by
# teacher forcing, random tour rotation) + RouteFormerPolicy.
# Used by `rf-sb3 train --algo imitation`.
# The policy_kwargs equal zoo_configs/reinforce.yml's, so a REINFORCE model can warm start from the
# result (rf_sb3.algos.init_policy_from).
RouteFormer/CoverageRouting-v0:
  n_envs: 128                    # missions per update (batch size)
  n_timesteps: !!float 2.56e7    # 1.28M labelled missions x 20 areas
  policy: RouteFormerPolicy
  learning_rate: !!float 3e-4
  solver: two_stage              # or local_search (slower, better labels)
  n_workers: 1                   # background label processes (0: solve inline)
  max_pending: 4                 # label batches solved ahead at most
  rotate: true                   # start each expert tour at a random area
  max_grad_norm: 1.0
  eval_freq: 500                 # updates between greedy validation runs
  val_missions: 256
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
