"""rl-baselines3-zoo integration.

rl-zoo3 knows neither sb3-contrib's MaskablePPO nor this project's REINFORCE, and resolves the
``policy`` hyper-parameter through each algorithm's ``policy_aliases``. :func:`register` adds
``ppo_mask`` and ``reinforce`` to ``rl_zoo3.ALGOS`` and ``"RouteFormerPolicy"`` to both
algorithms' aliases; importing ``envs`` registers the env id. Run rl-zoo's trainer through
this module so the registration happens before rl-zoo parses ``--algo``::

    python -m rf_sb3.zoo --algo reinforce --env RouteFormer/CoverageRouting-v0 \\
        -conf zoo_configs/reinforce.yml -n 100000
"""

from __future__ import annotations


def register() -> None:
    """Make ``ppo_mask``, ``reinforce`` and ``RouteFormerPolicy`` known to rl-zoo3."""
    import rl_zoo3
    from sb3_contrib import MaskablePPO

    import envs  # noqa: F401  (registers RouteFormer/CoverageRouting-v0)
    from rf_sb3.algos.reinforce import REINFORCE
    from rf_sb3.policy.routeformer_policy import RouteFormerPolicy

    rl_zoo3.ALGOS.setdefault("ppo_mask", MaskablePPO)
    rl_zoo3.ALGOS.setdefault("reinforce", REINFORCE)
    MaskablePPO.policy_aliases.setdefault("RouteFormerPolicy", RouteFormerPolicy)
    REINFORCE.policy_aliases.setdefault("RouteFormerPolicy", RouteFormerPolicy)


def main() -> None:
    register()
    from rl_zoo3.train import train

    train()


if __name__ == "__main__":
    main()
