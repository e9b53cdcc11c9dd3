# Local-view imitation of an order policy (solved heads) for missions of 30 to 200 areas: every
# update draws its size from mission_sizes, solves 16 fresh missions of that size with two_stage
# and cuts each plan into 16 local views (the tour's first area, the current one and the 18
# unvisited areas nearest it, scaled into the unit square), each teacher-forced on up to 4 of the
# expert's next visits. The policy only ever sees views of at most max_areas = 20 areas, so the
# missions may be far larger; validation decodes with local views (Planner decode="local_view").
# init_from brings trained weights (fine-tuning: the low learning rate).
#   rf-sb3 train --algo imitation --conf zoo_configs/imitation_local_view.yml \
#       --params init_from:rf_sb3/models/paper.zip policy_kwargs.n_layers:5 --max-minutes 60
RouteFormer/CoverageRouting-v0:
  n_envs: 16                     # labelled missions per update (x views_per_mission views)
  n_timesteps: !!float 1e9
  policy: RouteFormerPolicy
  env_kwargs:
    n_areas: 20
    max_areas: 20                # the views' size: 18 unvisited areas + start + current
    solved_heads: [start, pattern]
  learning_rate: !!float 1e-4
  solver: two_stage              # or local_search (slower, better labels)
  n_workers: 1                   # background label processes (0: solve inline)
  max_pending: 4
  rotate: true
  augment: true
  local_view: true
  views_per_mission: 16
  view_steps: 4
  mission_sizes: [30, 50, 100, 200]
  max_grad_norm: 1.0
  eval_freq: 100
  val_missions: 48
  policy_kwargs:
    n_layers: 3
    embed_dim: 128
    n_attention_heads: 8
    tanh_clip: 10.0
