# rl-zoo style hyper-parameters for sb3-contrib MaskablePPO + RouteFormerPolicy.
RouteFormer/CoverageRouting-v0:
  n_envs: 128
  n_timesteps: !!float 2.56e7
  policy: RouteFormerPolicy
  n_steps: 20                    # one 20-area episode per env per rollout
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 1e-4
  gamma: 1.0                     # the episode return is exactly -plan_cost
  gae_lambda: 1.0
  ent_coef: 0.0
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
