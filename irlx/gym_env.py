"""The documented Gymnasium id of a stored model, ``"irlx.gym_env:irlx/Model-v0"`` (docs/ecosystem.md).

``gymnasium.make`` imports the module before the colon; this one hands on
:mod:`irlx.as_gymnasium`, whose import registers ``irlx/Model-v0``.
"""

from irlx.as_gymnasium import ENV_ID, MixedPolicy, ModelEnv, register_envs, run_episodes

__all__ = ["ENV_ID", "MixedPolicy", "ModelEnv", "register_envs", "run_episodes"]
