"""Defaults that the command line shows before the modules that use them are loaded.

Every command defines all of ``irlx``'s options, and an option's default is a value when its
command is defined. Held here, in a module that imports nothing, these values cost ``irlx
--help`` or ``irlx mdp create`` no import of Algorithm 1, the learners, EM or the mini-golf
experts (docs/cli.md, "Start-up"). The module that uses each value re-exports it under the
name in brackets.
"""

# ---- irlx.planning, irlx.library ---------------------------------------------------------------
#: The relative error of mu every solve certifies unless asked otherwise (``irlx.planning.MU_TOL``).
MU_TOL = 1e-10
#: The library a command reads and grows unless ``--library`` names another [``DEFAULT_LIBRARY``].
LIBRARY = "default"
#: The learners a strategy may be recorded as learned by (irlx.learners), the default first [``LEARNER_NAMES``].
LEARNER_NAMES = ("projection", "mwal", "lpal")

# ---- irlx.transfer ------------------------------------------------------------------------
#: Algorithm 1 stores a policy only if it is epsilon-better [``DEFAULT_EPSILON``].
EPSILON = 0.1
#: Projection iterations per strategy [``DEFAULT_MAX_ITER``].
PROJECTION_MAX_ITER = 50
#: A strategy is matched once ``||mu_E - mu_bar||_2`` is at most this [``DEFAULT_TOL``].
MATCH_TOL = 1e-3
#: Maximum causal entropy IRL: not behind the learners' protocol (its answers are soft policies, the library's
#: soft kind), run by ``learn_strategies`` through :mod:`irlx.learners.soft` [``MCE``].
MCE = "mce"

# ---- irlx.learners.mce --------------------------------------------------------------------
#: The default cap on every ``|theta_i|``: the lowest temperature a fit may reach [``THETA_CAP``].
THETA_CAP = 1e3

# ---- irlx.clustering ----------------------------------------------------------------------
#: EM's restarts per K, iterations at most per restart [``DEFAULT_RESTARTS``, ``DEFAULT_MAX_ITER``].
EM_RESTARTS = 4
EM_MAX_ITER = 100
#: EM stops when an iteration raises the log-likelihood by no more than this fraction of its magnitude
#: [``DEFAULT_TOL``].
EM_TOL = 1e-4
#: The largest K that ``--strategies auto`` tries [``DEFAULT_MAX_STRATEGIES``].
EM_MAX_STRATEGIES = 8

# ---- irlx.envs.minigolf.experts -----------------------------------------------------------
#: The least a hole expert must do in its selection episodes (docs/algorithm.md): sink in its own
#: hole at least this often per episode on average [``DEFAULT_MIN_SINKS``] ...
HOLE_MIN_SINKS = 1.0
#: ... with at least this share of all its sinks in that hole [``DEFAULT_MIN_SHARE``] ...
HOLE_MIN_SHARE = 0.9
#: ... found among at most this many random weights (the paper draws 100) [``DEFAULT_MAX_CANDIDATES``].
HOLE_MAX_CANDIDATES = 1000
