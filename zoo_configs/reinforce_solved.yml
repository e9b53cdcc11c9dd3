# REINFORCE with solved heads: the start (entry corner) and pattern heads are decided exactly by the
# mode DP at episode end for the order the policy chose (envs.config.EnvConfig.solved_heads), so the
# policy learns only the visiting order, against the cost that order really gets.
# CPU settings (as the recipe study's reinforce_cpu): lr 3e-4, rollout baseline with short epochs
# and no warm-up.
#   rf-sb3 train --algo reinforce --conf zoo_configs/reinforce_solved.yml --env-kwargs n_areas:20
RouteFormer/CoverageRouting-v0:
  n_envs: 128                    # missions per update (batch size)
  n_timesteps: !!float 2.56e8
  policy: RouteFormerPolicy
  env_kwargs:
    solved_heads: [start, pattern]
  learning_rate: !!float 3e-4
  epoch_size: 12800
  baseline: rollout
  baseline_kwargs:
    n_eval: 512
    alpha: 0.05
    warmup_epochs: 0
  max_grad_norm: 1.0
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
