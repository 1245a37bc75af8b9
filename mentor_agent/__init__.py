"""mentor_agent."""
