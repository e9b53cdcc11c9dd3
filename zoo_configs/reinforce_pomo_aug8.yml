# REINFORCE with POMO's shared baseline and x8 instance augmentation: every drawn mission is played
# in its 8 square symmetries (rf_sb3.symmetry.TRANSFORMS), in each from 8 forced first areas; a
# rollout's baseline is the mean cost of its mission's 64 rollouts (8 starts x 8 symmetries).
# n_envs counts rollouts: 2 missions x 8 starts x 8 symmetries per update (the same 128 decoded
# episodes as reinforce.yml and reinforce_pomo.yml).
#   rf-sb3 train --algo reinforce --conf zoo_configs/reinforce_pomo_aug8.yml --env-kwargs n_areas:20
RouteFormer/CoverageRouting-v0:
  n_envs: 128
  n_timesteps: !!float 2.56e8
  policy: RouteFormerPolicy
  learning_rate: !!float 3e-4
  epoch_size: 128000
  baseline: shared
  baseline_kwargs:
    n_rollouts: 8
    augment: 8
  max_grad_norm: 1.0
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
