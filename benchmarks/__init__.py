"""Speed figures, each a ratio against a baseline measured in the same run (issue 14).

``python -m benchmarks`` runs every section and prints one table; the ``bench_*`` modules
hold the measurements and stay runnable on their own.
"""
