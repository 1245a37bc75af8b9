"""mdp/domains."""
