"""Side-by-side benchmarks of irlx (``make bench`` runs ``python -m bench``).

Each benchmark is a function of a model and settings that returns plain data; the
``__main__`` module runs them, prints the ratios beside their targets and writes
``results/bench.json``. No timing is asserted anywhere in the test suite.
"""
