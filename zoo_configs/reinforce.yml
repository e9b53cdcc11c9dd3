# rl-zoo style hyper-parameters for REINFORCE + RouteFormerPolicy (the paper's configuration).
# Used by `rf-sb3 train --algo reinforce` and by `python -m rf_sb3.zoo --algo reinforce ...`.
RouteFormer/CoverageRouting-v0:
  n_envs: 128                    # missions per update (batch size)
  n_timesteps: !!float 2.56e8    # 100 epochs x 128,000 missions x 20 areas (the paper's budget)
  policy: RouteFormerPolicy
  learning_rate: !!float 1e-4
  epoch_size: 128000
  baseline: rollout
  baseline_kwargs:
    n_eval: 1024
    alpha: 0.05
    warmup_epochs: 1
    warmup_beta: 0.8
  max_grad_norm: 1.0
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
