# REINFORCE with POMO's shared baseline (Kwon et al.): 8 rollouts per mission, each forced to start
# at a different area; a rollout's baseline is the mean cost of its mission's rollouts.
# n_envs counts rollouts (env rows): 16 missions x 8 starts per update (the same 128 decoded
# episodes as reinforce.yml). zoo_configs/reinforce_pomo_aug8.yml adds x8 symmetry augmentation.
#   rf-sb3 train --algo reinforce --conf zoo_configs/reinforce_pomo.yml --env-kwargs n_areas:20
RouteFormer/CoverageRouting-v0:
  n_envs: 128
  n_timesteps: !!float 2.56e8
  policy: RouteFormerPolicy
  learning_rate: !!float 3e-4
  epoch_size: 128000
  baseline: shared
  baseline_kwargs:
    n_rollouts: 8
  max_grad_norm: 1.0
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
