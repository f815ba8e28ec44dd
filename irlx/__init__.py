"""irlx: transfer in inverse reinforcement learning for multiple strategies.

Learns many expert strategies of one task (Tanwani & Billard), each as a mixture of
optimal policies found by Abbeel & Ng's projection algorithm, reusing the policies
already learned through an epsilon-better policy library kept on disk.
"""

from irlx.errors import IrlxError
from irlx.model import MDP

__all__ = ["MDP", "IrlxError"]
__version__ = "0.1.0"
