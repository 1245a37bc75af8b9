"""mdp: the shared MDP math (sparse transitions, policy iteration, chains, Dirichlet counts)."""

from mdp.chain import expected_visits, hitting_probability
from mdp.dirichlet import SparseDirichlet
from mdp.solve import (
    PolicyIterationResult,
    evaluate_many,
    greedy,
    policy_evaluation,
    policy_iteration,
    q_values,
    run_policy_iteration,
    solve_policy_iteration,
    solve_value_iteration,
    value_iteration,
)

__all__ = [
    "PolicyIterationResult",
    "SparseDirichlet",
    "evaluate_many",
    "expected_visits",
    "greedy",
    "hitting_probability",
    "policy_evaluation",
    "policy_iteration",
    "q_values",
    "run_policy_iteration",
    "solve_policy_iteration",
    "solve_value_iteration",
    "value_iteration",
]
