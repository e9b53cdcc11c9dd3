"""Default rl-zoo style hyper-parameters, one YAML file per algorithm (``<algo>.yml``).

Shipped as package data so ``rf-sb3 train`` and ``rf-sb3 tune`` find them after a regular install;
read them with :func:`rf_sb3.train_config.default_config_path`.
"""
