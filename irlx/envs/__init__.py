"""Built-in environments: each builds a validated :class:`irlx.model.MDP`."""
