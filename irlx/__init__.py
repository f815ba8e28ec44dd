"""irlx: transfer in inverse reinforcement learning for multiple strategies.

Learns many expert strategies of one task (Tanwani & Billard), each as a mixture of
optimal policies found by Abbeel & Ng's projection algorithm, reusing the policies
already learned through an epsilon-better policy library kept on disk.

``irlx.MDP`` is imported on first use: the command line installs its Ctrl-C handler
before numpy and scipy load (irlx/interrupts.py).
"""

from typing import Any

from irlx.errors import IrlxError

__all__ = ["MDP", "IrlxError"]
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    if name == "MDP":
        from irlx.model import MDP

        return MDP
    raise AttributeError(f"module 'irlx' has no attribute {name!r}")
