# Fine-tuning a trained order policy by REINFORCE with POMO's shared baseline and x8 instance
# augmentation, solved heads (what the shipped `paper` model's last stage ran): every drawn mission
# is played in its 8 square symmetries, each from 8 forced first areas, and a rollout's baseline is
# the mean cost of its mission's 64 rollouts; 2 missions (128 rollouts) per update; a small
# learning rate, because the run starts from trained weights (init_from).
#   rf-sb3 train --algo reinforce --conf zoo_configs/reinforce_pomo_aug8_finetune.yml \
#       --params init_from:<trained weights .zip> --env-kwargs n_areas:20 --max-minutes 40
RouteFormer/CoverageRouting-v0:
  n_envs: 128
  n_timesteps: !!float 2.56e8
  policy: RouteFormerPolicy
  env_kwargs:
    solved_heads: [start, pattern]
  learning_rate: !!float 1e-5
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
