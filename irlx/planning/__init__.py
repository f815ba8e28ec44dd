"""Planning on a model: exact evaluation, the optimal-policy solver and the pieces they share (docs/planning.md).

- :mod:`~irlx.planning.evaluation`: a policy's exact ``Psi``, ``mu`` and occupancy (eq. 6);
- :mod:`~irlx.planning.policy_iteration`: the optimal policy for a reward, cold or warm, and
  Lemma 1's decision under a floor;
- :mod:`~irlx.planning.operator`: the self-loop-eliminated Bellman operator;
- :mod:`~irlx.planning.lu`, :mod:`~irlx.planning.fill_order`, :mod:`~irlx.planning.factor`:
  a policy's sparse LU, the order it is factored in, and the two combined;
- :mod:`~irlx.planning.certified`: a policy's two systems solved with a certified error bound;
- :mod:`~irlx.planning.soft`: the soft-optimal (maximum causal entropy) policy of a reward;
- :mod:`~irlx.planning.cache`: the one per-model cache all of these share.
"""

from irlx.planning.cache import PlanningCache, planning_cache
from irlx.planning.certified import MU_TOL, Certificate, PolicySystems, mu_rounding_floor, resolve_mu_tol
from irlx.planning.evaluation import (
    Evaluation,
    evaluate,
    feature_expectations,
    mixture_feature_expectations,
    occupancy,
    policy_value,
)
from irlx.planning.factor import PolicyFactor, ordered_systems
from irlx.planning.fill_order import envelope_size, fill_order
from irlx.planning.operator import BellmanOperator, bellman_operator, build_operator
from irlx.planning.policy_iteration import Solution, optimal_policy, optimal_policy_above

__all__ = [
    "MU_TOL",
    "BellmanOperator",
    "Certificate",
    "Evaluation",
    "PlanningCache",
    "PolicyFactor",
    "PolicySystems",
    "Solution",
    "bellman_operator",
    "build_operator",
    "envelope_size",
    "evaluate",
    "feature_expectations",
    "fill_order",
    "mixture_feature_expectations",
    "mu_rounding_floor",
    "occupancy",
    "optimal_policy",
    "optimal_policy_above",
    "ordered_systems",
    "planning_cache",
    "policy_value",
    "resolve_mu_tol",
]
